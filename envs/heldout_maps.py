"""Held-out ROS maps: a fixed suite of map_server maps for evaluation only.

    python -m envs.heldout_maps OUT_DIR [--preview PNG]   # writes the suite; maps/heldout/ is it
    python -m ctsac_jax.evaluate RUN_DIR --maps maps/heldout --runs 20

NEVER TRAIN, TUNE OR SELECT CHECKPOINTS ON THESE MAPS. They measure how a policy does on maps it
has never seen (issue 17); a policy that has seen them measures nothing. The training world
generator (envs/worlds.py, build_bank) must not import this module or read maps/, and validation
during training must use other worlds: tests/test_heldout_maps.py checks the first part.

Four families, three maps each (different seeds), 20 m x 20 m with arena walls:
  office   rooms on two corridors joined by one or two connectors; doorways 1.3-1.6 m; desks
           and tables in the rooms; a sealed room left unknown (205), as map_saver writes it
  parking  rows of parked cars (double rows head to head and single rows) with cross aisles,
           empty bays (pockets), structural pillars between bays and in the aisles
  maze     a braided grid maze, corridors 1.6-2.0 m wide, dead ends left in place
  deadend  U-traps and cul-de-sacs between start and goal: a large U facing the start on the
           diagonal, a wall whose teeth make pockets open towards the start, or closed corridors
           pointing from the start towards the goal

Every map has its start (x, y, yaw) and goal (x, y) near opposite corners, in the map frame
(metres; the origins differ between maps), stored as extra keys of its YAML (`start`, `goal`,
`family`), which map_server and envs/maps.py ignore. Map k of a family is written at 0.05 m per
pixel for k = 1 and at 0.1 m otherwise.

Each map is accepted only if its pair is reachable by the robot with its clearance: a route
through cells whose body clearance (envs.grid.body_clearance, the env's own lower bound) is at
least env.robot_radius + env.clearance (0.55 m by default; doorways and corridors at least about
1.2 m wide) joins start and goal (8-connected shortest path, ctsac_jax.planners.GridGraph), and
that route is at most MAX_ROUTE m (40 m in mazes, 45 m otherwise), so that 1000 steps at 1 m/s
leave room for detours into dead ends. Dead-end maps must also block the straight line from
start to goal. A layout that fails is drawn again from the next sub-seed; everything comes from
numpy.random.default_rng with fixed seeds, so the files are identical on every run
(tests/test_heldout_maps.py checks it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

FAMILIES = ("office", "parking", "maze", "deadend")
MAPS_PER_FAMILY = 3
SIZE = 20.0  # metres per side
BORDER = 0.2  # arena wall thickness, m
RESOLUTIONS = (0.1, 0.05, 0.1)  # m per pixel of map k of each family
# Map-frame coordinates of the image's bottom-left corner, by map index within a family.
ORIGINS = ((0.0, 0.0), (-10.0, -10.0), (-3.7, -15.25))
# m: the longest accepted start-goal route. A maze's is shorter: a robot that does not know the
# maze also drives into its dead ends (the FAR-style planner's path was twice the route).
MAX_ROUTE = dict(office=45.0, parking=45.0, maze=40.0, deadend=45.0)
MAX_TRIES = 200
BASE_SEED = 17_000
FREE, UNKNOWN, OCCUPIED = 254, 205, 0  # map_saver's pixel values


# ---- drawing ---------------------------------------------------------------------------------
class Canvas:
    """Occupied and unknown masks [iy, ix] (row 0 at the bottom) of a SIZE x SIZE m map."""

    def __init__(self, res: float):
        self.res = res
        self.n = int(round(SIZE / res))
        c = (np.arange(self.n) + 0.5) * res
        self.X, self.Y = np.meshgrid(c, c, indexing="xy")
        self.occ = np.zeros((self.n, self.n), bool)
        self.unknown = np.zeros((self.n, self.n), bool)
        self.box(0, 0, SIZE, BORDER), self.box(0, SIZE - BORDER, SIZE, SIZE)
        self.box(0, 0, BORDER, SIZE), self.box(SIZE - BORDER, 0, SIZE, SIZE)

    def _mask(self, x0, y0, x1, y1):
        x0, x1 = sorted((x0, x1))
        y0, y1 = sorted((y0, y1))
        return (self.X >= x0) & (self.X <= x1) & (self.Y >= y0) & (self.Y <= y1)

    def box(self, x0, y0, x1, y1, value=True):
        m = self._mask(x0, y0, x1, y1)
        self.occ[m] = value
        if value:
            self.unknown[m] = False

    def clear(self, x0, y0, x1, y1):
        self.box(x0, y0, x1, y1, False)

    def rbox(self, cx, cy, hx, hy, angle):
        """A rectangle of half sizes hx (along `angle`) and hy, centred at (cx, cy)."""
        c, s = math.cos(angle), math.sin(angle)
        dx, dy = self.X - cx, self.Y - cy
        u, v = c * dx + s * dy, -s * dx + c * dy
        self.occ |= (np.abs(u) <= hx) & (np.abs(v) <= hy)

    def wall(self, p, q, t):
        """A straight wall of thickness t from p to q (its ends extended by t / 2)."""
        p, q = np.asarray(p, float), np.asarray(q, float)
        d = q - p
        L = float(np.hypot(*d))
        self.rbox(*(p + q) / 2, L / 2 + t / 2, t / 2, math.atan2(d[1], d[0]))

    def disc(self, cx, cy, r):
        self.occ |= (self.X - cx) ** 2 + (self.Y - cy) ** 2 <= r * r

    def fill_unknown(self, x0, y0, x1, y1):
        m = self._mask(x0, y0, x1, y1) & ~self.occ
        self.unknown |= m

    def blocked(self):
        return self.occ | self.unknown

    def image(self):
        """map_saver's PGM pixels: row 0 at the top."""
        px = np.full(self.occ.shape, FREE, np.uint8)
        px[self.unknown] = UNKNOWN
        px[self.occ] = OCCUPIED
        return px[::-1].copy()


