"""Faults during training: a run killed with SIGKILL (also in the middle of a checkpoint write)
resumes to the very state and metrics of an uninterrupted run; a NaN in observations, rewards
or a loss stops training with the first non-finite quantity named and the last good
checkpoint kept."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from ctsac_jax import config as C

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytestmark = pytest.mark.fault

CHUNK = 16 * 5  # env steps of one smoke chunk: 16 robots, 5 rounds of one iteration
TOTAL = 6  # chunks of the uninterrupted run
# Every chunk checkpointed: the kills land on chunks, on checkpoint writes and between them.
COMMON = ["train.checkpoint_every=1"]


def _cfg(tmp, *overrides):
    return C.validate(C.apply_overrides(C.load("smoke"), [f"train.run_dir={tmp}", *overrides]))


def _records(run_dir):
    """metrics.jsonl without the wall-clock times, which no two runs share."""
    recs = [json.loads(x) for x in open(os.path.join(run_dir, "metrics.jsonl"))]
    for r in recs:
        r.pop("time_s")
    return recs


def _uninterrupted(cfg, chunks):
    """The trainer's own loop, no command line: each chunk's metrics record as train.run
    writes it (less the wall-clock time) and the final state."""
    from ctsac_jax.runlog import chunk_record
    from ctsac_jax.trainer import Trainer

    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(cfg.train.seed))
    chunk = tr.jit_chunk()
    recs = []
    for _ in range(chunks):
        ts, st = chunk(ts, tr.bank)
        recs.append(chunk_record(jax.device_get(st), int(ts.env_steps), int(ts.updates), 0.0,
                                 tr.loss_keys))
        recs[-1].pop("time_s")
    return recs, jax.device_get(ts)


def _restore(run_dir, like):
    from ctsac_jax.checkpoint import Checkpointer

    ck = Checkpointer(run_dir)
    try:
        state, progress, step = ck.restore(like)
    finally:
        ck.close()
    return jax.device_get(state), progress, step


def _complete_steps(ckpt_dir):
    return sorted(int(n) for n in os.listdir(ckpt_dir) if n.isdigit())


def _tmp_steps(ckpt_dir):
    return [n for n in os.listdir(ckpt_dir) if ".orbax-checkpoint-tmp" in n]


def _start(args):
    return subprocess.Popen([sys.executable, "-m", "ctsac_jax.train", "--quiet", *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait(p, cond, what, timeout=300, poll=0.002):
    t = time.time() + timeout
    while time.time() < t:
        if cond():
            return
        if p.poll() is not None:
            raise AssertionError(f"training exited ({p.returncode}) before {what}: "
                                 f"{p.stderr.read()[-2000:]}")
        time.sleep(poll)
    raise AssertionError(f"timed out waiting for {what}")


def _kill(p):
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=60)
    p.stderr.close()


@pytest.mark.slow  # three starts of the trainer (about 30 s each on 2 cores)
def test_sigkill_anywhere_then_resume_equals_an_uninterrupted_run(tmp_path):
    """SIGKILL at a random moment, resume, SIGKILL again while a checkpoint is being written,
    resume to the end: the metrics of every chunk and the final training state (networks,
    optimisers, replay, curriculum, keys) equal an uninterrupted run's, bit for bit; the
    half-written checkpoint is never picked up and metrics.jsonl holds each chunk once."""
    seed = int(os.environ.get("CTSAC_KILL_SEED", random.SystemRandom().randrange(2 ** 32)))
    rng = random.Random(seed)
    note = f"(CTSAC_KILL_SEED={seed} repeats these kill times)"
    p = _start(["--config", "smoke", f"train.run_dir={tmp_path}", *COMMON,
                "train.total_env_steps=100000000"])
    try:
        found = lambda: [os.path.join(tmp_path, d) for d in os.listdir(tmp_path)]  # noqa: E731
        _wait(p, lambda: found() and os.path.isdir(os.path.join(found()[0], "checkpoints", "1")),
              "the first checkpoint")
        run_dir = found()[0]
        ckpt = os.path.join(run_dir, "checkpoints")
        # Anywhere in the next chunks and checkpoint writes (about a second each), before the
        # write of checkpoint 4 at the latest, so that the resumed run has chunks to go.
        t_kill = time.time() + rng.uniform(0.0, 1.5)
        _wait(p, lambda: time.time() >= t_kill or any(
            n.split(".")[0].isdigit() and int(n.split(".")[0]) >= 4 for n in os.listdir(ckpt)),
              "the kill")
    finally:
        _kill(p)
    first = _complete_steps(ckpt)
    assert first and max(first) <= 3, (first, note)

    # Into the write of a checkpoint one or two chunks after the one resumed from, and not one
    # whose write the first kill cut short: orbax names the temporary folder after the step,
    # so a new write there would look like the old one.
    target = max(first) + rng.choice([1, 2])
    while any(n.startswith(f"{target}.") for n in _tmp_steps(ckpt)):
        target += 1
    p = _start(["--resume", run_dir, "train.total_env_steps=100000000"])
    try:
        writing = lambda: [n for n in _tmp_steps(ckpt) if n.startswith(f"{target}.")]  # noqa
        _wait(p, writing, f"the write of checkpoint {target}")
    finally:
        _kill(p)
    assert writing(), f"the kill landed after checkpoint {target} was complete {note}"
    from ctsac_jax.checkpoint import Checkpointer

    ck = Checkpointer(run_dir)
    assert ck.latest() == target - 1, note  # what the resume starts from
    ck.close()
    assert len(open(os.path.join(run_dir, "metrics.jsonl")).readlines()) >= target, \
        f"chunk {target} was logged before its checkpoint: the resume must drop it"

    # The last resume in this process, through the command's main: the one above was a fresh
    # process, and the uninterrupted run below reuses the world generators compiled here.
    from ctsac_jax.train import main

    assert main(["--quiet", "--resume", run_dir, f"train.total_env_steps={TOTAL * CHUNK}"]) == 0
    recs, a = _uninterrupted(_cfg(tmp_path, *COMMON), TOTAL)
    assert _records(run_dir) == recs, note
    from ctsac_jax.runlog import read_scalars  # the TensorBoard events hold each chunk once

    events = read_scalars(os.path.join(run_dir, "tb"))
    assert [st for tag, st, _ in events if tag == "success"] == [
        r["env_steps"] for r in recs], note
    b, progress, step = _restore(run_dir, a)
    assert step == progress["chunks"] == TOTAL
    la, lb = jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves_with_path(b)
    assert [k for k, _ in la] == [k for k, _ in lb]
    for (k, x), (_, y) in zip(la, lb):
        np.testing.assert_array_equal(x, y, err_msg=f"{jax.tree_util.keystr(k)} {note}")


def _wrap_compiled(jitted, around):
    """jitted as its caller uses it (.lower(*args).compile()), the compiled program passed
    through around(compiled) -> callable: the test's hook sits outside the program."""
    class Lowered:
        def __init__(self, lowered):
            self.lowered = lowered

        def compile(self):
            return around(self.lowered.compile())

    class Jitted:
        def lower(self, *args):
            return Lowered(jitted.lower(*args))

    return Jitted()


