"""Shortest paths on an 8-connected occupancy grid (scipy's C Dijkstra, run from the goal).

One search from the goal gives the cost-to-go of every cell and a predecessor tree, so a path
can be read off from wherever the robot is without searching again. Edges are weighted by
length times (1 + node penalty), the penalty rising near obstacles so that paths keep to the
middle of corridors, where DWA can follow them. A diagonal move needs both cells it cuts past to
be free, so a path never squeezes between two blocked cells that touch at a corner.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra


class GridGraph:
    def __init__(self, n: int):
        self.n = n
        ys, xs = np.mgrid[0:n, 0:n]
        rows, cols, lens, side_a, side_b = [], [], [], [], []
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            ok = (ys + dy < n) & (xs + dx >= 0) & (xs + dx < n)
            a = (ys * n + xs)[ok]
            b = ((ys + dy) * n + xs + dx)[ok]
            rows.append(a)
            cols.append(b)
            lens.append(np.full(a.size, np.hypot(dx, dy)))
            # the two orthogonal neighbours a diagonal move passes between (itself if straight)
            side_a.append(((ys + dy) * n + xs)[ok] if dx and dy else a)
            side_b.append((ys * n + xs + dx)[ok] if dx and dy else b)
        self.rows, self.cols = np.concatenate(rows), np.concatenate(cols)
        self.lens = np.concatenate(lens)
        self.side_a, self.side_b = np.concatenate(side_a), np.concatenate(side_b)

    def search(self, blocked, goal: int, penalty=None):
        """Cost-to-go (n*n,) in cells (inf where unreachable) and predecessors towards goal."""
        free = ~np.asarray(blocked, bool).reshape(-1)
        ok = free[self.rows] & free[self.cols] & free[self.side_a] & free[self.side_b]
        w = self.lens[ok]
        if penalty is not None:
            pen = np.asarray(penalty, float).reshape(-1)
            w = w * (1.0 + 0.5 * (pen[self.rows[ok]] + pen[self.cols[ok]]))
        N = self.n * self.n
        graph = csr_matrix((w, (self.rows[ok], self.cols[ok])), shape=(N, N))
        dist, pred = dijkstra(graph, directed=False, indices=goal, return_predecessors=True)
        if not free[goal]:
            dist = np.full(N, np.inf)
        return dist, pred


def read_path(pred, start: int, goal: int):
    """Flat cell indices from start to goal along the predecessor tree, or None."""
    path = [start]
    node = start
    for _ in range(pred.size):
        if node == goal:
            return np.asarray(path)
        node = pred[node]
        if node < 0:
            return None
        path.append(node)
    return None


def grid_path(blocked, start, goal, penalty=None, graph: GridGraph | None = None):
    """Path of (iy, ix) cells from start to goal (both (iy, ix)) avoiding blocked, or None."""
    blocked = np.asarray(blocked, bool)
    n = blocked.shape[0]
    graph = graph or GridGraph(n)
    s, g = start[0] * n + start[1], goal[0] * n + goal[1]
    if blocked.reshape(-1)[s]:
        return None
    dist, pred = graph.search(blocked, g, penalty)
    if not np.isfinite(dist[s]):
        return None
    flat = read_path(pred, s, g)
    return None if flat is None else np.stack([flat // n, flat % n], -1)
