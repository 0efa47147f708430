"""RRT* (Karaman and Frazzoli 2011) in the plane, with batched collision checks.

Each iteration checks all its near segments in one vectorised call of `segments_free`, chooses
the cheapest collision-free parent and rewires the neighbours through the new node, pushing the
cost change down the rewired subtrees so that costs stay exact. The search stops after
`max_iter` samples, or `refine_iter` samples after the first path to the goal was found.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class RRTParams:
    max_iter: int = 1500
    refine_iter: int = 400
    step: float = 1.0  # steering distance, m
    goal_bias: float = 0.1
    # Near-neighbour radius gamma * sqrt(log n / n), capped; gamma above Karaman-Frazzoli's
    # bound 2 * sqrt(1.5 * area / pi) ~ 28 m for a 20 m x 20 m arena.
    gamma: float = 28.0
    max_radius: float = 2.5


def rrt_star(segments_free, start, goal, lo, hi, rng: np.random.Generator,
             params: RRTParams = RRTParams()):
    """Waypoints (P, 2) from start to goal, or None when no path was found.

    segments_free(p (k, 2), q (k, 2)) -> (k,) bool. lo, hi: corners of the sampling box."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    N = params.max_iter + 1
    nodes = np.empty((N, 2))
    cost = np.empty(N)
    parent = np.full(N, -1, np.int64)
    nodes[0], cost[0] = start, 0.0
    n = 1
    goal_nodes = []
    found_at = None
    for it in range(params.max_iter):
        if found_at is not None and it - found_at >= params.refine_iter:
            break
        q = goal if rng.random() < params.goal_bias else rng.uniform(lo, hi)
        diff = nodes[:n] - q
        d_all = np.sqrt((diff * diff).sum(-1))
        i = int(np.argmin(d_all))
        if d_all[i] < 1e-9:
            continue
        new = nodes[i] + (q - nodes[i]) * min(1.0, params.step / d_all[i])
        shrink = params.gamma * math.sqrt(math.log(n + 1) / (n + 1))
        r = max(params.step, min(params.max_radius, shrink))  # >= step: the nearest is near
        diff = nodes[:n] - new
        dn = np.sqrt((diff * diff).sum(-1))
        near = np.flatnonzero(dn <= r + 1e-9)
        free = segments_free(nodes[near], np.broadcast_to(new, (near.size, 2)))
        if not free.any():
            continue
        near, dn_near = near[free], dn[near[free]]
        via = cost[near] + dn_near
        best = int(np.argmin(via))
        nodes[n], cost[n], parent[n] = new, via[best], near[best]
        # Rewire: neighbours reached more cheaply through the new node adopt it as parent.
        better = cost[n] + dn_near < cost[near] - 1e-9
        for j, cj in zip(near[better], cost[n] + dn_near[better]):
            delta = cost[j] - cj
            parent[j] = n
            sub = np.array([j])
            while sub.size:
                cost[sub] -= delta
                sub = np.flatnonzero(np.isin(parent[:n], sub))
        if np.linalg.norm(new - goal) < 1e-6:
            goal_nodes.append(n)
            if found_at is None:
                found_at = it
        n += 1
    if not goal_nodes:
        return None
    node = min(goal_nodes, key=lambda k: cost[k])
    path = [node]
    while parent[path[-1]] >= 0 and len(path) <= n:
        path.append(int(parent[path[-1]]))
    return nodes[path[::-1]]


def shortcut(path, segments_free):
    """Greedy line-of-sight shortening: from each kept waypoint jump to the farthest visible."""
    if path is None or len(path) <= 2:
        return path
    out = [0]
    i = 0
    while i < len(path) - 1:
        rest = np.arange(i + 1, len(path))
        ok = segments_free(np.broadcast_to(path[i], (rest.size, 2)), path[rest])
        j = int(rest[np.flatnonzero(ok)[-1]]) if ok.any() else i + 1
        out.append(j)
        i = j
    return path[out]
