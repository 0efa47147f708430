"""Detour pairs (ours, issue 24; off unless env.detour_share > 0): in the levels named by
env.detour_levels, a share of each world's start/goal pairs gets a new start from which the
free path to the goal is at least env.detour_ratio times the straight line.

Why: the test worlds the CPU policies failed in five hours (T2 offices, T4 narrow passages,
T6 maze) ask for paths of 39-51 m, 1.9-2.6 times the straight line; the training bank drawn by
straight distance (envs/worlds.py) asks for that almost never: of the CPU default's 256 pairs a
level, levels 4-6 hold 4, 0 and 23 with a ratio above 1.5 and 2 with a path above 30 m
(docs/LEVEL3.md section 17, `python scripts/detour_ratio.py`). A reactive policy that never had
to drive away from its goal for 20 m is not expected to do it in a test world.

The new start is drawn among the fine cells a start may take (reachable, clear of
obstacles by robot_radius + clearance, as envs/worlds.py draws them) whose straight distance to
the goal lies in the level's range and whose path distance (envs/path_field.py, the pair's own
field, so nothing is recomputed) is at least detour_ratio times it and at most what a robot at
DETOUR_SPEED x v_max covers in the level's max_steps, near a path length drawn uniformly
between the shortest and the longest such cell's. The goal, its field and the world stay;
a pair with no such cell keeps its start."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from envs import grid, path_field
from envs.config import EnvConfig

DETOUR_SPEED = 0.6  # of v_max: the slowest mean speed at which a lengthened pair is still met
RING = 1.0  # m: how closely the drawn start's path length follows its target


def level_range(cfg: EnvConfig, pair_dist) -> tuple[float, float]:
    """The straight start-goal distance range the generator draws a level's pairs in, from the
    level's own range (envs/worlds.py LevelSpec.pair_dist) unless env.goal_distance is set."""
    if cfg.goal_distance != (0.0, 0.0):
        return tuple(float(x) for x in cfg.goal_distance)
    lo, hi = pair_dist
    return float(lo), float(min(hi, 2.0 * cfg.arena_size))


@functools.lru_cache(maxsize=16)
def _world_fn(cfg: EnvConfig, n_swap: int):
    G, c = cfg.grid_size, cfg.cell_size
    X, Y = grid.cell_centres(G, c)
    cells = jnp.stack([jnp.asarray(X).reshape(-1), jnp.asarray(Y).reshape(-1)], -1)

    @jax.jit
    def one_world(key, occ, goal_path, pairs, n_pairs, lo, hi, max_path):
        occ = occ.astype(bool)
        cand = grid.start_candidates(occ, c, cfg.robot_radius, cfg.clearance)[1].reshape(-1)

        def one(k, field, pair):
            goal = pair[2:]
            straight = jnp.linalg.norm(cells - goal, axis=-1)
            path = jax.vmap(lambda p: path_field.lookup(field, p, cfg))(cells)
            ok = (cand & (straight >= lo) & (straight <= hi) & (straight > cfg.goal_radius)
                  & (path >= cfg.detour_ratio * straight) & (path <= max_path))
            # A target path length drawn evenly over what this goal offers, then a cell near
            # it: the long detours are drawn as often as the short ones (a uniform cell would
            # mostly be a short one; the test worlds' are 39-51 m).
            k_t, k_c = jax.random.split(k)
            p_lo = jnp.min(jnp.where(ok, path, jnp.inf))
            p_hi = jnp.max(jnp.where(ok, path, -jnp.inf))
            target = p_lo + (p_hi - p_lo) * jax.random.uniform(k_t)
            score = -jnp.abs(path - target) / RING + jax.random.gumbel(k_c, ok.shape)
            i = jnp.argmax(jnp.where(ok, score, -jnp.inf))
            return jnp.concatenate([cells[i], goal]), ok.any()

        new, found = jax.vmap(one)(jax.random.split(key, n_swap), goal_path[:n_swap],
                                   pairs[:n_swap])
        found = found & (jnp.arange(n_swap) < n_pairs)
        return pairs.at[:n_swap].set(jnp.where(found[:, None], new, pairs[:n_swap])), found

    return one_world


def lengthen_pairs(key, bank, cfg: EnvConfig, levels, pair_dists):
    """(bank, found): `bank` with the first round(detour_share x pairs_per_world) pairs of each
    world of the detour levels re-started where a detour start exists; `found` (W, n_swap)
    bool says which were. `levels` are the bank's levels in order (0-based, as build_bank's),
    `pair_dists` their LevelSpec.pair_dist (passed in: envs/worlds.py imports this module)."""
    n_swap = int(round(cfg.detour_share * cfg.pairs_per_world))
    found = np.zeros((bank.n_worlds, n_swap), bool)
    if n_swap == 0:
        return bank, found
    if bank.goal_path is None:
        raise ValueError("detour pairs need the bank's path fields: set env.progress_path=true")
    fn = _world_fn(cfg, n_swap)
    pairs = np.array(bank.pairs)
    starts, counts = np.asarray(bank.level_start), np.asarray(bank.level_count)
    for i, (lv, pair_dist) in enumerate(zip(levels, pair_dists)):
        if lv + 1 not in cfg.detour_levels:
            continue
        lo, hi = level_range(cfg, pair_dist)
        max_path = DETOUR_SPEED * cfg.v_max * cfg.dt * cfg.max_steps[lv]
        for w in range(starts[i], starts[i] + counts[i]):
            new, f = fn(jax.random.fold_in(key, w), bank.occ[w], bank.goal_path[w],
                        bank.pairs[w], bank.n_pairs[w], lo, hi, max_path)
            pairs[w], found[w] = np.asarray(new), np.asarray(f)
    return bank.replace(pairs=jnp.asarray(pairs)), found
