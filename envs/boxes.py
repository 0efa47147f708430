"""An occupancy grid as a few axis-aligned rectangles that cover exactly its occupied cells.

A physics scene (envs/mjx_scene.py) needs walls and obstacles as solid geoms, and every geom
costs a collision pair and a ray test per beam, so one box per cell would be far too many.
Greedy meshing: at the first uncovered occupied cell (in scan order) take the longest run along
the first axis, then grow it along the second axis while the whole run stays occupied and
uncovered. The rectangles are disjoint and their union is the occupied set, so a point's
distance to the nearest box equals its distance to the nearest occupied cell (the kinematic
environment's collision rule, envs/nav_env.py). Both scan orders are tried and the one with
fewer rectangles is kept (a maze of vertical walls meshes better column-first).
"""

from __future__ import annotations

import numpy as np


def _greedy(occ: np.ndarray) -> np.ndarray:
    """Rectangles (M, 4) = iy0, ix0, iy1, ix1 (end exclusive), scanning rows then columns."""
    todo = occ.copy()
    h, w = occ.shape
    out = []
    for iy in range(h):
        ix = 0
        while ix < w:
            if not todo[iy, ix]:
                ix += 1
                continue
            x1 = ix
            while x1 < w and todo[iy, x1]:
                x1 += 1
            y1 = iy + 1
            while y1 < h and todo[y1, ix:x1].all():
                y1 += 1
            todo[iy:y1, ix:x1] = False
            out.append((iy, ix, y1, x1))
            ix = x1
    return np.asarray(out, np.int32).reshape(-1, 4)


def merge_cells(occ) -> np.ndarray:
    """Disjoint rectangles covering exactly the True cells of a 2-D grid indexed [iy, ix]:
    int32 (M, 4) rows iy0, ix0, iy1, ix1 (ends exclusive)."""
    occ = np.asarray(occ)
    if occ.ndim != 2 or occ.size == 0:
        raise ValueError(f"merge_cells: expected a non-empty 2-D occupancy grid, got shape "
                         f"{occ.shape}")
    occ = occ.astype(bool)
    rows = _greedy(occ)
    cols = _greedy(occ.T)[:, [1, 0, 3, 2]]  # meshed on the transpose: swap the axes back
    return rows if len(rows) <= len(cols) else cols


def cells_to_metres(rects: np.ndarray, cell: float) -> np.ndarray:
    """Rectangles (M, 4) of cells as (M, 4) float64 centre x, centre y, half x, half y in
    metres (cell (iy, ix) covers [ix*c, (ix+1)*c) x [iy*c, (iy+1)*c), envs/grid.py)."""
    r = np.asarray(rects, np.float64)
    y0, x0, y1, x1 = r[:, 0], r[:, 1], r[:, 2], r[:, 3]
    return np.stack([(x0 + x1) * cell / 2, (y0 + y1) * cell / 2,
                     (x1 - x0) * cell / 2, (y1 - y0) * cell / 2], -1)


def paint(rects: np.ndarray, shape) -> np.ndarray:
    """The grid the rectangles cover (int counts per cell, so overlaps show as 2)."""
    g = np.zeros(shape, np.int32)
    for y0, x0, y1, x1 in np.asarray(rects):
        g[y0:y1, x0:x1] += 1
    return g
