"""env.detour_share (ours, issue 24): detour starts checked against Dijkstra in NumPy, the
levels and pairs it must leave alone, and its refusals (envs/detour.py)."""

import dataclasses

import jax
import numpy as np
import pytest

from envs import numpy_ref, path_field
from envs.config import EnvConfig
from envs.detour import DETOUR_SPEED, lengthen_pairs
from envs.worlds import LEVELS, bank_from_occupancy, build_bank
from refusals import assert_refused

CFG = EnvConfig(worlds_per_level=2, pairs_per_world=4, progress_path=True, n_dynamic=0,
                detour_share=1.0, detour_levels=(6,), detour_ratio=1.5)
LEVEL6 = 5  # 0-based, as build_bank's levels
RANGE6 = [LEVELS[LEVEL6].pair_dist]


def _wall_world(cfg):
    """A wall across y = 10 m with one gap at x 2-3 m; the goal at (15, 12), above it."""
    G, c = cfg.grid_size, cfg.cell_size
    occ = np.zeros((G, G), bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[int(9.9 / c):int(10.1 / c), :] = True
    occ[int(9.9 / c):int(10.1 / c), int(2.0 / c):int(3.0 / c)] = False
    bank = bank_from_occupancy(cfg, occ, [(15.0, 14.0, 15.0, 12.0)], [0.0])
    return bank.replace(goal_path=path_field.bank_fields(bank, cfg))


def test_a_detour_start_against_dijkstra():
    bank = _wall_world(CFG)
    out, found = lengthen_pairs(jax.random.PRNGKey(0), bank, CFG, [LEVEL6], RANGE6)
    assert found.shape == (1, 4) and found[0, 0] and not found[0, 1:].any()  # n_pairs is 1
    start, goal = np.asarray(out.pairs[0, 0, :2]), np.asarray(out.pairs[0, 0, 2:])
    np.testing.assert_array_equal(goal, [15.0, 12.0])
    np.testing.assert_array_equal(out.pairs[0, 1:], bank.pairs[0, 1:])
    cc = path_field.coarse_cell(CFG)
    free = numpy_ref.coarse_free(bank.field[0], CFG.cell_size, CFG.robot_radius,
                                 path_field.PATH_FACTOR)
    ref = numpy_ref.path_distance(free, goal, cc)
    ij = (start / cc).astype(int)
    path = ref[ij[1], ij[0]] + np.linalg.norm(start - (ij + 0.5) * cc)
    straight = np.linalg.norm(start - goal)
    assert 6.0 <= straight  # level 6's range
    assert start[1] < 10.0, "below the wall: the only side with detours"
    assert path >= 1.5 * straight - 2 * cc, (path, straight)
    assert path <= DETOUR_SPEED * CFG.v_max * CFG.dt * CFG.max_steps[LEVEL6] + 2 * cc
    # clear of the walls as a start must be (the distance from its centre to the nearest
    # occupied cell's body, in NumPy)
    assert numpy_ref.body_distance(np.asarray(bank.occ[0], bool), CFG.cell_size, start) >= (
        CFG.robot_radius + CFG.clearance - 1e-6)
    # many keys: the starts spread over the detours the goal offers, not one cell
    starts = {tuple(np.asarray(lengthen_pairs(jax.random.PRNGKey(k), bank, CFG, [LEVEL6],
                                              RANGE6)[0].pairs[0, 0, :2])) for k in range(8)}
    assert len(starts) >= 6


def test_nothing_changes_where_it_is_off_or_impossible():
    bank = _wall_world(CFG)
    for cfg, levels in ((dataclasses.replace(CFG, detour_share=0.0), [LEVEL6]),
                        (dataclasses.replace(CFG, detour_levels=(4, 5)), [LEVEL6]),
                        (dataclasses.replace(CFG, detour_ratio=50.0), [LEVEL6])):
        out, found = lengthen_pairs(jax.random.PRNGKey(0), bank, cfg, levels, RANGE6)
        assert not found.any()
        np.testing.assert_array_equal(out.pairs, bank.pairs)


@pytest.mark.slow
def test_the_bank_keeps_the_other_levels_pairs():
    """Level 3 as drawn with and without detours; level 6's lengthened pairs are detours."""
    off = build_bank(jax.random.PRNGKey(3), dataclasses.replace(CFG, detour_share=0.0),
                     levels=(2, LEVEL6))
    on = build_bank(jax.random.PRNGKey(3), CFG, levels=(2, LEVEL6))
    np.testing.assert_array_equal(on.pairs[:2], off.pairs[:2])
    np.testing.assert_array_equal(on.goal_path, off.goal_path)
    moved = np.any(np.asarray(on.pairs[2:]) != np.asarray(off.pairs[2:]), axis=-1)
    assert moved.sum() >= 4
    for w, p in zip(*np.nonzero(moved)):
        s, g = on.pairs[2 + w, p, :2], on.pairs[2 + w, p, 2:]
        d = float(path_field.lookup(on.goal_path[2 + w, p], s, CFG))
        assert d >= 1.5 * float(np.linalg.norm(s - g)) - 1e-3


def test_refusals():
    assert_refused(["env.detour_share=1.5"], "env.detour_share", "must lie in [0, 1]")
    assert_refused(["env.detour_ratio=0.5"], "env.detour_ratio", "must be >= 1")
    assert_refused(["env.detour_levels=0,7"], "env.detour_levels", "must list levels")
    assert_refused(["env.detour_share=0.5", "env.progress_path=false"], "env.detour_share",
                   "set env.progress_path=true")
