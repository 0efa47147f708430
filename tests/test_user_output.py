"""What the user sees (issue 11): no dependency noise on the console, and a progress bar that
shows the limit a run will actually stop at."""

import os
import subprocess
import sys
from types import SimpleNamespace

import pytest

from ctsac_jax import runlog
from ctsac_jax.runlog import RunLog

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_commands_print_no_warp_import_noise():
    """`python -m ctsac_jax.evaluate --help` imports the environment (and through it brax and
    mujoco.mjx, whose warp backend prints 'Failed to import warp' where warp is absent)."""
    res = subprocess.run([sys.executable, "-m", "ctsac_jax.evaluate", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "usage:" in res.stdout
    assert "Failed to import" not in res.stdout + res.stderr, res.stdout[:500]


def test_the_env_still_subclasses_brax_and_real_messages_pass():
    import brax.envs.base

    from envs import nav_env

    assert nav_env._BraxEnv is brax.envs.base.Env and nav_env.State is brax.envs.base.State
    drop = nav_env._WARP_ABSENT.fullmatch
    assert drop("Failed to import warp: No module named 'warp'")
    assert drop("Failed to import mujoco_warp: No module named 'warp'")
    assert not drop("Failed to import warp: CUDA driver initialization failed")
    assert not drop("Failed to import mujoco_warp: No module named 'mujoco_warp._src'")


def _rec(env_steps):
    return dict(env_steps=env_steps, stage=1, window_success_rate=0.25, window_episodes=40,
                episode_return=-12.5, success=0.2)


@pytest.fixture
def clock(monkeypatch):
    """RunLog's clock, frozen at 1000 s."""
    monkeypatch.setattr(runlog, "time", SimpleNamespace(time=lambda: 1000.0))
    return 1000.0


def test_progress_bar_shows_the_time_budget(tmp_path, clock):
    """The default CPU run: 50 M steps, a 9 min budget, 4.5 min gone at 2000 steps/s. The bar
    is at 50% of the budget, not 1% of the steps, and 4.5 min are left, not 7 hours."""
    log = RunLog(str(tmp_path), 50_000_000, max_minutes=9.0, t0=clock - 270)
    log.write(_rec(540_000), steps_per_s=2000.0)
    p = log.progress(540_000, 2000.0)
    assert p["limit"] == "time" and p["fraction"] == pytest.approx(0.5)
    assert p["left_s"] == pytest.approx(270)
    assert log.bar.n == 500 and log.bar.total == RunLog.BAR
    shown = str(log.bar)
    assert "time budget" in shown and " 50%" in shown and "4.5/9 min" in shown, shown
    assert "540k/50.0M env steps" in shown and "04:30 left" in shown, shown
    assert "SR 0.25" in shown  # the run's own status follows
    log.close()


def test_progress_bar_follows_the_steps_when_they_end_first(tmp_path, clock):
    log = RunLog(str(tmp_path), 600_000, max_minutes=9.0, t0=clock - 270)
    log.write(_rec(540_000), steps_per_s=2000.0)  # 30 s of steps left, 270 s of budget
    p = log.progress(540_000, 2000.0)
    assert p["limit"] == "steps" and p["fraction"] == pytest.approx(0.9)
    assert p["left_s"] == pytest.approx(30)
    assert log.bar.n == 900 and "env steps" in str(log.bar) and " 90%" in str(log.bar)
    log.close()


def test_progress_bar_without_a_budget_counts_steps(tmp_path):
    log = RunLog(str(tmp_path), 1_000_000, start_steps=1000)
    log.write(_rec(250_000), steps_per_s=2000.0)
    assert log.bar.total == 1_000_000 and log.bar.n == 250_000
    assert " 25%" in str(log.bar)
    log.close()
