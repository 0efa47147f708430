"""Trainer, command line, checkpoints and exact resume, and the learning test."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from ctsac_jax import config as C
from ctsac_jax.config import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def smoke(tmp, *overrides):
    return C.validate(C.apply_overrides(C.load("smoke"), [f"train.run_dir={tmp}", *overrides]))


def test_configs_load_and_validate():
    for name in ("ctsac", "ctsac_compact", "csac", "tsac", "c_tsac", "td3", "smoke", "cpu",
                 "default"):
        cfg = C.validate(C.load(name))
        # the paper's observation (eq. 1 + 4) in its config; ours add the segment means and
        # the last action (configs/ours.py), the CPU default the progress memory too (not
        # smoke, built on it: configs/smoke.py)
        d = cfg.env.n_segments
        want = d + 4 if name == "ctsac" else 2 * d + 6
        cpu = name == "cpu" or (name == "default" and jax.default_backend() == "cpu")
        assert cfg.env.obs_size == want + (2 if cpu else 0), name
    assert C.load("tsac").curriculum.mode == "none"
    assert C.load("c_tsac").curriculum.mode == "switch"
    assert C.load("csac").agent.network == "mlp"
    assert C.load("td3").agent.algo == "td3"
    p = C.load("ctsac")
    assert (p.agent.embed, p.agent.lr, p.agent.gamma, p.agent.batch_size) == (1024, 5e-4, 0.98, 256)


@pytest.mark.fault
def test_bad_fields_are_named_before_anything_compiles():
    cfg = C.load("smoke")
    with pytest.raises(ConfigError, match="agent.heads"):
        C.validate(C.apply_overrides(cfg, ["agent.heads=3"]))
    with pytest.raises(ConfigError, match="no such field"):
        C.apply_overrides(cfg, ["agent.embedding=3"])
    with pytest.raises(ConfigError, match="train.num_envs: cannot read"):
        C.apply_overrides(cfg, ["train.num_envs=many"])
    with pytest.raises(ConfigError, match="env.n_segments"):
        C.validate(C.apply_overrides(cfg, ["env.n_segments=30"]))
    with pytest.raises(ConfigError, match="not found"):
        C.load("no_such_config")


@pytest.mark.fault
def test_cli_reports_a_bad_field_in_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "ctsac_jax.train", "--config", "smoke",
                        "agent.dropout=2"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: agent.dropout: must lie in [0, 1), got 2.0"]
    r = subprocess.run([sys.executable, "-m", "ctsac_jax.train", "--resume", str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "not a run folder" in r.stderr


def test_checkpoint_resume_is_exact(tmp_path):
    from ctsac_jax.checkpoint import Checkpointer
    from ctsac_jax.trainer import Trainer

    cfg = smoke(tmp_path)
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    chunk = tr.jit_chunk()
    for _ in range(2):
        ts, _ = chunk(ts, tr.bank)
    ck = Checkpointer(str(tmp_path / "run"))
    ck.save(2, ts, {"chunks": 2}, policy=dict(actor=tr.agent.policy_params(ts.agent)))
    like = jax.tree.map(lambda x: x, ts)
    a, _ = chunk(ts, tr.bank)
    a = jax.device_get(a)
    restored, prog, step = ck.restore(tr.init(jax.random.PRNGKey(5)))
    assert step == 2 and prog["chunks"] == 2
    b, _ = chunk(restored, tr.bank)
    b = jax.device_get(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    ck.close()
    del like


@pytest.mark.fault
def test_non_finite_loss_stops_with_a_clear_message(tmp_path):
    from ctsac_jax.train import run

    cfg = smoke(tmp_path, "agent.lr=1e30", "train.total_env_steps=100000",
                "train.checkpoint_every=1")
    with pytest.raises(SystemExit, match="non-finite"):
        run(cfg, quiet=True)


def test_trainer_updates_with_the_eq8_temperature_of_the_stage(tmp_path):
    """The temperature the SAC update uses (its reported alpha) is eq. 8's
    alpha0 / (1 + tau n_e) for the episodes n_e completed in the current stage, falls as they
    end, and is alpha0 again after the stage changes (n_e reset). One round a chunk, so a
    chunk's single update is computed from the chunk's final curriculum state. The stage change
    is made by the trainer's curriculum from outcomes marked successful on the host: untrained
    robots on level 1 rarely reach a goal."""
    from ctsac_jax.trainer import Trainer

    alpha0, decay = 0.5, 0.5
    cfg = smoke(tmp_path, "agent.network=mlp", "agent.temperature=eq8", f"agent.alpha0={alpha0}",
                f"agent.alpha_decay={decay}", "train.chunk_rounds=1", "train.learning_starts=16",
                "curriculum.window=1", "curriculum.min_episodes=1",
                # a window of one episode: the original rule (the sound one needs 24 at 0.8)
                "curriculum.estimate=rate")
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(cfg.train.seed))
    chunk = tr.jit_chunk()
    f = np.float32
    seen = []
    for _ in range(400):
        if seen and seen[-1]["n_e"] >= 1 and seen[-1]["stage"] == 1:
            ts = ts.replace(cur=ts.cur.replace(ring_success=jax.numpy.ones_like(
                ts.cur.ring_success)))
        ts, st = chunk(ts, tr.bank)
        st = jax.device_get(st)
        if st["n_updates"]:
            assert st["n_updates"] == 1
            eq8 = f(alpha0) / (f(1) + f(decay) * f(st["n_e"]))
            np.testing.assert_allclose(st["alpha"], eq8, rtol=1e-6)
            np.testing.assert_allclose(st["alpha_eq8"], eq8, rtol=1e-6)
            seen.append(st)
            if st["stage"] == 2:
                break
    assert seen and seen[-1]["stage"] == 2, "the stage never changed"
    before = [s["alpha"] for s in seen if s["stage"] == 1]
    assert before[0] == alpha0 and min(before) < alpha0, "alpha falls as episodes end"
    assert seen[-1]["alpha"] == alpha0 and seen[-1]["n_e"] == 0, "n_e and alpha restart"


def test_run_writes_its_outputs_and_resumes(tmp_path):
    """A run writes its files; resumed from an earlier checkpoint than its last chunk (as
    after a kill), every chunk is in metrics.jsonl and in the TensorBoard events once."""
    import shutil

    from ctsac_jax.runlog import read_scalars
    from ctsac_jax.train import run

    cfg = smoke(tmp_path, "train.total_env_steps=1600",  # 20 chunks, checkpoints 10 and 20
                "train.snapshot_every=5")
    s = run(cfg, quiet=True)
    d = s["run_dir"]
    # train.snapshot_every: policy folders every 5 chunks; the one at 10 is checkpoint 10's
    from ctsac_jax import policy_io

    assert sorted(os.listdir(os.path.join(d, "snapshots"))) == [
        "c000005", "c000010", "c000015", "c000020"]
    _, _, snap, step = policy_io.load(os.path.join(d, "snapshots", "c000010"))
    _, _, held, held_step = policy_io.load(os.path.join(d, "checkpoints", "10"))
    assert step == held_step == 10
    for x, y in zip(jax.tree.leaves(snap), jax.tree.leaves(held), strict=True):
        np.testing.assert_array_equal(x, y)
    for f in ("config.json", "metrics.jsonl", "curves.png", "summary.json"):
        assert os.path.isfile(os.path.join(d, f)), f
    assert os.listdir(os.path.join(d, "tb"))
    from ctsac_jax import host_info

    assert json.load(open(os.path.join(d, "summary.json")))["host"] == host_info.describe()
    recs = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl"))]
    assert recs[-1]["env_steps"] == s["env_steps"] >= 1600
    assert [st for tag, st, _ in read_scalars(os.path.join(d, "tb")) if tag == "success"] == [
        r["env_steps"] for r in recs]
    shutil.rmtree(os.path.join(d, "checkpoints", "20"))  # chunks 11-20 are run again
    # The command's main in this process: a fresh process resumes in the SIGTERM and SIGKILL
    # tests, and a second start of the trainer here would cost half a minute.
    from ctsac_jax.train import main

    assert main(["--quiet", "--resume", d, "train.total_env_steps=3200"]) == 0
    recs2 = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl"))]
    assert recs2[-1]["env_steps"] >= 3200 and len(recs2) > len(recs)
    steps = [r["env_steps"] for r in recs2]
    assert steps == sorted(set(steps)) and steps[:10] == [r["env_steps"] for r in recs[:10]]
    events = read_scalars(os.path.join(d, "tb"))
    for tag in ("success", "stage", "episode_return"):
        got = [(st, v) for t, st, v in events if t == tag]
        assert [st for st, _ in got] == steps, tag
        np.testing.assert_allclose([v for _, v in got], [r[tag] for r in recs2], rtol=1e-6)


def test_the_initial_state_is_one_program_equal_to_the_op_by_op_state(tmp_path):
    """Trainer.init compiles one program (op by op it took some 80 compiles), and its state
    is the op-by-op state: the same leaves, shapes, dtypes, weak types and bits."""
    from jax import monitoring

    from ctsac_jax.trainer import Trainer, hyper

    cfg = smoke(tmp_path)
    tr = Trainer(cfg)
    key = jax.random.PRNGKey(cfg.train.seed)
    compiles, counting = [], [True]

    def listen(name, secs, **kw):
        if counting[0] and name.endswith("backend_compile_duration"):
            compiles.append(secs)

    monitoring.register_event_duration_secs_listener(listen)
    try:
        one = jax.block_until_ready(tr.init(key))
    finally:
        counting[0] = False
    assert len(compiles) <= 2, f"{len(compiles)} compiles for the initial state"
    ops = tr._init(key, tr.bank, hyper(cfg))  # op by op, as init ran before
    la, lb = jax.tree_util.tree_leaves_with_path(one), jax.tree_util.tree_leaves_with_path(ops)
    assert jax.tree.structure(one) == jax.tree.structure(ops)
    for (path, x), (_, y) in zip(la, lb):
        tx, ty = jax.typeof(x), jax.typeof(y)
        assert (tx.shape, tx.dtype, tx.weak_type) == (ty.shape, ty.dtype, ty.weak_type), path
        np.testing.assert_array_equal(x, y, err_msg=jax.tree_util.keystr(path))

def test_the_chunk_book_keeps_stage_times_for_train_and_sweep():
    """One helper keeps both commands' stage times: a fresh list starts at the agent's stage
    at 0 s; a chunk that changes the stage adds (stage, env steps, time) and returns the
    stage before it; a resumed list continues from its last stage."""
    from ctsac_jax.runlog import ChunkBook
    from ctsac_jax.trainer import LOSS_KEYS

    times = []
    book = ChunkBook(LOSS_KEYS["sac"], 16, times, stage=2, env_steps=0, clock="wall_s")
    assert times == [{"stage": 2, "env_steps": 0, "wall_s": 0.0}] and book.stage == 2
    assert book.stage_change({"stage": 2, "env_steps": 80}, 1.23) is None
    assert book.stage_change({"stage": 3, "env_steps": 160}, 2.46) == 2
    assert times[-1] == {"stage": 3, "env_steps": 160, "wall_s": 2.5} and len(times) == 2
    resumed = [dict(t) for t in times]
    book = ChunkBook(LOSS_KEYS["sac"], 16, resumed, stage=3, env_steps=160, clock="wall_s")
    assert resumed == times and book.stage_change({"stage": 4, "env_steps": 240}, 3.0) == 3

def _level1_success(trainer, agent_state, runs=48, steps=300):
    """Deterministic success rate on the training bank's level-1 world, from its stored pairs."""
    from ctsac_jax.rollout import rollout_policy
    from envs.nav_env import NavEnv

    env = NavEnv(trainer.cfg.env, trainer.bank, episode_steps=steps)
    out, _ = rollout_policy(env, trainer.bank, 0, trainer.agent,
                            trainer.agent.policy_params(agent_state),
                            jax.random.split(jax.random.PRNGKey(7), runs), steps,
                            trainer.cfg.agent.history)
    return float(out["success"].mean())


