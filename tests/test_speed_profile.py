"""scripts/speed_profile.py: speeds, slow steps, leaving the start and speed by room, from a
trajectory whose figures are known."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))

import speed_profile  # noqa: E402


def test_profile_of_a_drive_and_a_stop(cfg):
    from envs import grid

    occ = np.asarray(grid.border_mask(cfg.grid_size, 2))
    field = np.asarray(grid.pack_field(occ, grid.body_clearance(occ, cfg.cell_size),
                                       cfg.cell_size))
    # 40 steps at 1 m/s along the middle of the empty arena, then 40 standing still.
    x = np.concatenate([5.0 + 0.1 * np.arange(41), np.full(40, 9.0)])
    t = np.stack([x, np.full_like(x, 10.0)], 1)
    p = speed_profile.profile([t], field, cfg)
    assert abs(p["mean_speed"] - 0.5) < 1e-6
    assert abs(p["slow_share"] - 0.5) < 1e-6
    assert abs(p["leave_s"] - 3.1) < 1e-6  # 3.1 m from the start at step 31
    shares = [b["share"] for b in p["by_room"]]
    assert shares[-1] == 1.0 and sum(shares) == 1.0  # all of it more than 2 m from a wall
    assert abs(p["by_room"][-1]["speed"] - 0.5) < 1e-6 and p["by_room"][0]["speed"] is None
    # Beside the wall: the room bins see it (about 0.5 m of room beyond the body).
    near = np.stack([x, np.full_like(x, 0.2 + cfg.robot_radius + 0.5)], 1)
    q = speed_profile.profile([near], field, cfg)
    assert q["by_room"][1]["share"] == 1.0, q["by_room"]  # 0.3-0.6 m


def test_demonstrator_trajectories_start_at_the_start_and_keep_the_speed_limit(cfg):
    """The demonstrator's runs on test world T1: one (steps + 1, 2) trajectory a run, from the
    world's start, no step longer than v_max x dt (a batched Robot.pos is (2, n): taken as
    (n, 2) the rows would mix runs and jump)."""
    import jax

    from envs import path_field
    from envs.nav_env import NavEnv
    from envs.test_worlds import build_test_bank

    c = cfg.replace(progress_path=True)
    bank = build_test_bank(c)
    bank = bank.replace(goal_path=path_field.bank_fields(bank, c))
    env = NavEnv(c, bank, episode_steps=40)
    trajs, ok = speed_profile.demonstrator_runs(c, bank, env, 0, jax.random.split(
        jax.random.PRNGKey(0), 3), 40)
    assert len(trajs) == 3 and ok.shape == (3,)
    start = np.asarray(bank.pairs[0, 0, :2])
    for t in trajs:
        assert t.shape == (41, 2), t.shape  # no run ends within 40 steps of a 23 m goal
        assert np.allclose(t[0], start)
        step = np.linalg.norm(np.diff(t, axis=0), axis=1)
        assert step.max() <= c.v_max * c.dt + 1e-5 and step.sum() > 1.0