def u_trap(cv: Canvas, centre, inner: float, depth: float, phi: float, t: float = 0.2):
    """A U-shaped dead end centred at `centre`, inner width `inner`, arms `depth` long, open
    towards the direction phi (its base on the far side)."""
    u = np.array([math.cos(phi), math.sin(phi)])
    n = np.array([-u[1], u[0]])
    c = np.asarray(centre, float)
    base = c - u * depth / 2
    half = inner / 2 + t / 2
    cv.wall(base - n * half, base + n * half, t)
    for s in (-1, 1):
        cv.wall(base + s * n * half, base + s * n * half + u * depth, t)


# ---- the families (canonical frame: start near (0, 0), goal near (SIZE, SIZE)) -----------------
def _near(p, pts, r):
    return any(math.hypot(p[0] - q[0], p[1] - q[1]) < r for q in pts)


def _split(rng, lo, hi, wmin, wmax):
    """Cut [lo, hi] into pieces wmin-wmax long (the last piece takes the rest)."""
    cuts = [lo]
    while hi - cuts[-1] > wmax:
        w = rng.uniform(wmin, wmax)
        if hi - (cuts[-1] + w) < wmin:
            w = (hi - cuts[-1]) / 2
        cuts.append(cuts[-1] + w)
    return cuts + [hi]