def _poison_before_chunk(monkeypatch, n, poison, seen):
    """train.run's compiled chunk, with poison(ts, bank) -> (ts, bank) applied on the host to
    the input of chunk n: the NaN enters through data, so the program is the one every smoke
    run compiles (no compile of its own). seen collects (host copy of the input state, the
    chunk's statistics) of every chunk."""
    from ctsac_jax.trainer import Trainer

    real = Trainer.jit_chunk

    def jit_chunk(self):
        def around(compiled):
            def call(ts, bank):
                before = jax.device_get(ts)
                if len(seen) + 1 == n:
                    ts, bank = poison(ts, bank)
                ts, st = compiled(ts, bank)
                seen.append((before, jax.device_get(st)))
                return ts, st
            return call

        return _wrap_compiled(real(self), around)

    monkeypatch.setattr(Trainer, "jit_chunk", jit_chunk)


def _obs_buffer_nan(ts, bank):
    """The delayed-observation buffer of every robot: a NaN from the sensor pipeline."""
    s = ts.env.pipeline_state
    return ts.replace(env=ts.env.replace(pipeline_state=s.replace(
        obs_buf=jax.numpy.full_like(s.obs_buf, np.nan)))), bank


def _reward_weight_nan(ts, bank):
    """The step penalty lambda7: every reward but the terminal ones."""
    return ts.replace(reward_w=dict(ts.reward_w, lambda7=jax.numpy.float32(np.nan))), bank


