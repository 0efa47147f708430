"""Path distance to each goal of the bank (ours, off unless env.progress_path): the length of
the shortest 8-connected path through free space on a grid of PATH_FACTOR x PATH_FACTOR cells,
from every cell to a pair's goal.

Why: the progress term (envs/reward.py) measured in straight-line metres pulls a robot into
the wall between it and the goal; a narrow passage (level 3) is a local minimum of that
potential. Measured along the free path, the same potential-based term pulls through the
gap, and an episode's terms still sum to lambda_progress x (path distance gained).

Free coarse cells are those holding any fine cell where the robot's centre fits
(clearance >= robot_radius + cell / 2, the space the pairs are drawn in, envs/worlds.py), so
every gap the robot can pass stays open on the coarse grid; the path may cut corners by up to
one coarse cell, which a shaping term tolerates. Unreachable cells hold UNREACHABLE."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from envs import raycast
from envs.config import PATH_FACTOR, EnvConfig

UNREACHABLE = 1e6

# The 8 neighbours (row, column offsets) and the length of the step to each, in coarse cells.
_NEIGHBOURS = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1)
               if (di, dj) != (0, 0)]


def coarse_cell(cfg: EnvConfig) -> float:
    return cfg.cell_size * PATH_FACTOR


def coarse_side(cfg: EnvConfig) -> int:
    return cfg.path_grid_size


def coarse_free(field, cfg: EnvConfig):
    """(Gc, Gc) bool: coarse cells holding a fine cell where the robot's centre fits."""
    fits = raycast.clearance(field, cfg.cell_size) >= cfg.robot_radius + 0.5 * cfg.cell_size
    G, Gc, f = cfg.grid_size, coarse_side(cfg), PATH_FACTOR
    fits = jnp.pad(fits, ((0, Gc * f - G), (0, Gc * f - G)))
    return fits.reshape(Gc, f, Gc, f).any(axis=(1, 3))


def distance_to(free, goal, cfg: EnvConfig):
    """(Gc, Gc) float32 path distance (m) from each coarse cell centre to `goal` (x, y in m):
    the straight line from the goal to its own cell's centre, then 8-connected steps through
    free cells (Bellman-Ford to its fixed point, which is Dijkstra's answer)."""
    cc, Gc = coarse_cell(cfg), free.shape[0]
    gi = jnp.clip((goal / cc).astype(jnp.int32), 0, Gc - 1)  # (x, y) -> column, row
    centre = (gi.astype(jnp.float32) + 0.5) * cc
    d0 = jnp.full((Gc, Gc), UNREACHABLE, jnp.float32).at[gi[1], gi[0]].set(
        jnp.linalg.norm(goal - centre))
    d0 = jnp.where(free, d0, UNREACHABLE)

    def relax(d):
        pad = jnp.pad(d, 1, constant_values=UNREACHABLE)
        best = d
        for di, dj, step in _NEIGHBOURS:
            best = jnp.minimum(best, pad[1 + di:1 + di + Gc, 1 + dj:1 + dj + Gc] + step * cc)
        return jnp.where(free, jnp.minimum(best, UNREACHABLE), UNREACHABLE)

    def body(c):
        d, _, n = c
        new = relax(relax(d))  # two sweeps a test: half the loop's overhead
        return new, jnp.any(new < d), n + 1

    d, _, _ = jax.lax.while_loop(lambda c: c[1] & (c[2] < Gc * Gc), body,
                                 (d0, jnp.array(True), jnp.zeros((), jnp.int32)))
    return d


def bank_fields(bank, cfg: EnvConfig):
    """(W, P, Gc, Gc) float32: the path distance to each stored pair's goal of each world."""
    fn = _world_fn(cfg)
    return jnp.stack([fn(bank.field[w], bank.pairs[w, :, 2:]) for w in range(bank.n_worlds)])


@functools.lru_cache(maxsize=16)
def _world_fn(cfg: EnvConfig):
    """One world's fields, compiled once per config (a world at a time: the loop of a batch
    would run as long as its slowest field)."""
    @jax.jit
    def one_world(field, goals):
        free = coarse_free(field, cfg)
        return jax.vmap(lambda g: distance_to(free, g, cfg))(goals)
    return one_world


def lookup(dist, pos, cfg: EnvConfig):
    """Path distance (m) from `pos` to the field's goal: through the best of the 3 x 3 coarse
    cells around it (straight line to that cell's centre, then its path distance), so the
    value moves continuously with pos. UNREACHABLE where no cell around pos is free."""
    cc, Gc = coarse_cell(cfg), dist.shape[-1]
    ij = jnp.floor(pos / cc).astype(jnp.int32)
    best = jnp.asarray(UNREACHABLE, jnp.float32)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            col = jnp.clip(ij[0] + dj, 0, Gc - 1)
            row = jnp.clip(ij[1] + di, 0, Gc - 1)
            centre = (jnp.stack([col, row]).astype(jnp.float32) + 0.5) * cc
            best = jnp.minimum(best, dist[row, col] + jnp.linalg.norm(pos - centre))
    return jnp.minimum(best, UNREACHABLE)
