"""Occupancy-grid operations on device: rasterising shapes, distance fields, components.

Grids are indexed [iy, ix]; cell (iy, ix) covers [ix*c, (ix+1)*c) x [iy*c, (iy+1)*c) in metres,
so world y points up and row 0 is the bottom of the arena.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

BIG = 1 << 20


def cell_centres(n: int, cell: float):
    c = (jnp.arange(n, dtype=jnp.float32) + 0.5) * cell
    return jnp.meshgrid(c, c, indexing="xy")  # X[iy, ix], Y[iy, ix]


def boxes_mask(X, Y, boxes):
    """Union of rotated rectangles; boxes (M, 6): cx, cy, half_w, half_h, angle, active."""
    def one(b):
        cx, cy, hx, hy, ang, act = b
        dx, dy = X - cx, Y - cy
        c, s = jnp.cos(ang), jnp.sin(ang)
        u, v = c * dx + s * dy, -s * dx + c * dy
        return (jnp.abs(u) <= hx) & (jnp.abs(v) <= hy) & (act > 0.5)
    if boxes.shape[0] == 0:
        return jnp.zeros(X.shape, bool)
    return jnp.any(jax.vmap(one)(boxes), axis=0)


def discs_mask(X, Y, discs):
    """Union of discs; discs (M, 4): cx, cy, radius, active."""
    if discs.shape[0] == 0:
        return jnp.zeros(X.shape, bool)
    d2 = (X[None] - discs[:, 0, None, None]) ** 2 + (Y[None] - discs[:, 1, None, None]) ** 2
    inside = (d2 <= discs[:, 2, None, None] ** 2) & (discs[:, 3, None, None] > 0.5)
    return jnp.any(inside, axis=0)


def border_mask(n: int, thickness_cells: int):
    i = jnp.arange(n)
    edge = (i < thickness_cells) | (i >= n - thickness_cells)
    return edge[None, :] | edge[:, None]


def _row_distance(occ):
    """Per row, |ix - nearest occupied ix| in cells (BIG where a row has none)."""
    n = occ.shape[1]
    ix = jnp.arange(n)[None, :]
    last = jax.lax.cummax(jnp.where(occ, ix, -BIG), axis=1)
    nxt = jax.lax.cummin(jnp.where(occ, ix, BIG), axis=1, reverse=True)
    return jnp.minimum(ix - last, nxt - ix)


def centre_distance(occ):
    """Exact Euclidean distance, in cells, from each cell centre to the nearest occupied centre.

    Two passes: the row distance g, then D^2(y, x) = min_y' (y - y')^2 + g(y', x)^2.
    """
    g = jnp.minimum(_row_distance(occ), 4 * occ.shape[0]).astype(jnp.float32)
    g2 = g * g
    ys = jnp.arange(occ.shape[0], dtype=jnp.float32)[:, None]

    def body(yp, best):
        return jnp.minimum(best, (ys - yp) ** 2 + g2[yp][None, :])

    best = jax.lax.fori_loop(0, occ.shape[0], body, jnp.full(occ.shape, jnp.inf, jnp.float32))
    return jnp.sqrt(best)


def body_clearance(occ, cell: float):
    """Lower bound on the distance from each cell centre to the nearest occupied square."""
    return jnp.where(occ, 0.0, jnp.maximum(centre_distance(occ) * cell - cell * math.sqrt(0.5), 0.0))


RUN_CAP = 63  # 6-bit free runs


def _free_run(occ, axis: int, reverse: bool):
    """Free cells from each cell (inclusive) along an axis until the first occupied, capped."""
    n = occ.shape[axis]
    i = jnp.arange(n).reshape((-1, 1) if axis == 0 else (1, -1))
    if not reverse:  # towards +: the next occupied index >= i
        nxt = jax.lax.cummin(jnp.where(occ, i, n + RUN_CAP), axis=axis, reverse=True)
        run = nxt - i
    else:
        prv = jax.lax.cummax(jnp.where(occ, i, -1 - RUN_CAP), axis=axis)
        run = i - prv
    return jnp.clip(run, 0, RUN_CAP).astype(jnp.uint32)


def pack_field(occ, clear, cell: float):
    """One uint32 per cell for the ray marcher (envs.raycast):
    bits 0-7   clearance lower bound from the cell centre, in quarter cells (floor, <= 255);
    bits 8-31  free runs of 6 bits along +x, -x, +y, -y (0 in an occupied cell)."""
    quarter = jnp.floor(clear / (cell / 4)).astype(jnp.int32)
    word = jnp.clip(quarter, 0, 255).astype(jnp.uint32)
    for k, (axis, rev) in enumerate([(1, False), (1, True), (0, False), (0, True)]):
        word = word | (_free_run(occ, axis, rev) << (8 + 6 * k))
    return word


def components(mask):
    """4-connected component labels of `mask` (label = smallest flat index in it; BIG outside)."""
    n = mask.size
    flat_idx = jnp.arange(n, dtype=jnp.int32).reshape(mask.shape)
    lab0 = jnp.where(mask, flat_idx, BIG)

    def neighbour_min(lab):
        pad = jnp.pad(lab, 1, constant_values=BIG)
        m = jnp.minimum(jnp.minimum(pad[:-2, 1:-1], pad[2:, 1:-1]),
                        jnp.minimum(pad[1:-1, :-2], pad[1:-1, 2:]))
        return jnp.where(mask, jnp.minimum(lab, m), BIG)

    def jump(lab):
        flat = lab.reshape(-1)
        return jnp.where(mask, flat[jnp.clip(lab, 0, n - 1)].reshape(mask.shape), BIG)

    def cond(c):
        return c[1]

    def body(c):
        lab, _ = c
        new = jump(jump(neighbour_min(lab)))
        return new, jnp.any(new != lab)

    lab, _ = jax.lax.while_loop(cond, body, (lab0, jnp.array(True)))
    return lab


def largest_component(mask):
    lab = components(mask)
    n = mask.size
    counts = jax.ops.segment_sum(jnp.ones(n, jnp.int32), jnp.clip(lab.reshape(-1), 0, n),
                                 num_segments=n + 1)
    best = jnp.argmax(counts[:n])
    return (lab == best) & mask


def start_candidates(occ, cell: float, robot_radius: float, clearance: float):
    """(body clearance, the cells a start or goal may take): the largest region a robot's body
    can reach (clearance >= robot_radius + half a cell) where the body keeps `clearance` more.
    One definition for the pairs of envs/worlds.py and the detour starts of envs/detour.py, so
    the two cannot drift apart."""
    clear = body_clearance(occ, cell)
    reach = largest_component(clear >= robot_radius + 0.5 * cell)
    return clear, reach & (clear >= robot_radius + clearance)
