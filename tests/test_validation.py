"""Validation while training (issue 17, item 4; ctsac_jax/validation.py): the validation bank
holds no training world, its figures are deterministic and test/T1..T6 are evaluate's; records
appear every train.val_every chunks; the policy kept in RUN/best is the one with the highest
val/success, whatever the test worlds say; a resumed run keeps the best, and puts RUN/best back
to its checkpoint's where the killed run wrote a later one."""

import json
import os

import jax
import numpy as np
import pytest

from ctsac_jax import config as C
from ctsac_jax import validation as V

CHUNK = 16 * 5  # env steps of one smoke chunk
# Small validation: 3 worlds (one of each of levels 4-6) + the 6 test worlds, 1 run, 20 steps.
SMALL = ["train.val_worlds=3", "train.val_episodes=1", "train.val_max_steps=20"]


def smoke(tmp, *overrides):
    return C.validate(C.apply_overrides(C.load("smoke"), [f"train.run_dir={tmp}", *SMALL,
                                                          *overrides]))


def test_the_validation_bank_holds_long_goals_and_no_training_world(cfg):
    """Two worlds of each of levels 4-6, each with its longest pair (all of its pairs slots
    hold it), none of them a world of a training bank of seeds 0-3 (first bank and two
    refreshes) or a test world; the check train.run makes raises on a shared world."""
    from ctsac_jax.trainer import bank_key
    from envs.test_worlds import build_test_bank
    from envs.worlds import build_bank

    vb = V.build_validation_bank(cfg, 6)
    assert vb.n_worlds == 6 and list(np.asarray(vb.level_count)) == [2, 2, 2]
    pairs = np.asarray(vb.pairs)
    assert (pairs == pairs[:, :1]).all() and (np.asarray(vb.n_pairs) == 1).all()
    d = np.linalg.norm(pairs[:, 0, :2] - pairs[:, 0, 2:], axis=-1)
    assert d.min() >= 12.0, d  # long goals (the test worlds': 14-23 m)
    hashes = V.occupancy_hashes(vb)
    assert len(hashes) == 6
    # Training recipes (serpentine or dead-end worlds in level 6) leave the validation worlds
    # as they are.
    for recipe in (dict(serpentine_share=1.0), dict(deadend_share=1.0)):
        assert V.occupancy_hashes(V.build_validation_bank(cfg.replace(**recipe), 6)) == hashes
    for seed in range(4):
        c = C.Config(env=cfg).replace(train=C.TrainConfig(seed=seed))
        for refresh in range(3):
            V.check_disjoint(hashes, build_bank(bank_key(c, refresh), cfg), "training bank")
    V.check_disjoint(hashes, build_test_bank(cfg), "the test bank")
    with pytest.raises(RuntimeError, match="holds 6 of the validation worlds"):
        V.check_disjoint(hashes, vb, "itself")


def test_validation_is_deterministic_and_test_worlds_match_evaluate(tmp_path):
    """The same actor gives the same runs (fixed keys: a random heading and sensor noise per
    run, so different keys would change the path lengths), and each test world's runs are
    those `evaluate` gives that world at its seed 0 with the same runs and steps."""
    from ctsac_jax.rollout import Recorder, evaluate, outcome_shares, rollout_policy
    from ctsac_jax.trainer import make_agent
    from envs.nav_env import NavEnv

    cfg = smoke(tmp_path, "train.val_episodes=2", "train.val_every=1")
    agent = make_agent(cfg, cfg.env.obs_size)
    actor = agent.policy_params(agent.init(jax.random.PRNGKey(3)))
    val = V.Validation(cfg, agent, str(tmp_path))
    a, b = val.rollout(actor), val.rollout(actor)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert np.unique(a["path_length"]).size > a["path_length"].size // 2  # runs differ

    class Method:
        name = "policy"

        def run(self, env, bank, world, keys, max_steps):
            return rollout_policy(env, bank, world, agent, actor, keys, max_steps,
                                  cfg.agent.history)

    rec = Recorder(Method())
    _, _, bank = evaluate([rec], cfg.env, runs=2, max_steps=20, progress=False)
    # the scripts' per-world shares (rollout.outcome_shares) are those of the same runs
    shares = outcome_shares(NavEnv(cfg.env, bank, episode_steps=20), bank, range(6), agent,
                            actor, cfg.agent.history, 2, 20)
    for w, out in enumerate(rec.outs):
        for k in ("success", "collision", "timeout", "path_length"):
            assert shares[w][k] == pytest.approx(float(np.mean(out[k])), rel=1e-6), (w, k)
        mine = val.world == val.n_val + w
        for k in ("success", "collision", "timeout", "steps"):
            np.testing.assert_array_equal(out[k], a[k][mine], err_msg=f"T{w + 1} {k}")
        np.testing.assert_allclose(out["path_length"], a["path_length"][mine], rtol=1e-5)
    res = V.outcomes(a, val.world, val.n_val, val.test_names)
    assert set(res) == {"val/success", "val/collision", "val/timeout", "test/success",
                        "test/collision", "test/timeout"} | {f"test/T{i}" for i in range(1, 7)}