def office(cv: Canvas, rng, variant: int):
    B, S = BORDER, SIZE
    t = float(rng.uniform(0.12, 0.2))
    wc = float(rng.uniform(1.8, 2.4))
    yA0 = B + rng.uniform(4.0, 5.2)
    yA1 = yA0 + wc
    yB1 = S - B - rng.uniform(4.0, 5.2)
    yB0 = yB1 - wc
    start, goal = (1.2, 1.2), (S - 1.2, S - 1.2)
    for y in (yA0, yA1, yB0, yB1):
        cv.box(0, y - t / 2, S, y + t / 2)
    # Connectors between the corridors through the middle band.
    n_conn = 1 + int(rng.random() < 0.5)
    conns = []
    for k in range(n_conn):
        lo, hi = (B + 0.5, S / 2 - 2.5) if k == 0 else (S / 2 + 0.5, S - B - 2.5)
        if n_conn == 1:
            lo, hi = B + 0.5, S - B - 2.5
        x0 = float(rng.uniform(lo, hi))
        conns.append((x0, x0 + float(rng.uniform(1.8, 2.4))))
    for x0, x1 in conns:
        cv.clear(x0, yA1 - t, x1, yB0 + t)
        cv.box(x0 - t / 2, yA1, x0 + t / 2, yB0)
        cv.box(x1 - t / 2, yA1, x1 + t / 2, yB0)
    # Rooms: (x0, x1, y0, y1, door sides) per band.
    rooms = []
    for y0, y1, sides in ((B, yA0, ("top",)), (yB1, S - B, ("bottom",))):
        xs = _split(rng, B, S - B, 3.2, 6.0)
        rooms += [(a, b, y0, y1, sides) for a, b in zip(xs[:-1], xs[1:])]
    segs, x = [], B
    for x0, x1 in sorted(conns):
        segs.append((x, x0)), segs.append(None)
        x = x1
    segs.append((x, S - B))
    mid = []
    for seg in segs:
        if seg is None:
            continue
        if seg[1] - seg[0] < 3.2:  # a narrow leftover: a closet without a door
            mid.append((seg[0], seg[1], yA1, yB0, ()))
            continue
        xs = _split(rng, seg[0], seg[1], 3.2, 6.0)
        mid += [(a, b, yA1, yB0, ("bottom", "top")) for a, b in zip(xs[:-1], xs[1:])]
    sealed = None
    doorable = [i for i, r in enumerate(mid) if r[4]]
    if len(doorable) >= 3:
        sealed = doorable[int(rng.integers(len(doorable)))]
    doors = []
    for i, (x0, x1, y0, y1, sides) in enumerate(rooms + mid):
        cv.box(x0 - t / 2, y0, x0 + t / 2, y1)
        cv.box(x1 - t / 2, y0, x1 + t / 2, y1)
        is_mid = i >= len(rooms)
        if (is_mid and i - len(rooms) == sealed) or not sides:
            cv.fill_unknown(x0 + t / 2, y0 + t / 2, x1 - t / 2, y1 - t / 2)
            continue
        if is_mid:
            pick = rng.random()
            sides = sides if pick < 0.3 else (sides[int(pick < 0.65)],)
        for side in sides:
            w = float(rng.uniform(1.3, 1.6))
            lo, hi = x0 + t / 2 + 0.3, x1 - t / 2 - 0.3 - w
            if hi <= lo:
                lo = hi = (x0 + x1 - w) / 2
            d0 = float(rng.uniform(lo, hi))
            yw = y1 if side == "top" else y0
            cv.clear(d0, yw - t, d0 + w, yw + t)
            doors.append((d0 + w / 2, yw))
        # Furniture: desks against nothing in particular, and a round table now and then.
        for _ in range(int(rng.integers(0, 4))):
            hw, hh = rng.uniform(0.6, 0.8), rng.uniform(0.3, 0.4)
            if rng.random() < 0.5:
                hw, hh = hh, hw
            cx = rng.uniform(x0 + t / 2 + hw + 0.05, x1 - t / 2 - hw - 0.05)
            cy = rng.uniform(y0 + t / 2 + hh + 0.05, y1 - t / 2 - hh - 0.05)
            if _near((cx, cy), doors + [start, goal], 2.0):
                continue
            if rng.random() < 0.25:
                cv.disc(cx, cy, float(rng.uniform(0.35, 0.5)))
            else:
                cv.box(cx - hw, cy - hh, cx + hw, cy + hh)
    return start, goal


