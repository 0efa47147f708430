"""scripts/goal_excess.py: the shortest path's retreat from its closest approach to the goal, on
a field from the NumPy Dijkstra of envs/numpy_ref.py."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))

import goal_excess  # noqa: E402

from envs import numpy_ref  # noqa: E402

UNREACHABLE = 1e6  # path_field's; numpy_ref marks walls inf, above it


def wall_world():
    """20 x 20 cells of 1 m, a wall at column 10 from row 0 to row 15 (the gap: rows 16-19);
    start left of it, the goal right of it, both in row 1: the path climbs to row 16."""
    free = np.ones((20, 20), bool)
    free[:16, 10] = False
    start, goal = (8.5, 1.5), (11.5, 1.5)
    return free, numpy_ref.path_distance(free, goal, 1.0), start, goal


def test_excess_of_a_path_that_turns_back():
    # 10 m, then 5 m (the closest), then back out to 13 m, then the goal: 8 m of retreat.
    goal = (0.0, 0.0)
    path = np.array([[5.0, 0.0], [13.0, 0.0], [0.0, 0.0]])
    assert goal_excess.excess(path, (10.0, 0.0), goal) == pytest.approx(8.0)
    # Moving monotonically closer retreats by nothing.
    assert goal_excess.excess(np.array([[6.0, 0.0], [1.0, 0.0]]), (9.0, 0.0), goal) == 0.0


def test_trace_round_a_wall():
    free, field, start, goal = wall_world()
    path = goal_excess.trace(field, start, 1.0, UNREACHABLE)
    cells = np.floor(path).astype(int)  # (x, y) -> column, row
    assert all(free[r, c] for c, r in cells), "the path entered the wall"
    assert tuple(cells[-1]) == (11, 1), "the path does not end in the goal's cell"
    steps = np.abs(np.diff(cells, axis=0))
    assert steps.max() == 1 and np.all(steps.sum(1) >= 1), "not 8-connected steps"
    assert np.all(np.diff(field[cells[:, 1], cells[:, 0]]) < 0), "not a descent of the field"
    assert cells[:, 1].max() == 16, "the path does not pass through the gap's lowest row"
    # The closest approach before the climb is the path's first cell, (9.5, 2.5): 2.24 m; the
    # farthest point is the gap's cell above the wall, (10.5, 16.5): 15.03 m from the goal.
    far = max(math.hypot(x - goal[0], y - goal[1]) for x, y in path)
    assert far == pytest.approx(math.hypot(1.0, 15.0))
    assert goal_excess.excess(path, start, goal) == pytest.approx(far - math.hypot(2.0, 1.0))


def test_trace_from_a_blocked_cell_steps_out():
    free, field, _, goal = wall_world()
    path = goal_excess.trace(field, (10.5, 3.5), 1.0, UNREACHABLE)  # inside the wall
    c, r = np.floor(path[0]).astype(int)
    assert free[r, c] and abs(c - 10) == 1
