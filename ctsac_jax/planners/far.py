"""Baseline 2: optimistic replanning in the manner of FAR Planner (Yang et al. 2022).

FAR Planner keeps a visibility graph of the observed obstacles, treats unknown space as free and
replans as the scan reveals more. We keep those properties on a grid: a Dijkstra search from the
goal over the observed map, inflated by the body radius plus a margin, with unknown cells free,
redone every few steps and whenever new obstacles block the current path. A dead end is
therefore entered while its base is unseen and left as soon as the scan shows it closed: the
cost-to-go then points back out through its opening. DWA follows the path. When even the tight
margin finds no path, the map is forgotten, since a goal that looks enclosed is more likely
sealed by noise or by a moving disc's trail than truly unreachable (the goal always is).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ctsac_jax.planners.follower import FollowParams, PathFollower
from ctsac_jax.planners.grid_search import GridGraph, read_path


@dataclasses.dataclass(frozen=True)
class FARParams:
    soft_clear: float = 1.0  # beyond this clearance, m, a cell costs only its length
    soft_weight: float = 2.0  # extra cost factor of a cell at the inflated boundary


class FARPlanner(PathFollower):
    name = "far"

    def __init__(self, cfg, seed: int = 0, far: FARParams = FARParams(),
                 follow: FollowParams | None = None, **kw):
        super().__init__(cfg, seed, follow=follow or FollowParams(replan_every=5), **kw)
        self.far = far
        self.graph = GridGraph(self.map.n)

    def reset(self, goal):
        super().reset(goal)
        self.n_forget = 0

    def plan(self, pos):
        clear = self.map.clearance()
        blocked = ~self.free_cells(pos)  # around the robot only the body radius is needed
        f = self.far
        pen = f.soft_weight * np.clip((f.soft_clear - clear) / (f.soft_clear - self.r_plan), 0, 1)
        goal = int(self.map.flat_cells(self.goal))
        dist, pred = self.graph.search(blocked, goal, pen)
        # Leave from the robot's cell, or where that is blocked (it drifted into the margin),
        # from the nearest reachable cell it can drive to in a straight line.
        start = int(self.map.flat_cells(pos))
        if not np.isfinite(dist[start]):
            cand = np.flatnonzero(np.isfinite(dist))
            off = np.linalg.norm(self.map.cell_centre(cand) - pos, axis=-1)
            cand, off = cand[off < self.fp.relax_within], off[off < self.fp.relax_within]
            cand = cand[np.argsort(off)]
            ok = self.map.segments_in(~blocked, np.broadcast_to(pos, (cand.size, 2)),
                                      self.map.cell_centre(cand))
            if not ok.any():
                return None
            start = int(cand[np.argmax(ok)])
        flat = read_path(pred, start, goal)
        if flat is None:
            return None
        pts = self.map.cell_centre(flat)
        return np.concatenate([pos[None], pts[:-1], self.goal[None]])

    def _no_path(self):
        # The goal looks enclosed: it may be sealed by stale or noisy evidence. Forget the map
        # (the next scans rebuild what is in view) so that the next attempt can try again.
        if self.map.occupied.any():
            self.map.reset()
            self.n_forget += 1
