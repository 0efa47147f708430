"""Procedural training worlds (levels 1-6) and the on-device world bank robots index into.

Each bank world stores its occupancy, a packed ray-marching field (clearance and free runs), and a
list of start/goal pairs that lie in the largest connected component of the space the robot's
body fits through, so every stored goal is reachable from its start. A reset draws a world of
the requested level, one of its pairs, a heading, dynamic obstacles and sensor imperfections;
regenerating the bank with a new key gives new layouts.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Optional, Tuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from envs import detour, grid, path_field
from envs.config import EnvConfig


@dataclasses.dataclass(frozen=True)
class LevelSpec:
    """Recipe of one training level (all counts are static maxima; ours)."""

    name: str
    boxes: Tuple[int, int] = (0, 0)
    box_half: Tuple[float, float] = (0.15, 0.5)
    discs: Tuple[int, int] = (0, 0)
    disc_radius: Tuple[float, float] = (0.2, 0.6)
    walls: int = 0  # parallel walls across the arena, each with gaps
    second_gap: float = 0.0  # probability that a wall's second gap is open
    blocker: float = 0.0  # probability that a random obstacle closes one of a wall's gaps
    traps: int = 0  # U-shaped dead ends, opening towards a start, goal behind
    dynamic: Tuple[int, int] = (0, 0)
    pair_dist: Tuple[float, float] = (2.0, 8.0)


# No upper bound: such a level draws pairs as far apart as its world allows (corner to corner:
# about 26 m in an empty 20 m arena, starts and goals kept clear of the walls).
ACROSS = math.inf

# Start-goal distances (ours): levels 1-3 stay within 16 m, as at ccf13c3 (levels 1-2
# unchanged); levels 4-6 reach across the arena, where the six test worlds' goals lie (14-23 m
# from the start). docs/worlds/pair_distances.png shows the drawn distances beside the test
# worlds' (python -m envs.render --pair-distances docs/worlds/pair_distances.png).
LEVELS = (
    LevelSpec("open room, few obstacles", boxes=(2, 5), pair_dist=(1.5, 5.0)),
    LevelSpec("obstacles of various sizes", boxes=(6, 12), box_half=(0.15, 1.2), discs=(3, 6),
              disc_radius=(0.2, 0.9), pair_dist=(3.0, 10.0)),
    LevelSpec("narrow passages", boxes=(3, 8), walls=2, second_gap=0.5, pair_dist=(4.0, 16.0)),
    LevelSpec("dead ends", boxes=(3, 8), traps=3, pair_dist=(3.0, 22.0)),
    LevelSpec("clutter and dynamic obstacles", boxes=(18, 30), box_half=(0.15, 0.45),
              discs=(8, 16), disc_radius=(0.15, 0.4), dynamic=(2, 4), pair_dist=(4.0, ACROSS)),
    LevelSpec("everything, paths a random obstacle may block", boxes=(6, 12), box_half=(0.15, 0.6),
              discs=(2, 6), walls=1, second_gap=1.0, blocker=0.5, traps=2, dynamic=(2, 4),
              pair_dist=(6.0, ACROSS)),
)

WALL_HALF = 0.1  # interior and border walls are 0.2 m thick (ours)


@flax.struct.dataclass
class WorldBank:
    occ: jax.Array  # (W, G, G) uint8
    field: jax.Array  # (W, G, G) uint32, envs.grid.pack_field (ray marching, clearance)
    pairs: jax.Array  # (W, P, 4) start xy, goal xy
    n_pairs: jax.Array  # (W,) int32, the first n_pairs pairs are valid
    spawn: jax.Array  # (W, P, 2) free reachable points where dynamic discs may start
    heading: jax.Array  # (W,) float32 start heading, NaN = draw at random
    n_dynamic: jax.Array  # (W,) int32 dynamic obstacles active in this world
    level_start: jax.Array  # (L,) first world of each level
    level_count: jax.Array  # (L,) worlds of each level
    # (W, P, Gc, Gc) path distance to each pair's goal (envs/path_field.py), only where
    # env.progress_path is on: None otherwise, and in banks not built by build_bank
    goal_path: Optional[jax.Array]

    @property
    def n_worlds(self) -> int:
        return self.occ.shape[0]


def _u(key, shape, lo, hi):
    return jax.random.uniform(key, shape, minval=lo, maxval=hi)


def _active(key, m, lo_hi):
    n = jax.random.randint(key, (), lo_hi[0], lo_hi[1] + 1)
    return (jnp.arange(m) < n).astype(jnp.float32)


SERPENTINE_END = (1.5, 4.0)  # m from the arena's edge: where a serpentine wall's gap is centred


def _along(vertical, a, p):
    """Points at `a` along walls at offsets p: (a, p) for walls along x, (p, a) along y."""
    return jnp.where(vertical, jnp.stack([p, a], -1), jnp.stack([a, p], -1))


def _wall_rows(cfg: EnvConfig, vertical, pos, active):
    """Walls across the whole arena at offsets pos: box rows (x, y, half length, half
    thickness, angle, active)."""
    S = cfg.arena_size
    ones = jnp.ones_like(pos)
    ang = jnp.where(vertical, np.pi / 2, 0.0)
    return jnp.concatenate([_along(vertical, ones * S / 2, pos), jnp.stack(
        [ones * S / 2, ones * WALL_HALF, ones * ang, active], -1)], -1)


def _gap_rows(centres, half, vertical, active):
    """Openings to carve through walls along y if `vertical`, else x: box rows (x, y, half
    width, 3 x the wall's half thickness, so the carve cuts clean through, angle, active);
    centres (..., 2)."""
    ones = jnp.ones_like(half)
    ang = jnp.where(vertical, np.pi / 2, 0.0)
    return jnp.concatenate([centres, jnp.stack(
        [half, ones * (3 * WALL_HALF), ones * ang, active], -1)], -1)


def _serpentine(key, cfg: EnvConfig, share: float):
    """Two parallel walls across the arena, one gap each at opposite ends (ours, issue 24):
    (walls (2, 6), gaps to carve (2, 6), whether this world is one; the rows' last column is
    their active flag). Drawn from its own key, so the level's other shapes stay as they are."""
    S = cfg.arena_size
    k_on, k_vert, k_pos, k_end, k_at, k_w = jax.random.split(key, 6)
    on = jax.random.bernoulli(k_on, share)
    vertical = jax.random.bernoulli(k_vert)
    pos = S * jnp.array([1.0, 2.0]) / 3 + _u(k_pos, (2,), -1.0, 1.0)
    # The first wall's gap at either end, the second's at the other.
    far_end = jnp.logical_xor(jax.random.bernoulli(k_end), jnp.array([False, True]))
    at = _u(k_at, (2,), *SERPENTINE_END)
    g = jnp.where(far_end, S - at, at)
    gw = _u(k_w, (2,), 0.4, 0.6)  # gap half-width: 0.8-1.2 m openings, as the levels' walls
    flag = jnp.full((2,), on, jnp.float32)
    walls = _wall_rows(cfg, vertical, pos, flag)
    gaps = _gap_rows(_along(vertical, g, pos), gw, vertical, flag)
    return walls, gaps, on


DEADEND_PAIRS = 8  # pairs of a dead-end world that start in its pocket: a quarter of 32
POCKET_DEPTH = (9.0, 12.0)  # m, opening to closed end: deeper than the LiDAR's 6 m
POCKET_HALF = (1.0, 1.6)  # m, inner half width: corridors 2-3.2 m wide
POCKET_IN = (1.0, 2.5)  # m a start lies inside the opening: its closed end 6.5-11 m ahead
POCKET_BEHIND = (1.5, 2.5)  # m the goal lies beyond the closed end


def _pocket(key, cfg: EnvConfig, share: float):
    """A dead end (ours, issue 24): a corridor closed at one end, deeper than the LiDAR
    reaches, and DEADEND_PAIRS start/goal pairs that start inside it near its opening with the
    goal behind its closed end, so that the way leads back out of the opening and round an
    arm, as T6's first corridor does. (walls (3, 6), pairs (DEADEND_PAIRS, 4), whether this
    world is one.) Drawn from its own key, so the level's other shapes stay as they are."""
    S, K = cfg.arena_size, DEADEND_PAIRS
    k_on, k_phi, k_c, k_d, k_h, k_in, k_ia, k_b, k_ba = jax.random.split(key, 9)
    on = jax.random.bernoulli(k_on, share)
    phi = _u(k_phi, (), -np.pi, np.pi)
    u = jnp.stack([jnp.cos(phi), jnp.sin(phi)])  # from the closed end to the opening
    n = jnp.stack([-u[1], u[0]])
    depth, half = _u(k_d, (), *POCKET_DEPTH), _u(k_h, (), *POCKET_HALF)
    # Centred a metre towards the opening, so the goal behind the closed end stays inside.
    tc = S / 2 + u * 1.0 + _u(k_c, (2,), -1.0, 1.0)
    t = WALL_HALF
    base = jnp.concatenate([tc - u * (depth / 2 + t), jnp.stack([t, half + 2 * t, phi, on])])
    arm = lambda s: jnp.concatenate([tc + s * (half + t) * n, jnp.stack(  # noqa: E731
        [depth / 2 + t, t, phi, on])])
    walls = jnp.stack([base, arm(1.0), arm(-1.0)]).astype(jnp.float32)
    inset = half - cfg.robot_radius - cfg.clearance
    starts = (tc + u * (depth / 2 - _u(k_in, (K, 1), *POCKET_IN))
              + n * _u(k_ia, (K, 1), -1.0, 1.0) * inset)
    goals = (tc - u * (depth / 2 + 2 * t + _u(k_b, (K, 1), *POCKET_BEHIND))
             + n * _u(k_ba, (K, 1), -2.0, 2.0))
    return walls, jnp.concatenate([starts, goals], -1), on


def _layout(key, spec: LevelSpec, cfg: EnvConfig, serpentine: float = 0.0,
            deadend: float = 0.0):
    """Random shapes of one world: boxes, discs, carved gaps, blockers, and anchor pairs; with
    `serpentine` > 0, that share of worlds has two serpentine walls instead of the level's;
    with `deadend` > 0, that share a pocket instead of them (and its pairs, returned last:
    (DEADEND_PAIRS, 4) with NaN where the world has none; None when deadend is 0)."""
    S = cfg.arena_size
    ks = iter(jax.random.split(key, 32))
    nb, nd = spec.boxes[1], spec.discs[1]
    boxes = jnp.stack([_u(next(ks), (nb,), 1.0, S - 1.0), _u(next(ks), (nb,), 1.0, S - 1.0),
                       _u(next(ks), (nb,), *spec.box_half), _u(next(ks), (nb,), *spec.box_half),
                       _u(next(ks), (nb,), 0.0, np.pi), _active(next(ks), nb, spec.boxes)], -1)
    discs = jnp.stack([_u(next(ks), (nd,), 1.0, S - 1.0), _u(next(ks), (nd,), 1.0, S - 1.0),
                       _u(next(ks), (nd,), *spec.disc_radius), _active(next(ks), nd, spec.discs)],
                      -1)
    # Parallel walls, each with two gaps; a blocker may close one of them.
    nw = spec.walls
    vertical = jax.random.bernoulli(next(ks))
    pos = S * (jnp.arange(nw) + 1.0) / (nw + 1) + _u(next(ks), (nw,), -1.0, 1.0)
    g1 = _u(next(ks), (nw,), 1.5, S / 2 - 1.0)
    g2 = _u(next(ks), (nw,), S / 2 + 1.0, S - 1.5)
    gw = _u(next(ks), (nw, 2), 0.4, 0.6)  # gap half-width: 0.8-1.2 m openings
    open2 = jax.random.bernoulli(next(ks), spec.second_gap, (nw,))
    block = jax.random.bernoulli(next(ks), spec.blocker, (nw,))
    which = jax.random.bernoulli(next(ks), 0.5, (nw,))

    ang = jnp.where(vertical, np.pi / 2, 0.0)
    ones = jnp.ones((nw,))
    walls = _wall_rows(cfg, vertical, pos, ones)
    gap_c = jnp.stack([_along(vertical, g1, pos), _along(vertical, g2, pos)], 1)  # (nw, 2, 2)
    gap_open = jnp.stack([ones, open2.astype(jnp.float32)], 1)
    carve = _gap_rows(gap_c, gw, vertical, gap_open).reshape(-1, 6)
    bsel = jnp.where(which, 1, 0)
    bc = gap_c[jnp.arange(nw), bsel]
    blockers = jnp.concatenate([bc, gw[jnp.arange(nw), bsel][:, None] + 0.15,
                                jnp.full((nw, 1), 0.3), jnp.full((nw, 1), ang),
                                (block & (gap_open[jnp.arange(nw), bsel] > 0))[:, None]], -1)
    if spec.blocker == 0.0:  # statically none: XLA would fold their all-false masks for seconds
        blockers = blockers[:0]
    # U-traps: opening towards +u, start in front of it, goal behind its base.
    nt = spec.traps
    tc = jnp.stack([_u(next(ks), (nt,), 4.0, S - 4.0), _u(next(ks), (nt,), 4.0, S - 4.0)], -1)
    phi = _u(next(ks), (nt,), -np.pi, np.pi)
    half_in = _u(next(ks), (nt,), 0.9, 1.5)
    depth = _u(next(ks), (nt,), 2.0, 3.5)
    u = jnp.stack([jnp.cos(phi), jnp.sin(phi)], -1)
    n = jnp.stack([-u[:, 1], u[:, 0]], -1)
    t = 0.08
    base = jnp.concatenate([tc - u * depth[:, None] / 2, jnp.stack(
        [jnp.full((nt,), t), half_in + 2 * t, phi, jnp.ones((nt,))], -1)], -1)
    arm_off = (half_in + t)[:, None] * n
    arm = lambda s: jnp.concatenate([tc + s * arm_off, jnp.stack(  # noqa: E731
        [depth / 2 + t, jnp.full((nt,), t), phi, jnp.ones((nt,))], -1)], -1)
    traps = jnp.concatenate([base, arm(1.0), arm(-1.0)], 0)
    starts = tc + u * (depth / 2 + _u(next(ks), (nt,), 1.5, 3.0))[:, None]
    goals = tc - u * (depth / 2 + _u(next(ks), (nt,), 1.0, 2.0))[:, None]
    anchors = jnp.concatenate([starts, goals], -1)
    if serpentine > 0:  # statically off otherwise: the levels' worlds stay bit for bit
        s_walls, s_gaps, on = _serpentine(jax.random.fold_in(key, 0x5E4), cfg, serpentine)
        keep = lambda rows: rows.at[:, -1].multiply(1.0 - on)  # noqa: E731
        walls, carve, blockers = keep(walls), keep(carve), keep(blockers)
        walls, carve = jnp.concatenate([walls, s_walls]), jnp.concatenate([carve, s_gaps])
    tail = None
    if deadend > 0:  # statically off otherwise
        p_walls, tail, on = _pocket(jax.random.fold_in(key, 0xDEAD), cfg, deadend)
        keep = lambda rows: rows.at[:, -1].multiply(1.0 - on)  # noqa: E731
        walls, carve, blockers = keep(walls), keep(carve), keep(blockers)
        walls = jnp.concatenate([walls, p_walls])
        tail = jnp.where(on, tail, jnp.nan)
    solid = jnp.concatenate([boxes, walls, traps], 0)
    dyn = _active(next(ks), cfg.n_dynamic, spec.dynamic)
    return solid, discs, carve, blockers, anchors, dyn, tail


def rasterise(cfg: EnvConfig, solid, discs, carve, blockers):
    X, Y = grid.cell_centres(cfg.grid_size, cfg.cell_size)
    occ = grid.border_mask(cfg.grid_size, max(1, int(round(2 * WALL_HALF / cfg.cell_size))))
    occ = occ | grid.boxes_mask(X, Y, solid) | grid.discs_mask(X, Y, discs)
    occ = occ & ~grid.boxes_mask(X, Y, carve)
    return occ | grid.boxes_mask(X, Y, blockers)


START_CANDIDATES, GOAL_CANDIDATES = 64, 512  # (ours) at least; 2P and 16P where more
RING = 1.0  # (ours) m: a goal candidate's weight falls by e per this much beyond the target


def finish_world(key, cfg: EnvConfig, occ, anchors, pair_dist, tail=None):
    """Fields, reachable space and start/goal pairs (anchors first when they qualify; `tail`
    pairs, where they qualify, in the last valid slots, which detour pairs never re-start).

    Pairs are drawn by distance (ours): each of 2P slots draws a target distance uniformly in
    [lo, min(hi, the farthest candidate pair of this world)], takes a random start among the
    start candidates (random free cells and the free cells nearest the arena's corners) that
    reach it, and a goal candidate at or beyond the target from that start (weight
    exp(-(d - target) / RING)); the goal moves back along the line to the target distance
    exactly, where that point is free too (in open space it is). So the stored distances
    spread evenly over the level's range as far as the world reaches (corner to corner, about
    26 m, in an open 20 m arena), instead of following the distance law of two uniform points
    (median about 9.6 m in a 20 m arena, rarely above 18 m)."""
    c = cfg.cell_size
    clear, cand = grid.start_candidates(occ, c, cfg.robot_radius, cfg.clearance)
    P = cfg.pairs_per_world
    X, Y = grid.cell_centres(cfg.grid_size, c)

    def in_cand(p):
        ij = jnp.clip((p / c).astype(jnp.int32), 0, cfg.grid_size - 1)
        return cand[ij[..., 1], ij[..., 0]]

    # The candidates' scores from `key` itself, as until ccf13c3: the first P candidates, where
    # dynamic discs start, are the cells they were, so the test worlds' discs are unchanged.
    k_t, k_s, k_g = jax.random.split(jax.random.fold_in(key, 1), 3)
    score = jnp.where(cand, jax.random.gumbel(key, cand.shape), -jnp.inf).reshape(-1)
    n_slot = 2 * P
    n_s = max(n_slot, START_CANDIDATES)  # start candidates; the rest of the top-k are goals'
    _, idx = jax.lax.top_k(score, min(cand.size, n_s + max(16 * P, GOAL_CANDIDATES)))
    ok_pt = score[idx] > -jnp.inf
    pts = jnp.stack([X.reshape(-1)[idx], Y.reshape(-1)[idx]], -1)
    # Both lists also hold the free cell nearest each corner of the arena, so that the world's
    # farthest pairs (corner to corner) are among the candidates, not only near them.
    S = cfg.grid_size * c
    cxy = jnp.stack([X.reshape(-1), Y.reshape(-1)], -1)
    corner = jnp.array([[0.0, 0.0], [S, 0.0], [0.0, S], [S, S]])
    near = jnp.where(cand.reshape(-1)[None],
                     -jnp.linalg.norm(cxy[None] - corner[:, None], axis=-1), -jnp.inf)
    c_idx = jnp.argmax(near, 1)
    c_ok, c_pts = near[jnp.arange(4), c_idx] > -jnp.inf, cxy[c_idx]
    starts = jnp.concatenate([pts[:n_s], c_pts])
    goals = jnp.concatenate([pts[n_s:], c_pts])
    s_ok = jnp.concatenate([ok_pt[:n_s], c_ok])
    both = s_ok[:, None] & jnp.concatenate([ok_pt[n_s:], c_ok])[None]
    d_sg = jnp.where(both, jnp.linalg.norm(starts[:, None] - goals[None], axis=-1), -jnp.inf)
    far = d_sg.max(1)  # each start's farthest goal candidate (-inf: an invalid start)
    lo, hi = float(pair_dist[0]), float(pair_dist[1])
    top = jnp.clip(far.max(), lo, hi)
    target = lo + (top - lo) * jax.random.uniform(k_t, (n_slot,))
    able = far[None, :] >= target[:, None]  # (slot, start): this start reaches the target
    s_score = jnp.where(able, jax.random.gumbel(k_s, able.shape), -jnp.inf)
    s_idx = jnp.where(able.any(1), jnp.argmax(s_score, 1), jnp.argmax(far))
    over = d_sg[s_idx] - target[:, None]  # goal candidates at or beyond the target
    g_score = jnp.where(over >= 0, -over / RING + jax.random.gumbel(k_g, over.shape), -jnp.inf)
    g_idx = jnp.argmax(g_score, 1)
    s, g = starts[s_idx], goals[g_idx]
    step = g - s  # back along the line to the target distance, where that point is free
    exact = s + step * (target / jnp.maximum(jnp.linalg.norm(step, axis=-1), 1e-6))[:, None]
    g = jnp.where(in_cand(exact)[:, None], exact, g)
    rand = jnp.concatenate([s, g], -1)
    rand_ok = jnp.isfinite(g_score.max(1))

    anchor_ok = in_cand(anchors[:, :2]) & in_cand(anchors[:, 2:])
    allp = jnp.concatenate([anchors, rand], 0)
    dist = jnp.linalg.norm(allp[:, :2] - allp[:, 2:], axis=-1)
    ok = (jnp.concatenate([anchor_ok, rand_ok]) & (dist >= lo) & (dist <= hi)
          & (dist > cfg.goal_radius))  # never a pair whose start reaches its goal
    order = jnp.argsort(~ok, stable=True)[:P]
    pairs, n_ok = allp[order], jnp.minimum(ok.sum(), P).astype(jnp.int32)
    if tail is not None:
        t_dist = jnp.linalg.norm(tail[:, :2] - tail[:, 2:], axis=-1)
        t_ok = (jnp.all(jnp.isfinite(tail), -1) & in_cand(jnp.nan_to_num(tail[:, :2]))
                & in_cand(jnp.nan_to_num(tail[:, 2:])) & (t_dist >= lo) & (t_dist <= hi)
                & (t_dist > cfg.goal_radius))
        t_sorted = tail[jnp.argsort(~t_ok, stable=True)]
        j = jnp.arange(tail.shape[0])
        slot = n_ok - 1 - j  # the j-th qualifying tail pair into the j-th last valid slot
        use = (j < t_ok.sum()) & (slot >= 0)
        pairs = pairs.at[jnp.where(use, slot, P)].set(t_sorted, mode="drop")
    return dict(occ=occ.astype(jnp.uint8), field=grid.pack_field(occ, clear, c),
                pairs=pairs, n_pairs=n_ok,
                spawn=jnp.where(ok_pt[:P, None], pts[:P], pts[:1]))


@functools.lru_cache(maxsize=64)
def _level_fn(level: int, cfg: EnvConfig):
    """The compiled generator of one level (compiled once per level and config)."""
    spec = LEVELS[level]
    dist = tuple(cfg.goal_distance) if cfg.goal_distance[1] > 0 else spec.pair_dist
    serp = cfg.serpentine_share if level + 1 in cfg.serpentine_levels else 0.0
    dead = cfg.deadend_share if level + 1 in cfg.deadend_levels else 0.0

    def one(k):
        k1, k2 = jax.random.split(k)
        solid, discs, carve, blockers, anchors, dyn, tail = _layout(k1, spec, cfg, serp, dead)
        occ = rasterise(cfg, solid, discs, carve, blockers)
        w = finish_world(k2, cfg, occ, anchors, dist, tail)
        w["n_dynamic"] = dyn.sum().astype(jnp.int32)
        return w

    return jax.jit(jax.vmap(one))


@functools.lru_cache(maxsize=64)
def _level_exe(level: int, cfg: EnvConfig, n: int):
    """The generator of n worlds of one level, compiled ahead of time (see compile_levels)."""
    keys = jax.eval_shape(lambda k: jax.random.split(k, n), jax.random.PRNGKey(0))
    return _level_fn(level, cfg).lower(keys).compile()


def compile_levels(levels, cfg: EnvConfig, n: int):
    """Compiles the generators of several levels at once, on threads: XLA compiles without the
    GIL, and the six generators are separate programs (on the H100 their compiles dominated
    the bank's build time)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(1, len(levels))) as pool:
        list(pool.map(lambda lv: _level_exe(lv, cfg, n), levels))


def generate_level(key, level: int, cfg: EnvConfig, n: int):
    """n worlds of training level `level` (0-based), as a dict of stacked arrays."""
    return _level_exe(level, cfg, n)(jax.random.split(key, n))


def stack_bank(parts, headings=None) -> WorldBank:
    """Concatenates per-level dicts (one level each, in order) into a WorldBank."""
    counts = np.array([p["occ"].shape[0] for p in parts])
    cat = {k: jnp.concatenate([p[k] for p in parts]) for k in parts[0]}
    W = int(counts.sum())
    if headings is None:
        headings = jnp.full((W,), jnp.nan, jnp.float32)
    return WorldBank(heading=jnp.asarray(headings, jnp.float32),
                     level_start=jnp.asarray(np.concatenate([[0], np.cumsum(counts)[:-1]]),
                                             jnp.int32),
                     level_count=jnp.asarray(counts, jnp.int32), goal_path=None, **cat)


def build_bank(key, cfg: EnvConfig, worlds_per_level: int | None = None,
               levels=range(len(LEVELS)), max_tries: int = 5) -> WorldBank:
    """The training bank: worlds_per_level worlds for each level, each with >= 1 valid pair."""
    K = worlds_per_level or cfg.worlds_per_level
    key0 = key
    compile_levels(tuple(levels), cfg, K)
    parts = []
    for lv in levels:
        key, sub = jax.random.split(key)
        part = generate_level(sub, lv, cfg, K)
        for _ in range(max_tries):  # regenerate the rare world without a valid pair
            bad = np.nonzero(np.asarray(part["n_pairs"]) == 0)[0]
            if len(bad) == 0:
                break
            key, sub = jax.random.split(key)
            # K fresh worlds, not len(bad): another batch size would compile the level again.
            fresh = generate_level(sub, lv, cfg, K)
            part = {k: v.at[bad].set(fresh[k][: len(bad)]) for k, v in part.items()}
        else:
            raise RuntimeError(f"level {lv + 1}: could not generate worlds with a reachable goal")
        parts.append(part)
    bank = stack_bank(parts)
    if cfg.progress_path:
        bank = bank.replace(goal_path=path_field.bank_fields(bank, cfg))
    if cfg.detour_share > 0:
        bank, _ = detour.lengthen_pairs(jax.random.fold_in(key0, 0xDE70), bank, cfg,
                                        list(levels), [LEVELS[lv].pair_dist for lv in levels])
    return bank


def bank_from_occupancy(cfg: EnvConfig, occ, pairs, headings) -> WorldBank:
    """A bank of one world per (start x, y, goal x, y) pair on one occupancy grid, with the
    given start headings and no dynamic discs: hand-made scenes for tests and physics
    figures, without the generator (nothing checks that the goal is reachable)."""
    occ = jnp.asarray(occ, bool)
    if occ.shape != (cfg.grid_size, cfg.grid_size):
        raise ValueError(f"bank_from_occupancy: grid {occ.shape}, the config needs "
                         f"{(cfg.grid_size, cfg.grid_size)}")
    c, W, P = cfg.cell_size, len(pairs), cfg.pairs_per_world
    field = grid.pack_field(occ, grid.body_clearance(occ, c), c)
    rep = lambda x: jnp.broadcast_to(x, (W,) + x.shape)  # noqa: E731
    return WorldBank(occ=rep(occ.astype(jnp.uint8)), field=rep(field),
                     pairs=jnp.broadcast_to(jnp.asarray(pairs, jnp.float32)[:, None], (W, P, 4)),
                     n_pairs=jnp.ones(W, jnp.int32), spawn=jnp.zeros((W, P, 2)),
                     heading=jnp.asarray(headings, jnp.float32),
                     n_dynamic=jnp.zeros(W, jnp.int32),
                     level_start=jnp.arange(W, dtype=jnp.int32),
                     level_count=jnp.ones(W, jnp.int32), goal_path=None)