def test_records_appear_every_val_every_chunks_and_best_loads(tmp_path):
    """A real run (the compiled rollout): chunks 2, 4, 6 of 6 carry the fields, the others
    none; TensorBoard has them; RUN/best holds the best's actor, which policy_io and
    `python -m ctsac_jax.evaluate` load; summary.json names its chunk."""
    from ctsac_jax import policy_io
    from ctsac_jax.evaluate import evaluate_run, main as evaluate_main
    from ctsac_jax.train import run

    cfg = smoke(tmp_path, "train.val_every=2", f"train.total_env_steps={6 * CHUNK}")
    s = run(cfg, quiet=True)
    d = s["run_dir"]
    recs = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl"))]
    assert len(recs) == 6
    fields = {"val/success", "val/collision", "val/timeout", "val/seconds", "test/success",
              "test/collision", "test/timeout"} | {f"test/T{i}" for i in range(1, 7)}
    for i, r in enumerate(recs, 1):
        have = {k for k in r if k.startswith(("val/", "test/"))}
        assert have == (fields if i % 2 == 0 else set()), (i, have)
        if i % 2 == 0:
            assert abs(r["val/success"] + r["val/collision"] + r["val/timeout"] - 1) < 1e-9
    events = b"".join(open(os.path.join(d, "tb", f), "rb").read()
                      for f in os.listdir(os.path.join(d, "tb")))
    assert b"val/success" in events and b"test/T6" in events
    best = s["best_on_validation"]
    vs = [r["val/success"] for r in recs if "val/success" in r]
    assert best["chunk"] == 2 * (1 + int(np.argmax(vs))) and best["val/success"] == max(vs)
    assert json.load(open(os.path.join(d, "best", "best.json")))["chunk"] == best["chunk"]
    _, _, actor, step = policy_io.load(os.path.join(d, "best"))
    assert step == best["chunk"]
    assert policy_io.load(d)[3] == 6  # the run's own checkpoints, a best item beside the policy
    assert evaluate_main([os.path.join(d, "best"), "--runs", "1", "--max-steps", "5",
                          "--out", str(tmp_path / "eval")]) == 0
    assert os.path.isfile(tmp_path / "eval" / "results.json")
    names = list(json.load(open(tmp_path / "eval" / "results.json"))["methods"])
    assert len(names) == 1 and names[0].endswith(" (best on validation)"), names
    # The end-of-run evaluation labels both, each once.
    evaluate_run(d, runs=1, max_steps=5, best_dir=os.path.join(d, "best"))
    names = list(json.load(open(os.path.join(d, "eval", "results.json")))["methods"])
    assert names == [f"{cfg.name} (last)", f"{cfg.name} (best on validation)"], names


# ---- injected validation results: which checkpoint is kept ----------------------------------
class Killed(BaseException):
    """A kill at a validation (the run stops there, writing nothing more)."""


def inject(monkeypatch, val_seq, test_seq, kill_at=None):
    """Validation.measure returns val_seq[i] / test_seq[i] at its i-th call (no rollout
    compiled); returns the host copies of the actors it was given, one per call."""
    seen = []

    def measure(self, actor):
        i = len(seen)
        if kill_at is not None and i == kill_at:
            raise Killed
        seen.append(jax.device_get(actor))
        t = test_seq[i]
        res = {"val/success": val_seq[i], "val/collision": 1 - val_seq[i], "val/timeout": 0.0,
               "test/success": t, "test/collision": 1 - t, "test/timeout": 0.0}
        res.update({f"test/T{w}": t for w in range(1, 7)})
        return res

    monkeypatch.setattr(V.Validation, "measure", measure)
    monkeypatch.setattr(V.Validation, "compile", lambda self, actor: None)
    return seen


