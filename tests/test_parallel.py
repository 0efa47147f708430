"""Data-parallel training (parallel.py) on 4 CPU devices, beside the single-device program.

The device count is fixed when jax starts, so the checks run in subprocesses with
XLA_FLAGS=--xla_force_host_platform_device_count=4 (tests/parallel_check.py)."""

import json
import os
import subprocess
import sys

import pytest

from ctsac_jax import config as C

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def four_devices(*args, timeout=900):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def found():
    r = four_devices(os.path.join(ROOT, "tests", "parallel_check.py"))
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_robots_and_replay_are_split_and_networks_copied(found):
    assert found["devices"] == 4
    D = C.load("smoke").env.obs_size  # 2 x 32 segment values + v, w, goal + last action
    assert found["replay_shape"] == [1000, 8, D] and found["replay_shard_shape"] == [1000, 2, D]
    assert found["env_obs_shard_shape"] == [2, D]
    assert found["params_replicated"]
    assert found["window_batch_shard"][0] == 32 // 4


def test_collection_and_curriculum_equal_one_device_exactly(found):
    # 50 iterations before learning starts: same robots, same replay, same curriculum, bit
    # for bit; the curriculum passed two stages on counts reduced over the 4 devices.
    assert found["init_diff"] == 0.0
    assert found["warmup_updates"] == [0, 0]
    assert found["warmup_env_diff"] == 0.0 and found["warmup_replay_diff"] == 0.0
    assert found["warmup_cur_diff"] == 0.0
    assert found["warmup_stage"][0] == found["warmup_stage"][1] >= 2


def test_sharded_sampler_draws_the_single_device_batch(found):
    assert found["window_exact"]


def test_first_updates_match_one_device_within_float_tolerance(found):
    # Three updates on the same global batches: the gradient is averaged over 4 devices, so
    # only the order of the sums differs. One update moves the weights by ~1e-3.
    assert found["first_update_moved"] > 1e-4
    assert found["three_updates_diff"] < 1e-5
    l1, l4 = found["three_updates_loss_q"]
    assert abs(l1 - l4) <= 1e-5 * abs(l1)
    assert found["updates"][0] == found["updates"][1] > 0


def test_cli_trains_on_4_devices_and_resumes_on_1(tmp_path):
    """The command line splits over every device by default; its checkpoint resumes on another
    device count."""
    # parallel_check's settings: the same programs, compiled once (XLA's cache, conftest.py)
    from parallel_check import OVERRIDES

    smoke = ["--config", "smoke", f"train.run_dir={tmp_path}", *OVERRIDES,
             "train.total_env_steps=800", "train.checkpoint_every=1"]
    r = four_devices("-m", "ctsac_jax.train", *smoke)
    assert "data parallel: 2 robots and batch 8 on each of 4 devices" in r.stdout
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    recs = [json.loads(x) for x in open(run / "metrics.jsonl")]
    assert recs[-1]["env_steps"] == 800
    # One device: train.devices=1 (a bare 4-device count would not be visible there).
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop("XLA_FLAGS", None)
    r = subprocess.run([sys.executable, "-m", "ctsac_jax.train", "--resume", str(run),
                        "train.devices=1", "train.total_env_steps=1200"], capture_output=True,
                       text=True, cwd=ROOT, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "resumed from checkpoint 2 at 800 env steps" in r.stdout
    assert "data parallel" not in r.stdout
    recs = [json.loads(x) for x in open(run / "metrics.jsonl")]
    assert recs[-1]["env_steps"] == 1200


def test_uneven_split_is_one_clear_line():
    r = subprocess.run([sys.executable, "-m", "ctsac_jax.train", "--config", "smoke",
                        "train.num_envs=6"], capture_output=True, text=True, cwd=ROOT,
                       env=dict(os.environ, PYTHONPATH=ROOT,
                                XLA_FLAGS="--xla_force_host_platform_device_count=4"),
                       timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: train.num_envs: 6 robots do not split evenly over 4 devices "
        "(train.devices=0, 0 = all)"]


def test_the_coordinator_waits_600_s_for_a_heartbeat(monkeypatch):
    """jax's 100 s ended a CI run whose coordinator process stalled (parallel.py); both ways of
    joining a job pass the longer timeout, and CTSAC_HEARTBEAT_TIMEOUT_S sets another."""
    import importlib

    import jax

    from ctsac_jax import parallel

    calls = []
    monkeypatch.setattr(jax.distributed, "initialize", lambda **kw: calls.append(kw))
    monkeypatch.setattr(jax.config, "update", lambda *a: None)  # keep this worker's collectives
    monkeypatch.delenv("CTSAC_HEARTBEAT_TIMEOUT_S", raising=False)
    importlib.reload(parallel)
    for env in ({"JAX_COORDINATOR_ADDRESS": "localhost:1", "JAX_NUM_PROCESSES": "2",
                 "JAX_PROCESS_ID": "0"}, {"CTSAC_DISTRIBUTED": "1"}):
        for k in ("JAX_COORDINATOR_ADDRESS", "CTSAC_DISTRIBUTED"):
            monkeypatch.delenv(k, raising=False)
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        assert parallel.initialize()
    assert [c["heartbeat_timeout_seconds"] for c in calls] == [600, 600]
    monkeypatch.setenv("CTSAC_HEARTBEAT_TIMEOUT_S", "45")
    assert importlib.reload(parallel).HEARTBEAT_TIMEOUT_S == 45
    monkeypatch.delenv("CTSAC_HEARTBEAT_TIMEOUT_S")
    importlib.reload(parallel)


@pytest.mark.slow
def test_two_hosts_train_together(tmp_path):
    """Two processes of 2 CPU devices each, joined by jax.distributed (gloo): one run folder,
    one checkpoint (resuming on another device count: the 4-device test above); they meet
    before the first chunk (on a loaded machine gloo's 30 s to build their device group was
    too short without it: scripts/two_hosts_under_load.py)."""
    import two_hosts

    procs = two_hosts.start(ROOT, str(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    outs = [p.communicate(timeout=1500) for p in procs]
    for p, (o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-3000:]
    assert "on each of 4 devices (2 hosts)" in outs[0][0]
    assert "hosts met after compiling" in outs[0][0]  # parallel.sync before the first chunk
    assert "run folder" not in outs[1][0]  # host 0 reports for the run
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert (run / "process1" / "metrics.jsonl").is_file() and (run / "summary.json").is_file()
    recs = [json.loads(x) for x in open(run / "metrics.jsonl")]
    assert recs[-1]["env_steps"] == 160
