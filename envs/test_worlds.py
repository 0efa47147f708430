"""The six held-out test worlds: fixed layouts with a fixed start, heading and goal (paper IV-A:
100 runs per world from the same start and goal). Never drawn during training; runs differ in
sensor noise, delays, dynamic obstacles and seed."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from envs.config import EnvConfig
from envs.worlds import WorldBank, finish_world, rasterise, stack_bank


def _box(x0, y0, x1, y1):
    """Axis-aligned box from its corners, as a (cx, cy, hx, hy, angle, active) row."""
    return [(x0 + x1) / 2, (y0 + y1) / 2, abs(x1 - x0) / 2, abs(y1 - y0) / 2, 0.0, 1.0]


def _hwall(y, x0, x1, t=0.1):
    return _box(x0, y - t, x1, y + t)


def _vwall(x, y0, y1, t=0.1):
    return _box(x - t, y0, x + t, y1)


def _disc(x, y, r):
    return [x, y, r, 1.0]


def _u_trap(cx, cy, inner, depth, opening, t=0.1):
    """U-shaped dead end centred at (cx, cy), open towards `opening` ('-y', '+y', '-x', '+x')."""
    h, d = inner / 2, depth / 2
    if opening in ("-y", "+y"):
        s = 1 if opening == "-y" else -1  # base on the side away from the opening
        return [_hwall(cy + s * d, cx - h - t, cx + h + t, t), _vwall(cx - h - t, cy - d, cy + d, t),
                _vwall(cx + h + t, cy - d, cy + d, t)]
    s = 1 if opening == "-x" else -1
    return [_vwall(cx + s * d, cy - h - t, cy + h + t, t), _hwall(cy - h - t, cx - d, cx + d, t),
            _hwall(cy + h + t, cx - d, cx + d, t)]


def _layouts():
    """name, solid boxes, discs, start (x, y, heading), goal, dynamic discs."""
    rng = np.random.default_rng(2024)  # fixed: the layouts are part of the benchmark
    forest = [_disc(x + rng.uniform(-0.4, 0.4), y + rng.uniform(-0.4, 0.4), rng.uniform(0.15, 0.3))
              for x in np.arange(4.0, 17.0, 2.0) for y in np.arange(2.5, 18.0, 2.2)]
    return [
        ("T1 open hall with pillars",
         [_box(5, 5, 6, 6), _box(9, 11, 10.5, 12.5), _box(14, 6, 15, 8), _box(6, 14, 8, 15)],
         [_disc(12, 15, 0.6), _disc(15, 12, 0.4), _disc(10, 7, 0.5)],
         (2.0, 2.0, math.pi / 4), (18.0, 18.0), 0),
        ("T2 offices with doors",
         [_hwall(7, 0, 12.5), _hwall(7, 13.5, 20), _hwall(13, 0, 3.0), _hwall(13, 4.0, 20),
          _vwall(10, 0, 4.0), _box(15, 2, 16, 3), _box(6, 9, 7.5, 10), _box(14, 16, 15.5, 17)],
         [_disc(8, 4, 0.5), _disc(12, 10, 0.4)],
         (3.0, 2.0, math.pi / 2), (17.0, 18.0), 0),
        ("T3 dead end facing the start",
         _u_trap(10, 10, 4.0, 4.0, "-y") + [_box(3, 12, 4, 13), _box(16, 7, 17, 8)],
         [_disc(6, 16, 0.5), _disc(14, 15, 0.5)],
         (10.0, 3.0, math.pi / 2), (10.0, 17.0), 0),
        ("T4 narrow passages",
         [_vwall(6, 0, 17.5), _vwall(6, 18.5, 20), _vwall(13, 0, 2.0), _vwall(13, 3.0, 20),
          _box(8, 8, 9, 9), _box(10, 14, 11, 15), _box(16, 12, 17, 13)],
         [_disc(3, 10, 0.5), _disc(16, 6, 0.5)],
         (3.0, 3.0, math.pi / 2), (17.0, 17.0), 0),
        ("T5 forest with a narrow entrance and moving obstacles",
         [_hwall(15.5, 0, 9.5), _hwall(15.5, 10.5, 20)] + _u_trap(15, 10, 2.6, 3.0, "-x"),
         [f for f in forest if math.hypot(f[0] - 15, f[1] - 10) > 2.5 and abs(f[1] - 15.5) > 0.8
          and math.hypot(f[0] - 10, f[1] - 18) > 1.5 and math.hypot(f[0] - 2, f[1] - 2) > 1.5],
         (2.0, 2.0, 0.0), (10.0, 18.0), 4),
        ("T6 maze with a blocked route",
         [_vwall(5, 0, 15), _vwall(10, 5, 20), _vwall(15, 0, 15), _hwall(10, 5, 8.5),
          _box(15.2, 16.4, 19.8, 17.0), _box(11.0, 2.0, 12.0, 3.0)],
         [_disc(7.5, 17.5, 0.4), _disc(12.5, 8.0, 0.4)],
         (2.5, 18.0, -math.pi / 2), (18.0, 2.5), 2),
    ]


TEST_WORLD_NAMES = tuple(layout[0] for layout in _layouts())


def build_test_bank(cfg: EnvConfig) -> WorldBank:
    """The six test worlds as a bank with one 'level' per world and one fixed pair each."""
    parts, headings = [], []
    key = jax.random.PRNGKey(0)  # only for finish_world's pair sampling, which is overwritten
    for name, solid, discs, start, goal, n_dyn in _layouts():
        occ = rasterise(cfg, jnp.asarray(solid, jnp.float32),
                        jnp.asarray(discs, jnp.float32).reshape(-1, 4),
                        jnp.zeros((0, 6)), jnp.zeros((0, 6)))
        pair = jnp.asarray([[start[0], start[1], goal[0], goal[1]]], jnp.float32)
        w = finish_world(key, cfg, occ, pair, (0.0, 1e9))
        if int(w["n_pairs"]) == 0 or not bool(jnp.all(w["pairs"][0] == pair[0])):
            raise RuntimeError(f"test world {name!r}: its start or goal is blocked or unreachable")
        w["pairs"] = jnp.broadcast_to(pair, w["pairs"].shape)
        w["n_pairs"] = jnp.asarray(1, jnp.int32)
        w["n_dynamic"] = jnp.asarray(min(n_dyn, cfg.n_dynamic), jnp.int32)
        parts.append({k: v[None] for k, v in w.items()})
        headings.append(start[2])
    return stack_bank(parts, headings=np.asarray(headings))