def parking(cv: Canvas, rng, variant: int):
    B, S = BORDER, SIZE
    L = float(rng.uniform(4.2, 4.5))  # bay depth
    slot = float(rng.uniform(2.4, 2.7))  # bay width
    start, goal = (1.3, 1.3), (S - 1.3, S - 1.3)
    keep_free = [start, goal]
    # Bands from the bottom: ("aisle", h) or ("row", h, facing) or ("double", h).
    aisles_h = S - 2 * B - 3 * L  # two aisles share what the three bay depths leave
    a1 = aisles_h / 2 + float(rng.uniform(-0.25, 0.25))
    if variant % 2 == 0:
        bands = [("aisle", a1), ("double", 2 * L), ("aisle", aisles_h - a1), ("row", L)]
    else:
        bands = [("row", L), ("aisle", a1), ("double", 2 * L), ("aisle", aisles_h - a1)]
    nx = int((S - 2 * B) // slot)
    x_left = B + (S - 2 * B - nx * slot) / 2
    # Cross aisles through the double row: one or two, as whole bays left out.
    cross = set()
    n_cross = 1 + int(rng.random() < 0.6)
    for k in range(n_cross):
        i = int(rng.integers(1, nx - 2))
        cross |= {i, i + 1}
    open_ends = rng.random(2) < 0.5
    y = B
    pillar_rows, aisles = [], []
    for kind, h in bands:
        y0, y1 = y, y + h
        y = y1
        if kind == "aisle":
            aisles.append((y0, y1))
            continue
        halves = [(y0, y0 + L), (y0 + L, y1)] if kind == "double" else [(y0, y1)]
        for hy0, hy1 in halves:
            for i in range(nx):
                bx0 = x_left + i * slot
                if kind == "double" and (i in cross or (i == 0 and open_ends[0])
                                         or (i == nx - 1 and open_ends[1])):
                    continue
                cx, cy = bx0 + slot / 2, (hy0 + hy1) / 2
                if _near((cx, cy), keep_free, 3.2) or rng.random() < 0.2:
                    continue  # an empty bay
                car_w = float(rng.uniform(1.75, 1.9)) / 2
                car_l = (L - float(rng.uniform(0.3, 0.6))) / 2
                cv.rbox(cx + rng.uniform(-0.15, 0.15), cy + rng.uniform(-0.2, 0.2), car_w, car_l,
                        float(rng.uniform(-0.05, 0.05)))
        # Pillars on the bay lines every third bay, at the back of the bays.
        py = y0 + L if kind == "double" else (y1 if y1 < S - B - 0.5 else y0)
        pillar_rows.append(py)
    p = float(rng.uniform(0.25, 0.3))
    for py in pillar_rows:
        for i in range(0, nx + 1, 3):
            px = x_left + i * slot
            if not _near((px, py), keep_free, 2.0) and B + 0.5 < py < S - B - 0.5:
                cv.box(px - p, py - p, px + p, py + p)
    # A row of pillars (lamp posts, columns) along the middle of the widest aisle.
    y0, y1 = max(aisles, key=lambda a: a[1] - a[0])
    for px in np.arange(x_left + 1.5 * slot, S - B - 1.0, 3 * slot):
        py = (y0 + y1) / 2 + rng.uniform(-0.3, 0.3)
        if not _near((px, py), keep_free, 2.0):
            cv.disc(px, py, p)
    return start, goal


def maze(cv: Canvas, rng, variant: int):
    N = (10, 11, 9)[variant % 3]
    pitch = SIZE / N
    t = 0.2
    # Perfect maze by depth-first search, then braided: a fraction of the walls removed.
    walls = {((i, j), (i + 1, j)) for i in range(N - 1) for j in range(N)}
    walls |= {((i, j), (i, j + 1)) for i in range(N) for j in range(N - 1)}
    seen, stack = {(0, 0)}, [(0, 0)]
    while stack:
        i, j = stack[-1]
        nbrs = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if 0 <= i + di < N and 0 <= j + dj < N and (i + di, j + dj) not in seen]
        if not nbrs:
            stack.pop()
            continue
        nb = nbrs[int(rng.integers(len(nbrs)))]
        walls.discard(tuple(sorted(((i, j), nb))))
        seen.add(nb)
        stack.append(nb)
    walls = sorted(walls)
    keep = rng.random(len(walls)) >= rng.uniform(0.15, 0.25)
    for ((i0, j0), (i1, j1)), k in zip(walls, keep):
        if not k:
            continue
        if i1 > i0:  # a wall on the line x = i1 * pitch between cells (i0, j) and (i1, j)
            x = i1 * pitch
            cv.box(x - t / 2, j0 * pitch - t / 2, x + t / 2, (j0 + 1) * pitch + t / 2)
        else:
            yv = j1 * pitch
            cv.box(i0 * pitch - t / 2, yv - t / 2, (i0 + 1) * pitch + t / 2, yv + t / 2)
    c0 = (BORDER + pitch - t / 2) / 2
    return (c0, c0), (SIZE - c0, SIZE - c0)


