"""Baseline 1: RRT* on the observed map, DWA following its waypoints.

The tree grows over the whole arena with unknown space counted as free, so the first plan
towards an unseen goal is usually the straight line; as obstacles appear the plan is redrawn.
Edges keep the body radius plus `inflate` from every observed obstacle cell, and the path is
shortened by line-of-sight shortcuts, so it runs close along the inflated walls (the behaviour
the paper's Fig. 7 notes for RRT*).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ctsac_jax.planners.follower import FollowParams, PathFollower
from ctsac_jax.planners.rrt_star import RRTParams, rrt_star, shortcut


class RRTStarDWA(PathFollower):
    name = "rrt_star_dwa"

    def __init__(self, cfg, seed: int = 0, rrt: RRTParams = RRTParams(),
                 follow: FollowParams | None = None, **kw):
        super().__init__(cfg, seed, follow=follow or FollowParams(replan_every=50), **kw)
        self.rrt = rrt
        # Samples cover the arena; only the body radius at its edge is surely out of reach.
        self.lo = np.full(2, cfg.robot_radius)
        self.hi = np.full(2, cfg.arena_size - cfg.robot_radius)

    def plan(self, pos):
        mask = self.free_cells(pos)
        free = lambda p, q: self.map.segments_in(mask, p, q)  # noqa: E731
        if free(pos[None], self.goal[None])[0]:
            return np.stack([pos, self.goal])
        # No tree can join separate free regions: do not spend the samples finding that out.
        n = self.map.n
        label, _ = ndimage.label(mask.reshape(n, n), structure=np.ones((3, 3)))
        a, b = label.reshape(-1)[self.map.flat_cells(np.stack([pos, self.goal]))]
        if a == 0 or a != b:
            return None
        path = rrt_star(free, pos, self.goal, self.lo, self.hi, self.rng, self.rrt)
        return shortcut(path, free)
