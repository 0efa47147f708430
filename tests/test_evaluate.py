"""Evaluation protocol: statistics, rollouts of checkpoints and planners, outputs, errors."""

import json
import math
import os

import jax
import numpy as np
import pytest
from run_folders import write_run

from ctsac_jax import config as C
from ctsac_jax import evaluate as E
from ctsac_jax import rollout as R
from ctsac_jax import stats


def test_wilson_interval():
    p, lo, hi = stats.wilson(8, 10)
    assert p == 0.8 and 0.49 < lo < 0.5 and 0.94 < hi < 0.95  # textbook: [0.490, 0.943]
    assert stats.wilson(0, 10)[1] == 0.0 and stats.wilson(10, 10)[2] == 1.0


def test_set_is_mean_success_time_over_sr():
    v, lo, hi = stats.set_with_ci([10.0, 20.0], 2, 4)
    assert v == 15.0 / 0.5
    assert lo <= hi
    times = np.random.default_rng(0).uniform(5, 15, 40)  # 40 successes of 50 runs
    v, lo, hi = stats.set_with_ci(times, 40, 50)
    assert math.isclose(v, times.mean() / 0.8) and lo < v < hi and hi - lo < 0.5 * v
    assert math.isnan(stats.set_with_ci([], 0, 5)[0])


def test_summary_counts_outcomes():
    out = dict(success=np.array([1, 1, 0, 0.]), collision=np.array([0, 0, 1, 0.]),
               timeout=np.array([0, 0, 0, 1.]), steps=np.array([10, 20, 5, 100.]),
               time_to_goal=np.array([1.0, 2.0, 0, 0]), path_length=np.array([3, 4, 1, 9.]))
    s = R.summarize(out)
    assert s["SR"]["value"] == 0.5 and s["collision_rate"]["value"] == 0.25
    assert s["time_to_goal_s"]["value"] == 1.5 and s["SET_s"]["value"] == 3.0
    assert s["path_length_m"]["value"] == 3.5


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A run folder with an untrained compact policy (what evaluate and export read)."""
    from ctsac_jax.trainer import make_agent

    cfg = C.validate(C.load("smoke"))
    agent = make_agent(cfg, cfg.env.obs_size)
    st = agent.init(jax.random.PRNGKey(0))
    return write_run(tmp_path_factory.mktemp("run"), cfg, st.actor, step=1)


def test_evaluate_a_checkpoint_and_a_planner_on_the_test_worlds(run_dir, tmp_path):
    out = str(tmp_path / "ev")
    rc = E.main([run_dir, "--planner", "far", "--runs", "2", "--max-steps", "25", "--out", out])
    assert rc == 0
    res = json.load(open(os.path.join(out, "results.json")))
    assert set(res["methods"]) == {"smoke", "far"}
    for m in res["methods"].values():
        assert len(m["per_world"]) == 6 and m["overall"]["runs"] == 12
        for w in m["per_world"]:
            total = sum(w[k]["value"] for k in ("SR", "collision_rate", "timeout_rate"))
            assert abs(total - 1.0) < 1e-9
    for f in ("results.md", "sr_set.png", "trajectories.png"):
        assert os.path.getsize(os.path.join(out, f)) > 0


def test_runs_share_start_and_goal_but_differ_in_seed(run_dir):
    from envs.test_worlds import build_test_bank
    from envs.nav_env import NavEnv

    m = R.PolicyMethod(run_dir)
    bank = build_test_bank(m.cfg.env)
    env = NavEnv(m.cfg.env, bank, episode_steps=30)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    out, trajs = m.run(env, bank, 4, keys, 30)
    starts = np.array([t[0] for t in trajs])
    np.testing.assert_allclose(starts, starts[:1].repeat(4, 0), atol=1e-5)
    assert len({t[-1].round(3).tobytes() for t in trajs}) > 1, "noise and dynamics differ"


def test_sampled_actions_start_alike_and_drive_otherwise(run_dir, tmp_path):
    from envs.test_worlds import build_test_bank
    from envs.nav_env import NavEnv

    mean, sampled = R.PolicyMethod(run_dir), R.PolicyMethod(run_dir, deterministic=False)
    assert sampled.name == mean.name + " (sampled actions)"
    bank = build_test_bank(mean.cfg.env)
    env = NavEnv(mean.cfg.env, bank, episode_steps=30)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    (_, tm), (_, ts) = (m.run(env, bank, 0, keys, 30) for m in (mean, sampled))
    np.testing.assert_allclose([t[0] for t in tm], [t[0] for t in ts])
    assert all(not np.allclose(a[1:5], b[1:5]) for a, b in zip(tm, ts)), "sampling changes the path"
    _, tm2 = mean.run(env, bank, 0, keys, 30)
    np.testing.assert_array_equal(np.concatenate(tm), np.concatenate(tm2))
    out = str(tmp_path / "ev")
    assert E.main([run_dir, "--sample", "--runs", "2", "--max-steps", "20", "--out", out]) == 0
    assert set(json.load(open(os.path.join(out, "results.json")))["methods"]) == {
        "smoke (sampled actions)"}
    with pytest.raises(SystemExit):
        E.main(["--planner", "far", "--sample"])


def test_evaluate_on_a_user_map(run_dir, tmp_path):
    from PIL import Image

    img = np.full((60, 60), 254, np.uint8)
    img[:2], img[-2:], img[:, :2], img[:, -2:] = 0, 0, 0, 0
    Image.fromarray(img).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    out = str(tmp_path / "ev")
    rc = E.main([run_dir, "--map", str(tmp_path / "m.yaml"), "--start", "1", "1", "0",
                 "--goal", "4", "4", "--runs", "2", "--max-steps", "20", "--out", out])
    assert rc == 0
    res = json.load(open(os.path.join(out, "results.json")))
    assert res["worlds"] == ["m.yaml"]


def test_bad_paths_give_one_line_errors(tmp_path, capsys):
    assert E.main([str(tmp_path / "missing")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert E.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a ctsac-jax run folder" in err[0]