def deadend(cv: Canvas, rng, variant: int):
    B, S = BORDER, SIZE
    start, goal = (1.3, 1.3), (S - 1.3, S - 1.3)
    diag = math.atan2(goal[1] - start[1], goal[0] - start[0])
    toward_start = diag + math.pi
    if variant % 3 == 0:
        # A large U on the diagonal, open towards the start; small ones scattered around it.
        f = rng.uniform(0.45, 0.55)
        c = np.array(start) + f * (np.array(goal) - np.array(start))
        u_trap(cv, c, rng.uniform(3.0, 4.0), rng.uniform(4.5, 5.5),
               toward_start + rng.uniform(-0.2, 0.2), 0.25)
        placed = [tuple(c)]
        for _ in range(40):
            if len(placed) >= 4:
                break
            p = rng.uniform(3.5, S - 3.5, 2)
            if _near(p, placed, 5.5) or _near(p, [start, goal], 4.5):
                continue
            phi = math.atan2(start[1] - p[1], start[0] - p[0]) + rng.uniform(-0.5, 0.5)
            u_trap(cv, p, rng.uniform(1.8, 2.4), rng.uniform(2.0, 3.0), phi)
            placed.append(tuple(p))
    elif variant % 3 == 1:
        # A wall across the arena with one gap at an end; teeth below it make pockets that open
        # towards the start; a U near the goal faces the gap.
        yw = float(rng.uniform(9.0, 11.0))
        gap = float(rng.uniform(1.8, 2.2))
        right = rng.random() < 0.5
        if right:
            cv.box(0, yw - 0.1, S - B - gap, yw + 0.1)
            xs = np.arange(3.0, S - B - gap - 1.0, rng.uniform(2.2, 2.8))
        else:
            cv.box(B + gap, yw - 0.1, S, yw + 0.1)
            xs = np.arange(B + gap + 2.0, S - 2.0, rng.uniform(2.2, 2.8))
        for x in xs:
            cv.box(x - 0.1, yw - rng.uniform(3.0, 4.5), x + 0.1, yw)
        gx = S - B - gap / 2 if right else B + gap / 2
        c = ((gx + goal[0]) / 2 + rng.uniform(-1.0, 1.0), yw + rng.uniform(4.0, 5.0))
        u_trap(cv, c, rng.uniform(1.8, 2.4), rng.uniform(2.0, 2.8),
               math.atan2(yw - c[1], gx - c[0]))
    else:
        # Closed corridors pointing from the start towards the goal, side by side; an L-shaped
        # wall and a U near the goal.
        u = np.array([math.cos(diag), math.sin(diag)])
        n = np.array([-u[1], u[0]])
        w = float(rng.uniform(1.8, 2.1))
        length = float(rng.uniform(6.0, 8.0))
        entry = np.array(start) + u * rng.uniform(3.2, 3.8)
        for k in (-1, 0, 1)[: 2 + int(rng.random() < 0.5)]:
            a = entry + n * k * (w + 0.2)
            for s in (-0.5, 0.5):
                cv.wall(a + n * s * w, a + n * s * w + u * length, 0.2)
            cv.wall(a + u * length - n * w / 2, a + u * length + n * w / 2, 0.2)
        corner = np.array(start) + u * (length + 6.5) + n * rng.uniform(-1.0, 1.0)
        cv.wall(corner, corner - n * rng.uniform(3.0, 4.0), 0.2)
        cv.wall(corner, corner + u * rng.uniform(1.5, 2.5), 0.2)
        c = np.array(goal) - u * rng.uniform(3.5, 4.0) + n * rng.uniform(2.5, 3.0)
        u_trap(cv, c, rng.uniform(1.8, 2.2), rng.uniform(2.0, 2.5), toward_start)
    return start, goal