def assert_same(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def best_of(run_dir):
    from ctsac_jax import policy_io

    info = json.load(open(os.path.join(run_dir, "best", "best.json")))
    _, _, actor, step = policy_io.load(os.path.join(run_dir, "best"))
    assert step == info["chunk"]
    return info, actor


VAL = [0.1, 0.4, 0.2, 0.4, 0.3, 0.1]  # best: chunk 2 (chunk 4 ties it: the earlier stays)


@pytest.mark.parametrize("test_seq", [
    [0.9, 0.0, 1.0, 0.5, 0.2, 0.8],  # test worlds against validation
    [0.8, 0.2, 0.5, 1.0, 0.0, 0.9],  # the same figures in another order
    [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],  # all on the worst validated chunk
], ids=["against", "swapped", "one"])
def test_the_best_is_the_highest_val_success_and_test_worlds_never_select(
        tmp_path, monkeypatch, capsys, test_seq):
    from ctsac_jax.train import run

    seen = inject(monkeypatch, VAL, test_seq)
    cfg = smoke(tmp_path, "train.val_every=1", f"train.total_env_steps={6 * CHUNK}")
    s = run(cfg, quiet=test_seq[0] != 0.9)
    d = s["run_dir"]
    recs = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl"))]
    assert [r["val/success"] for r in recs] == VAL
    assert [r["test/success"] for r in recs] == test_seq
    assert len(seen) == 6
    info, actor = best_of(d)
    assert info["chunk"] == s["best_on_validation"]["chunk"] == 2, info
    assert info["val/success"] == 0.4 and info["env_steps"] == 2 * CHUNK
    assert_same(actor, seen[1])
    with pytest.raises(AssertionError):  # the actors differ from chunk to chunk
        assert_same(actor, seen[3])
    if test_seq[0] == 0.9:  # one short console line per validation
        lines = [x for x in capsys.readouterr().out.splitlines() if "validation at chunk" in x]
        assert len(lines) == 6 and max(len(x) for x in lines) < 130, lines
        assert "best val SR 0.40 at chunk 2" in lines[-1], lines[-1]


def test_resume_keeps_the_best_and_rolls_back_a_best_written_after_the_checkpoint(
        tmp_path, monkeypatch):
    """Checkpoints every 2 chunks. Run 1: the best moves to chunk 2, then to chunk 3 (RUN/best
    rewritten), and the run is killed at chunk 4's validation: checkpoint 2 is the last. The
    resume puts RUN/best back to chunk 2's actor, and with lower figures after it keeps it;
    a further resume with a higher figure moves it on."""
    from ctsac_jax.train import run

    cfg = smoke(tmp_path, "train.val_every=1", "train.checkpoint_every=2",
                "train.total_env_steps=100000")
    first = inject(monkeypatch, [0.1, 0.5, 0.9], [0.0] * 3, kill_at=3)
    d = str(tmp_path / "run")
    with pytest.raises(Killed):
        run(cfg, run_dir=d, quiet=True)
    assert best_of(d)[0]["chunk"] == 3
    assert sorted(os.listdir(os.path.join(d, "checkpoints"))) == ["2"]

    again = inject(monkeypatch, [0.3, 0.2], [1.0] * 2)
    cfg4 = C.apply_overrides(cfg, [f"train.total_env_steps={4 * CHUNK}"])
    s = run(cfg4, run_dir=d, resume=True, quiet=True)
    assert len(again) == 2
    info, actor = best_of(d)
    assert info["chunk"] == s["best_on_validation"]["chunk"] == 2 and info["val/success"] == 0.5
    assert_same(actor, first[1])
    recs = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl"))]
    assert [r["val/success"] for r in recs] == [0.1, 0.5, 0.3, 0.2]

    inject(monkeypatch, [0.45, 0.6], [0.0] * 2)
    cfg6 = C.apply_overrides(cfg, [f"train.total_env_steps={6 * CHUNK}"])
    s = run(cfg6, run_dir=d, resume=True, quiet=True)
    assert best_of(d)[0]["chunk"] == s["best_on_validation"]["chunk"] == 6


def test_configs_turn_validation_on_where_it_is_cheap():
    assert C.load("ctsac_gpu").train.val_every > 0
    for name in ("cpu", "smoke"):
        assert C.load(name).train.val_every == 0, name


def test_the_outcome_rollout_stops_when_every_run_has_ended_and_agrees_with_the_full_one():
    """Validation's rollout (trajectories=False) loops only until every run has ended: its
    outcomes equal the full scan's bit for bit, runs that end early and runs that reach the
    cap alike (issue 26)."""
    from ctsac_jax.rollout import compiled_rollout
    from ctsac_jax.trainer import make_agent
    from envs.nav_env import NavEnv
    from envs.test_worlds import build_test_bank

    cfg = C.validate(C.load("smoke"))
    bank = build_test_bank(cfg.env)
    env = NavEnv(cfg.env, bank, episode_steps=60)
    agent = make_agent(cfg, cfg.env.obs_size)
    actor = agent.init(jax.random.PRNGKey(0)).actor
    world = np.repeat(np.arange(bank.n_worlds), 2).astype(np.int32)
    keys = jax.random.split(jax.random.PRNGKey(5), len(world))
    for cap in (60, 400):  # every run at the cap; every run ended (time-out at 60) before it
        full = compiled_rollout(env, agent, cap, cfg.agent.history)
        short = compiled_rollout(env, agent, cap, cfg.agent.history, trajectories=False)
        a, traj, _ = full(bank, world, actor, keys)
        b, none, _ = short(bank, world, actor, keys)
        assert none is None and traj.shape[0] == cap
        for k in a:
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)
        assert float(np.asarray(b["steps"]).max()) <= 60