def test_learning_raises_success_on_an_easy_level(tmp_path):
    """The trainer learns: success on the smoke config's easy level 1 (goals 1-2.5 m) goes from
    the untrained policy's to at least 0.5, with CTSAC's own networks (the Transformer actor,
    T = 2, and the LayerNorm history-MLP critics of the CPU default). The deterministic policy
    still swings between evaluations this early, so the test takes the mean of two."""
    from ctsac_jax.trainer import Trainer

    cfg = smoke(tmp_path, "train.chunk_rounds=400", "train.learning_starts=512")
    assert cfg.agent.network == "transformer"
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(cfg.train.seed))
    before = _level1_success(tr, ts.agent)
    chunk = tr.jit_chunk()
    after = []
    for target in (128_000, 160_000):
        while int(ts.env_steps) < target:
            ts, st = chunk(ts, tr.bank)
        after.append(_level1_success(tr, ts.agent))
    mean = sum(after) / len(after)
    assert mean >= 0.5 and mean >= before + 0.25, (before, after)


@pytest.mark.fault
def test_sigterm_checkpoints_and_exits_cleanly(tmp_path):
    """Preemption: SIGTERM during training writes a checkpoint of the last chunk and a summary,
    exits with status 0 within seconds, and the run resumes from that checkpoint."""
    import signal
    import time

    cmd = [sys.executable, "-m", "ctsac_jax.train", "--quiet", "--config", "smoke",
           f"train.run_dir={tmp_path}", "train.total_env_steps=100000000",
           "train.checkpoint_every=1000"]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 600
        metrics = None
        while time.time() < deadline and p.poll() is None:
            found = [os.path.join(r, "metrics.jsonl") for r, _, f in os.walk(tmp_path)
                     if "metrics.jsonl" in f]
            if found and os.path.getsize(found[0]) > 0:
                metrics = found[0]
                break
            time.sleep(1)
        assert metrics, "training never logged a chunk"
        t = time.time()
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err[-2000:]
        assert time.time() - t < 60
    finally:
        if p.poll() is None:
            p.kill()
    run = os.path.dirname(metrics)
    s = json.load(open(os.path.join(run, "summary.json")))
    assert s["status"] == "interrupted"
    from ctsac_jax.checkpoint import Checkpointer

    ck = Checkpointer(run)
    step = ck.latest()
    ck.close()
    n = len(open(metrics).read().splitlines())
    assert step == n, "the checkpoint is the last chunk's"
    from ctsac_jax.train import main  # a fresh process resumes in the SIGKILL test

    assert main(["--quiet", "--resume", run, f"train.total_env_steps={s['env_steps'] + 1}"]) == 0
    assert json.load(open(os.path.join(run, "summary.json")))["env_steps"] > s["env_steps"]