GENERATORS = dict(office=office, parking=parking, maze=maze, deadend=deadend)


# ---- checks ----------------------------------------------------------------------------------
def _cell(p, res, n):
    return min(max(int(p[1] / res), 0), n - 1), min(max(int(p[0] / res), 0), n - 1)


def route(blocked, res: float, start, goal, need: float):
    """The shortest 8-connected route (m) from start to goal (metres from the grid's corner)
    through cells whose body clearance is at least `need`, its cells, and the clearance grid;
    (inf, None, clear) where there is none."""
    import jax.numpy as jnp

    from ctsac_jax.planners.grid_search import GridGraph, read_path
    from envs import grid

    h, w = blocked.shape
    n = max(h, w)
    sq = np.ones((n, n), bool)
    sq[:h, :w] = blocked
    clear = np.asarray(grid.body_clearance(jnp.asarray(sq), res))
    si, gi = _cell(start, res, n), _cell(goal, res, n)
    ok = clear >= need
    if not (ok[si] and ok[gi]):
        return math.inf, None, clear
    dist, pred = GridGraph(n).search(~ok, gi[0] * n + gi[1])
    s = si[0] * n + si[1]
    if not np.isfinite(dist[s]):
        return math.inf, None, clear
    return float(dist[s]) * res, read_path(pred, s, gi[0] * n + gi[1]), clear


def bottleneck(clear, res: float, start, goal) -> float:
    """The largest clearance c (m, to 1 cm) such that start and goal are 4-connected through
    cells of clearance >= c: half the narrowest opening on the widest route, roughly."""
    from scipy import ndimage

    n = clear.shape[0]
    si, gi = _cell(start, res, n), _cell(goal, res, n)
    lo, hi = 0.0, float(min(clear[si], clear[gi]))
    while hi - lo > 0.01:
        mid = (lo + hi) / 2
        lab, _ = ndimage.label(clear >= mid)
        lo, hi = (mid, hi) if lab[si] == lab[gi] != 0 else (lo, mid)
    return lo


def straight_blocked(clear, res: float, start, goal, radius: float) -> bool:
    """Whether driving the straight line from start to goal would touch an obstacle."""
    n = clear.shape[0]
    k = int(math.hypot(goal[0] - start[0], goal[1] - start[1]) / (res / 2)) + 2
    for f in np.linspace(0, 1, k):
        p = (start[0] + f * (goal[0] - start[0]), start[1] + f * (goal[1] - start[1]))
        if clear[_cell(p, res, n)] < radius:
            return True
    return False