def _discount_nan(ts, bank):
    """The discount in the critic target: loss_q first, then everything the update touches."""
    a = ts.agent
    return ts.replace(agent=a.replace(hp=dict(a.hp, gamma=jax.numpy.float32(np.nan)))), bank


@pytest.mark.parametrize("poison, named, first", [
    (_obs_buffer_nan, "observations", "obs"),
    (_reward_weight_nan, "rewards", "reward"),
    (_discount_nan, "loss loss_q at", "loss"),
], ids=["observations", "rewards", "loss"])
def test_nan_stops_training_naming_it_and_keeps_the_last_good_checkpoint(
        tmp_path, monkeypatch, poison, named, first):
    """A NaN entering in chunk 3 stops the run after that chunk with one line naming the first
    non-finite quantity and the env step where it appeared (within the chunk the NaN spreads:
    a NaN reward is learned into NaN parameters, then actions and observations); chunk 3 is
    neither logged nor saved; checkpoint 2 is left, restorable, and equal to the state chunk 3
    started from."""
    from ctsac_jax.checkpoint import Checkpointer
    from ctsac_jax.train import run

    seen = []
    _poison_before_chunk(monkeypatch, 3, poison, seen)
    cfg = _cfg(tmp_path, *COMMON, "train.total_env_steps=100000")
    with pytest.raises(SystemExit) as e:
        run(cfg, quiet=True)
    msg = str(e.value)
    assert len(seen) == 3 and len(msg.splitlines()) == 1, msg
    assert msg.startswith(f"error: non-finite {named}"), msg
    at = int(msg.split(" at ")[1].split(" env steps")[0].replace(",", ""))
    assert 2 * CHUNK < at <= 3 * CHUNK, msg
    (run_dir,) = [os.path.join(tmp_path, d) for d in os.listdir(tmp_path)]
    assert msg.endswith(f"the last good checkpoint is 2 in {os.path.join(run_dir, 'checkpoints')}")
    for (_, good) in seen[:2]:
        assert good["nonfinite_obs"] == good["nonfinite_reward"] == good["nonfinite_params"] == 0
    bad = seen[2][1]
    at_ = {k: int(bad[f"nonfinite_{k}_at"]) for k in ("obs", "reward")}
    at_["loss"] = min(int(bad[f"nonfinite_{k}_at"]) for k in ("loss_v", "loss_q", "loss_pi"))
    assert at_[first] * 16 == at and all(at_[first] < v for k, v in at_.items() if k != first), at_
    assert bad["nonfinite_params"] > 0, "the bad chunk's state holds NaN: it must not be saved"
    assert len(open(os.path.join(run_dir, "metrics.jsonl")).readlines()) == 2
    assert sorted(os.listdir(os.path.join(run_dir, "checkpoints"))) == ["1", "2"]
    ck = Checkpointer(run_dir)
    try:
        state, progress, step = ck.restore(seen[2][0])
    finally:
        ck.close()
    assert step == progress["chunks"] == 2
    for x, y in zip(jax.tree.leaves(jax.device_get(state)), jax.tree.leaves(seen[2][0])):
        np.testing.assert_array_equal(x, y)


def test_a_nan_in_one_agent_stops_a_sweep_naming_it(tmp_path, monkeypatch, capsys):
    """The sweep checks its chunks as train.run does: a NaN reward weight given to agent 1
    before chunk 2 stops the sweep after that chunk with one line naming the agent, the first
    non-finite quantity (its rewards) and the env step where it appeared; chunk 2 is logged
    for no agent. A SIGTERM in that chunk (the sweep stops at the NaN first) prints nothing
    in a quiet sweep."""
    from ctsac_jax import sweep

    calls = []
    real_init = sweep.Sweep.__init__

    def init(self, *a, **k):  # the compiled vmapped chunk, agent 1's lambda7 NaN in chunk 2
        real_init(self, *a, **k)

        def around(compiled):
            def call(ts, bank):
                calls.append(1)
                if len(calls) == 2:
                    w = dict(ts.reward_w)
                    w["lambda7"] = w["lambda7"].at[1].set(np.nan)
                    ts = ts.replace(reward_w=w)
                    out = compiled(ts, bank)
                    os.kill(os.getpid(), signal.SIGTERM)
                    return out
                return compiled(ts, bank)
            return call

        self.chunk = _wrap_compiled(self.chunk, around)

    monkeypatch.setattr(sweep.Sweep, "__init__", init)
    base = _cfg(tmp_path, "train.total_env_steps=100000")
    cfgs = sweep.agent_configs(base, {}, 2)
    with pytest.raises(SystemExit) as e:
        sweep.run(base, cfgs, str(tmp_path / "sw"), quiet=True)
    msg = str(e.value)
    assert len(calls) == 2 and len(msg.splitlines()) == 1, msg
    assert msg.startswith("error: non-finite rewards at "), msg
    at = int(msg.split(" at ")[1].split(" env steps")[0].replace(",", ""))
    assert CHUNK < at <= 2 * CHUNK, msg
    assert f"in agent_01 ({cfgs[1][0]}); sweep stopped" in msg, msg
    assert "SIGTERM" not in capsys.readouterr().err
    for agent in ("agent_00", "agent_01"):
        assert len(open(tmp_path / "sw" / agent / "metrics.jsonl").readlines()) == 1

