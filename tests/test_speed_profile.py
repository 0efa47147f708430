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
