"""scripts/level_success.py's wall clearance, by which it tells a collision with the static
world from one with a moving disc: the distance to the nearest occupied cell, against a
brute-force sampling of every occupied cell."""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))
import level_success  # noqa: E402


def test_wall_clearance_is_the_distance_to_the_nearest_occupied_cell():
    rng = np.random.default_rng(0)
    cell = 0.25
    occ = np.zeros((12, 16), bool)  # rows are y, columns x (the bank's layout)
    occ[2, 3] = occ[9, 14] = occ[5, 1] = True
    u = (np.arange(41) + 0.5) / 41
    iy, ix = np.nonzero(occ)
    samples = np.concatenate([np.stack(np.meshgrid((x + u) * cell, (y + u) * cell), -1)
                              .reshape(-1, 2) for y, x in zip(iy, ix)])
    for p in rng.uniform(0, [16 * cell, 12 * cell], (50, 2)):
        ref = np.linalg.norm(samples - p, axis=1).min()
        got = level_success.wall_clearance(occ, cell, p)
        inside = ref < cell / 41
        assert (got == 0.0) if inside else abs(got - ref) < cell / 41, (p, got, ref)
    assert level_success.wall_clearance(np.zeros((4, 4), bool), cell, (0.5, 0.5)) == np.inf


def test_the_disc_gap_is_read_at_each_discs_own_appearance_step():
    traj = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    pos = np.array([[2.0, 1.0], [5.0, 0.0], [0.0, 0.0]])
    rad = np.array([0.25, 0.5, 0.3])
    # disc 0 appears at step 2 (robot at (2, 0): 1 m - 0.25), disc 1 at step 0 (5 - 0.5);
    # disc 2 is off, and a disc appearing after the episode's end does not count
    got = level_success.disc_gap_at_appearance(traj, pos, rad, np.array([2, 0, 1]),
                                               np.array([True, True, False]))
    assert abs(got - 0.75) < 1e-9
    assert level_success.disc_gap_at_appearance(traj, pos, rad, np.array([3, 9, 0]),
                                                np.array([True, True, False])) is None