def test_the_first_non_finite_quantity_is_named_by_time_then_kind():
    """An update reads the observations and rewards of its iteration, so at one iteration a
    non-finite observation comes before a reward, a reward before a loss; a loss that went
    NaN before the observations it spread to is named itself."""
    from ctsac_jax.runlog import first_non_finite
    from ctsac_jax.trainer import LOSS_KEYS, NEVER

    keys = LOSS_KEYS["sac"]

    def st(params=0, **at):
        d = {f"nonfinite_{k}_at": NEVER for k in ("obs", "reward", *keys)}
        d.update({f"nonfinite_{k}_at": v for k, v in at.items()}, nonfinite_params=params)
        return d

    assert first_non_finite(st(), keys, 16) is None
    assert first_non_finite(st(obs=5, reward=5, loss_q=5), keys, 16) == ("observations", 80)
    assert first_non_finite(st(reward=5, loss_v=5, loss_q=5), keys, 16) == ("rewards", 80)
    assert first_non_finite(st(obs=7, reward=7, loss_pi=6, q=6, v=7), keys, 16) == (
        "loss loss_pi, q", 96)
    assert first_non_finite(st(params=3), keys, 16) == (
        "network parameters or optimiser state", None)


def test_restore_skips_a_step_without_its_progress(tmp_path):
    """A step with a training state but no progress (as the old layout left one when killed
    between the state and its progress_{step}.json) is passed over for the previous one; the
    old layout's progress file is still read."""
    import orbax.checkpoint as ocp

    from ctsac_jax.checkpoint import Checkpointer

    state = {"w": np.arange(3.0, dtype=np.float32)}
    ck = Checkpointer(str(tmp_path))
    ck.save(1, state, {"chunks": 1})
    ck.mngr.save(2, args=ocp.args.Composite(state=ocp.args.StandardSave(
        {"w": np.full(3, 2.0, np.float32)})))
    ck.mngr.wait_until_finished()
    assert ck.latest() == 2
    got, progress, step = ck.restore(state)
    assert (step, progress) == (1, {"chunks": 1})
    np.testing.assert_array_equal(got["w"], state["w"])
    with open(os.path.join(ck.dir, "progress_2.json"), "w") as f:
        json.dump({"chunks": 2}, f)
    got, progress, step = ck.restore(state)
    assert (step, progress) == (2, {"chunks": 2}) and float(got["w"][0]) == 2.0
    ck.close()


@pytest.mark.fault
def test_resume_without_a_training_state_is_refused_before_the_bank(tmp_path):
    """A run folder whose checkpoints hold a policy only (as evaluate's and export's folders
    do): --resume refuses in one line, before the world bank is built or loaded."""
    from ctsac_jax.checkpoint import Checkpointer

    run = tmp_path / "run"
    run.mkdir()
    with open(run / "config.json", "w") as f:
        json.dump(C.to_dict(C.load("smoke")), f)
    ck = Checkpointer(str(run))
    ck.save(3, None, {}, policy={"w": np.zeros(2, np.float32)})
    assert not ck.resumable()
    ck.close()
    p = subprocess.run([sys.executable, "-m", "ctsac_jax.train", "--resume", str(run)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode != 0
    assert "no checkpoint there holds a training state" in p.stderr + p.stdout
    assert "world bank" not in p.stdout and "Traceback" not in p.stderr
    ck = Checkpointer(str(run))
    ck.save(4, {"w": np.zeros(2, np.float32)}, {"chunks": 1})
    assert ck.resumable()
    ck.close()
