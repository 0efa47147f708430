"""LiDAR ray casting on the occupancy grid and against dynamic discs (one robot; vmap it).

`cast_grid` marches every beam for a fixed number of iterations over the packed field of
envs.grid.pack_field (one 32-bit gather per iteration). Each iteration takes the longest of
three steps, each of which provably crosses no occupied cell:
  - sphere: the cell's clearance lower bound less the offset from its centre;
  - row run: along the current row to the end of its free run or to where the ray leaves the row;
  - column run: likewise along the current column.
Beside an obstacle the row/column steps reduce to the exact cell walk of Amanatides-Woo, and
rays grazing an axis-aligned wall leap along it, which plain sphere tracing cannot. A ray stops
in the first occupied cell, at its entry point (exact up to rounding) for every ray that
terminates within `iters` iterations; one that does not reports how far it got (a lower bound).

`cast_fixed_step` is the JaxNav-style peer for the benchmark: samples every 0.05 m along each
beam and takes the first occupied sample by argmax.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_TINY = 1e-9


def _cell(p, cell, n):
    return jnp.clip(jnp.floor(p / cell).astype(jnp.int32), 0, n - 1)


def _div(num, den):
    """num / den with +inf where the direction component vanishes."""
    small = jnp.abs(den) < _TINY
    return jnp.where(small, jnp.inf, num / jnp.where(small, 1.0, den))


def cast_grid(words, base, n: int, cell: float, origin, angles, max_range: float,
              iters: int, unroll: int = 1, return_converged: bool = False):
    """Ranges (B,) of beams at `angles` from `origin` in the world at words[base:base+n*n].

    The march runs in cell units and carries the current cell's index: a step that ends on a
    cell edge enters the cell beyond that edge by integer arithmetic, so no sliver of a cell
    that the ray clips is skipped (a nudge over the edge would skip those)."""
    dx, dy = jnp.cos(angles), jnp.sin(angles)
    ox, oy = origin[0] / cell, origin[1] / cell
    limit = max_range / cell
    px_, py_ = dx > 0, dy > 0
    top = n - 1

    def body(_, carry):
        t, ix, iy, hit, done = carry
        w = words[base + iy * n + ix]
        now_hit = (((w >> 8) & 63) == 0) & ~done
        qx, qy = ox + t * dx, oy + t * dy
        fx, fy = ix.astype(jnp.float32), iy.astype(jnp.float32)
        sphere = (w & 255).astype(jnp.float32) * 0.25 - jnp.hypot(qx - fx - 0.5, qy - fy - 0.5)
        run_x = jnp.where(px_, (w >> 8) & 63, (w >> 14) & 63).astype(jnp.int32)
        run_y = jnp.where(py_, (w >> 20) & 63, (w >> 26) & 63).astype(jnp.int32)
        x_end = jnp.where(px_, ix + run_x, ix - run_x + 1)  # far edge of the row's free run
        y_end = jnp.where(py_, iy + run_y, iy - run_y + 1)
        x_edge = jnp.where(px_, ix + 1, ix)  # where the ray leaves this column
        y_edge = jnp.where(py_, iy + 1, iy)
        t_xend = jnp.maximum(_div(x_end - qx, dx), 0.0)
        t_yend = jnp.maximum(_div(y_end - qy, dy), 0.0)
        t_lcol = jnp.maximum(_div(x_edge - qx, dx), 0.0)
        t_lrow = jnp.maximum(_div(y_edge - qy, dy), 0.0)
        row, col = jnp.minimum(t_xend, t_lrow), jnp.minimum(t_yend, t_lcol)
        step = jnp.maximum(jnp.maximum(sphere, row), col)
        use_row = (row >= col) & (row >= sphere)
        use_col = ~use_row & (col >= sphere)
        row_x, col_y = use_row & (t_xend <= t_lrow), use_col & (t_yend <= t_lcol)
        row_y, col_x = use_row & ~row_x, use_col & ~col_y
        nt = t + step
        nx = jnp.floor(ox + nt * dx).astype(jnp.int32)
        ny = jnp.floor(oy + nt * dy).astype(jnp.int32)
        into_x = lambda e: jnp.where(px_, e, e - 1)  # noqa: E731 - cell beyond an x edge
        into_y = lambda e: jnp.where(py_, e, e - 1)  # noqa: E731
        nx = jnp.where(row_x, into_x(x_end), jnp.where(col_x, into_x(x_edge),
                                                        jnp.where(col_y, ix, nx)))
        ny = jnp.where(col_y, into_y(y_end), jnp.where(row_y, into_y(y_edge),
                                                        jnp.where(row_x, iy, ny)))
        stop = done | now_hit
        t = jnp.where(stop, t, nt)
        ix = jnp.where(stop, ix, jnp.clip(nx, 0, top))
        iy = jnp.where(stop, iy, jnp.clip(ny, 0, top))
        return t, ix, iy, hit | now_hit, stop | (t >= limit)

    z = jnp.zeros_like(angles)
    zi = jnp.zeros(angles.shape, jnp.int32)
    i0 = jnp.clip(jnp.floor(ox).astype(jnp.int32), 0, top) + zi
    j0 = jnp.clip(jnp.floor(oy).astype(jnp.int32), 0, top) + zi
    f = jnp.zeros(angles.shape, bool)
    # Full unrolling is slow on both backends (docs/BENCHMARKS.md); the factor is a config value.
    t, _, _, hit, done = jax.lax.fori_loop(0, iters, body, (z, i0, j0, f, f),
                                           unroll=max(1, min(unroll, iters)))
    t = t * cell
    r = jnp.where(hit, jnp.minimum(t, max_range), jnp.where(done, max_range, t))
    return (r, done) if return_converged else r


def occupied(words):
    return ((words >> 8) & 63) == 0


def clearance(words, cell: float):
    """Lower bound on the distance from a cell centre to the nearest occupied cell, m."""
    return (words & 255).astype(jnp.float32) * (cell / 4)


def cast_fixed_step(occ_flat, base, n: int, cell: float, origin, angles, max_range: float,
                    step: float = 0.05):
    """JaxNav-style peer: fixed samples along each beam, first occupied sample by argmax."""
    k = int(round(max_range / step))
    ts = (jnp.arange(k, dtype=jnp.float32) + 1.0) * step
    px = origin[0] + ts[None, :] * jnp.cos(angles)[:, None]
    py = origin[1] + ts[None, :] * jnp.sin(angles)[:, None]
    occ = occ_flat[base + _cell(py, cell, n) * n + _cell(px, cell, n)] > 0
    first = jnp.argmax(occ, axis=-1)
    return jnp.where(jnp.any(occ, axis=-1), ts[first], max_range)


def cast_discs(origin, angles, centres, radii, active, max_range: float):
    """Ranges (B,) to the nearest of K discs along each beam (max_range where none is hit)."""
    d = jnp.stack([jnp.cos(angles), jnp.sin(angles)], -1)  # (B, 2)
    oc = centres - origin  # (K, 2)
    b = d @ oc.T  # (B, K)
    c = jnp.sum(oc * oc, -1) - radii ** 2  # (K,)
    disc = b * b - c
    t = b - jnp.sqrt(jnp.maximum(disc, 0.0))
    ok = ((disc >= 0) & (t >= 0) | (c < 0)) & active[None, :]
    t = jnp.where(c < 0, 0.0, t)  # origin inside a disc
    return jnp.min(jnp.where(ok, t, max_range), axis=-1, initial=max_range)


def body_distance(occ_flat, base, n: int, cell: float, p, reach_cells: int):
    """Exact distance from point p to the nearest occupied cell within reach_cells cells."""
    ix, iy = _cell(p[0], cell, n), _cell(p[1], cell, n)
    off = jnp.arange(-reach_cells, reach_cells + 1)
    jx = jnp.clip(ix + off, 0, n - 1)[None, :]
    jy = jnp.clip(iy + off, 0, n - 1)[:, None]
    occ = occ_flat[base + jy * n + jx] > 0
    ex = jnp.maximum(jnp.maximum(jx * cell - p[0], p[0] - (jx + 1) * cell), 0.0)
    ey = jnp.maximum(jnp.maximum(jy * cell - p[1], p[1] - (jy + 1) * cell), 0.0)
    far = (reach_cells + 1) * cell
    return jnp.min(jnp.where(occ, jnp.sqrt(ex * ex + ey * ey), far))