def _transform(cv: Canvas, start, goal, code: int):
    """One of the 8 symmetries of the square (bit 0: mirror x, 1: mirror y, 2: swap x and y)
    applied to the canvas and the points."""
    def pt(p):
        x, y = p
        if code & 4:
            x, y = y, x
        if code & 1:
            x = SIZE - x
        if code & 2:
            y = SIZE - y
        return (x, y)

    for name in ("occ", "unknown"):
        a = getattr(cv, name)
        if code & 4:
            a = a.T
        if code & 1:
            a = a[:, ::-1]
        if code & 2:
            a = a[::-1]
        setattr(cv, name, np.ascontiguousarray(a))
    return pt(start), pt(goal)


def make_map(family: str, index: int, need: float, radius: float):
    """(canvas, start (x, y, yaw) and goal in the canvas frame, route length, route cells,
    clearance grid, sub-seed) of map `index` of `family`: the first sub-seed whose layout
    passes the checks."""
    res = RESOLUTIONS[index % len(RESOLUTIONS)]
    seed = BASE_SEED + 100 * FAMILIES.index(family) + index
    for sub in range(MAX_TRIES):
        rng = np.random.default_rng([seed, sub])
        cv = Canvas(res)
        s, g = GENERATORS[family](cv, rng, index)
        s, g = _transform(cv, s, g, int(rng.integers(8)))
        yaw = round(float(rng.uniform(-math.pi, math.pi)), 2)
        s, g = (round(s[0], 2), round(s[1], 2)), (round(g[0], 2), round(g[1], 2))
        length, cells, clear = route(cv.blocked(), res, s, g, need)
        if not length <= MAX_ROUTE[family]:
            continue
        if family == "deadend" and not straight_blocked(clear, res, s, g, radius):
            continue
        return cv, (s[0], s[1], yaw), g, length, cells, clear, sub
    raise RuntimeError(f"{family} {index}: no layout passed the checks in {MAX_TRIES} tries")


def _fmt(v):
    return repr(round(float(v), 6))


def write_suite(out_dir: str, families=FAMILIES, per_family: int = MAPS_PER_FAMILY,
                verify: bool = True, log=print):
    """Writes NAME.pgm and NAME.yaml for every map, and suite.json (name, family, files, start,
    goal and the route figures) into out_dir; returns the suite.json entries. With verify, each
    written map is loaded back by envs.maps.MapWorld with its start and goal."""
    from envs.config import EnvConfig

    cfg = EnvConfig()
    need = cfg.robot_radius + cfg.clearance
    os.makedirs(out_dir, exist_ok=True)
    entries = []
    for fam in families:
        for k in range(per_family):
            name = f"{fam}_{k}"
            cv, s, g, length, _cells, clear, sub = make_map(fam, k, need, cfg.robot_radius)
            ox, oy = ORIGINS[k % len(ORIGINS)]
            start = [round(s[0] + ox, 2), round(s[1] + oy, 2), s[2]]
            goal = [round(g[0] + ox, 2), round(g[1] + oy, 2)]
            from PIL import Image

            Image.fromarray(cv.image()).save(os.path.join(out_dir, name + ".pgm"))
            text = (f"image: {name}.pgm\nresolution: {_fmt(cv.res)}\n"
                    f"origin: [{_fmt(ox)}, {_fmt(oy)}, 0.0]\nnegate: 0\n"
                    f"occupied_thresh: 0.65\nfree_thresh: 0.196\n"
                    f"# Held-out evaluation map (envs/heldout_maps.py): never train on it.\n"
                    f"family: {fam}\nstart: [{', '.join(_fmt(v) for v in start)}]\n"
                    f"goal: [{', '.join(_fmt(v) for v in goal)}]\n")
            with open(os.path.join(out_dir, name + ".yaml"), "w") as f:
                f.write(text)
            e = dict(name=name, family=fam, map=name + ".yaml", start=start, goal=goal,
                     resolution=cv.res, pixels=cv.n, origin=[ox, oy],
                     straight_m=round(math.hypot(g[0] - s[0], g[1] - s[1]), 2),
                     route_m=round(length, 2),
                     bottleneck_clearance_m=round(bottleneck(clear, cv.res, s, g), 2),
                     sub_seed=sub)
            if verify:
                from envs.maps import MapWorld

                MapWorld(os.path.join(out_dir, name + ".yaml"), cfg, start=start, goal=goal)
            entries.append(e)
            log(f"{name:10s} {cv.n} px at {cv.res} m  start {start}  goal {goal}  "
                f"straight {e['straight_m']:.1f} m  route {e['route_m']:.1f} m  "
                f"bottleneck clearance {e['bottleneck_clearance_m']:.2f} m")
    with open(os.path.join(out_dir, "suite.json"), "w") as f:
        f.write(suite_json(entries))
    return entries


