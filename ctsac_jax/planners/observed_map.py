"""The occupancy map a classical planner builds from its own LiDAR scans (NumPy).

The planners may only use what the robot has sensed: a cell becomes occupied where a beam ended
in it, never from the world's ground truth. Cells a beam passed through lose evidence, so the
trails that moving discs leave behind fade instead of walling off a corridor for good. Unknown
cells count as free (the planners are optimistic), so the map holds only evidence of obstacles.

Grid convention as envs.grid: counts[iy, ix] covers [ix*c, (ix+1)*c) x [iy*c, (iy+1)*c).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage


@dataclasses.dataclass(frozen=True)
class MapParams:
    # A beam that reads within this of max range may be a noisy "no return", not an obstacle:
    # noise would otherwise paint a phantom ring at the range limit.
    no_return_margin: float = 0.1
    # Endpoints are pushed this far along the beam: the env reports where the beam enters the
    # occupied cell, exactly on its face, which rounding could put in the free cell before it.
    nudge: float = 0.01
    hit_gain: int = 2
    hit_cap: int = 6  # a wall seen for a while needs this many clearing passes to vanish
    clear_free: bool = True
    # Cells closer than this to a beam's end are not cleared: range noise of a few cm must not
    # erase the cell that the beam actually hit.
    clear_margin: float = 0.15


class ObservedMap:
    def __init__(self, cfg, params: MapParams = MapParams()):
        self.p = params
        self.c = float(cfg.cell_size)
        self.n = int(cfg.grid_size)
        self.max_range = float(cfg.max_range)
        half = self.c / 2
        self._steps = np.arange(1, int(np.ceil(self.max_range / half)) + 1) * half
        self.reset()

    def reset(self):
        self.counts = np.zeros((self.n, self.n), np.int16)
        self._occ = np.zeros((self.n, self.n), bool)
        self._clear = None

    # ---- building ---------------------------------------------------------------------------
    def flat_cells(self, pts):
        ix = np.clip(np.floor(pts[..., 0] / self.c).astype(np.int64), 0, self.n - 1)
        iy = np.clip(np.floor(pts[..., 1] / self.c).astype(np.int64), 0, self.n - 1)
        return iy * self.n + ix

    def hit_points(self, pose, ranges, angles):
        """World coordinates (M, 2) of the beams that returned from an obstacle."""
        r = np.asarray(ranges, float)
        hit = r < self.max_range - self.p.no_return_margin
        a = float(pose[2]) + np.asarray(angles, float)[hit]
        return np.stack([pose[0] + r[hit] * np.cos(a), pose[1] + r[hit] * np.sin(a)], -1)

    def update(self, pose, ranges, angles):
        """Adds one scan taken at pose (x, y, theta); returns its hit points (M, 2)."""
        pose = np.asarray(pose, float)
        r = np.asarray(ranges, float)
        a = pose[2] + np.asarray(angles, float)
        d = np.stack([np.cos(a), np.sin(a)], -1)
        flat = self.counts.reshape(-1)
        if self.p.clear_free:
            reach = r - self.p.clear_margin
            along = self._steps[None, :] < reach[:, None]  # (B, K)
            pts = pose[None, None, :2] + self._steps[None, :, None] * d[:, None, :]
            passed = np.zeros(flat.size, bool)
            passed[self.flat_cells(pts[along])] = True
            flat[passed] = np.maximum(flat[passed] - 1, 0)
        hit = r < self.max_range - self.p.no_return_margin
        ends = pose[None, :2] + (r[hit] + self.p.nudge)[:, None] * d[hit]
        idx = np.unique(self.flat_cells(ends))
        flat[idx] = np.minimum(flat[idx] + self.p.hit_gain, self.p.hit_cap)
        occ = self.counts > 0
        if not np.array_equal(occ, self._occ):
            self._occ, self._clear = occ, None
        return ends - self.p.nudge * d[hit]

    def mark(self, occupied):
        """Overwrites the evidence with a known grid (tests and warm starts)."""
        occ = np.asarray(occupied, bool)
        self.counts = np.where(occ, self.p.hit_cap, 0).astype(np.int16)
        self._occ, self._clear = occ, None

    # ---- queries ----------------------------------------------------------------------------
    @property
    def occupied(self) -> np.ndarray:
        return self._occ

    def clearance(self) -> np.ndarray:
        """(n, n) distance from each cell centre to the nearest observed obstacle cell, m.

        Centre-to-centre distance less half a cell: exact towards an axis-aligned face, at most
        0.2 cells optimistic towards a corner; the planners' margins absorb that."""
        if self._clear is None:
            if self._occ.any():
                dist = ndimage.distance_transform_edt(~self._occ) * self.c
                self._clear = np.maximum(dist - self.c / 2, 0.0)
            else:
                self._clear = np.full((self.n, self.n), np.inf)
        return self._clear

    def clearance_at(self, pts) -> np.ndarray:
        return self.clearance().reshape(-1)[self.flat_cells(np.asarray(pts, float))]

    def cell_centre(self, flat_idx) -> np.ndarray:
        flat_idx = np.asarray(flat_idx)
        return np.stack([(flat_idx % self.n + 0.5) * self.c, (flat_idx // self.n + 0.5) * self.c],
                        -1)

    def free_cells(self, radius: float, relax_at=None, relax_radius: float = 0.0,
                   relax_within: float = 0.0) -> np.ndarray:
        """Flat (n*n,) mask of the cells whose centre keeps `radius` from observed obstacles.

        Within `relax_within` of `relax_at` (the robot, which may have drifted into its own
        margin) only `relax_radius` is required, so that a plan can still leave from there."""
        clear = self.clearance()
        mask = clear >= radius
        if relax_at is not None and relax_within > 0:
            k = int(np.ceil(relax_within / self.c)) + 1
            ix, iy = int(relax_at[0] / self.c), int(relax_at[1] / self.c)
            xs = slice(max(ix - k, 0), min(ix + k + 1, self.n))
            ys = slice(max(iy - k, 0), min(iy + k + 1, self.n))
            cx = (np.arange(xs.start, xs.stop) + 0.5) * self.c - relax_at[0]
            cy = (np.arange(ys.start, ys.stop) + 0.5) * self.c - relax_at[1]
            near = np.hypot(cx[None, :], cy[:, None]) < relax_within
            mask[ys, xs] |= near & (clear[ys, xs] >= relax_radius)
        return mask.reshape(-1)

    def segments_in(self, mask, p, q) -> np.ndarray:
        """Whether each segment p[i] -> q[i] runs through cells of `mask` only (sampled every
        half cell, so a segment cannot skip a whole cell)."""
        p = np.atleast_2d(np.asarray(p, float))
        q = np.atleast_2d(np.asarray(q, float))
        p, q = np.broadcast_arrays(p, q)
        d = q - p
        length = np.sqrt((d * d).sum(-1).max(initial=0.0))
        k = max(2, int(np.ceil(length / (self.c / 2))) + 1)
        t = np.linspace(0.0, 1.0, k)[None, :, None]
        return np.all(mask[self.flat_cells(p[:, None, :] + t * d[:, None, :])], axis=-1)

    def segments_free(self, p, q, radius: float, **relax) -> np.ndarray:
        """Whether each segment p[i] -> q[i] keeps `radius` clearance (see free_cells)."""
        return self.segments_in(self.free_cells(radius, **relax), p, q)