def suite_json(entries) -> str:
    """suite.json's text: a note and one map per line."""
    note = ("held-out evaluation maps (envs/heldout_maps.py): never train, tune or select "
            "checkpoints on them")
    rows = ",\n".join("  " + json.dumps(e) for e in entries)
    return f'{{"note": {json.dumps(note)},\n "maps": [\n{rows}\n]}}\n'


def preview(out_dir: str, png: str, entries=None):
    """One picture of every map in out_dir's suite: occupancy, start, goal and the checked
    route (the clearance the pair was checked with)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from envs.config import EnvConfig
    from envs.maps import load_occupancy

    cfg = EnvConfig()
    entries = entries or json.load(open(os.path.join(out_dir, "suite.json")))["maps"]
    cols = len(FAMILIES)
    rows = math.ceil(len(entries) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 3.1 * rows), squeeze=False)
    order = sorted(range(len(entries)), key=lambda i: (entries[i]["name"].rsplit("_", 1)[1],
                                                       FAMILIES.index(entries[i]["family"])))
    for ax in axes.flat:
        ax.axis("off")
    for slot, i in enumerate(order):
        e = entries[i]
        ax = axes.flat[slot]
        occ, res, (ox, oy) = load_occupancy(os.path.join(out_dir, e["map"]))
        h, w = occ.shape
        ax.imshow(occ, origin="lower", extent=[ox, ox + w * res, oy, oy + h * res],
                  cmap="Greys", vmin=0, vmax=1.3, interpolation="nearest")
        s, g = e["start"], e["goal"]
        _, cells, _ = route(occ, res, (s[0] - ox, s[1] - oy), (g[0] - ox, g[1] - oy),
                            cfg.robot_radius + cfg.clearance)
        if cells is not None:
            n = max(h, w)
            ax.plot(ox + (cells % n + 0.5) * res, oy + (cells // n + 0.5) * res,
                    color="tab:blue", lw=0.8, alpha=0.7)
        ax.plot(s[0], s[1], "o", color="tab:green", ms=5)
        ax.plot([s[0], s[0] + math.cos(s[2])], [s[1], s[1] + math.sin(s[2])], color="k", lw=1)
        ax.plot(g[0], g[1], "*", color="gold", ms=10, markeredgecolor="k")
        ax.set_title(f"{e['name']} ({res:g} m/px): route {e['route_m']:.1f} m", fontsize=7)
        ax.axis("on"), ax.set_xticks([]), ax.set_yticks([])
    fig.suptitle("held-out maps (never trained on): start o, goal *, a route with the robot's "
                 "clearance", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=70)
    plt.close(fig)
    return png


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m envs.heldout_maps", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir", help="folder for the maps (the committed suite is maps/heldout)")
    ap.add_argument("--preview", metavar="PNG", help="also draw every map into one picture")
    ap.add_argument("--no-verify", action="store_true",
                    help="skip loading each written map back through envs.maps.MapWorld")
    a = ap.parse_args(argv)
    entries = write_suite(a.out_dir, verify=not a.no_verify)
    print(f"written: {len(entries)} maps and suite.json in {a.out_dir}")
    if a.preview:
        print(f"preview: {preview(a.out_dir, a.preview, entries)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
