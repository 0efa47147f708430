"""Periodic-review curriculum (Algorithm 1, eq. 9), as a pytree that lives in the jitted loop.

Stage j holds levels 1..j; a reset draws level i with probability i^2 / sum_{k<=j} k^2
('review', CTSAC), only level j ('switch', C-TSAC), or only the final level ('none', TSAC).
The success history holds the outcomes of the last `window` episodes that began in the current
stage (episodes still running from an earlier stage are not counted); with thousands of robots
many episodes end in one iteration and all of them enter, in robot order. The stage advances
when at least `min_episodes` are logged and their success rate exceeds beta; on the last stage
a rate above `stop_rate` ends training.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Curriculum:
    stage: jax.Array  # int32, 1-based
    hist: jax.Array  # (window,) bool
    ptr: jax.Array  # int32 next slot
    count: jax.Array  # int32 outcomes logged in this stage (<= window)
    n_e: jax.Array  # int32 episodes completed in this stage (eq. 8)
    finished: jax.Array  # bool: last stage passed stop_rate
    switches: jax.Array  # int32 stage changes so far


def init(cfg, n_levels: int) -> Curriculum:
    stage = n_levels if cfg.mode == "none" else cfg.start_stage
    i0 = jnp.zeros((), jnp.int32)
    return Curriculum(stage=jnp.asarray(stage, jnp.int32), hist=jnp.zeros(cfg.window, bool),
                      ptr=i0, count=i0, n_e=i0, finished=jnp.zeros((), bool), switches=i0)


def level_probs(cur: Curriculum, mode: str, n_levels: int):
    """p(i, j) of eq. 9 for the current stage j (0-based level index i-1)."""
    i = jnp.arange(1, n_levels + 1, dtype=jnp.float32)
    if mode == "review":
        w = jnp.where(i <= cur.stage, i ** 2, 0.0)
    else:  # switch: the current level; none: the stage is pinned to the final level
        w = (i == cur.stage).astype(jnp.float32)
    return w / w.sum()


def success_rate(cur: Curriculum):
    valid = jnp.arange(cur.hist.shape[0]) < cur.count
    return jnp.sum(cur.hist & valid) / jnp.maximum(cur.count, 1)


def update(cur: Curriculum, ended, success, counted, cfg, n_levels: int):
    """Logs this iteration's ended episodes; returns (curriculum, switched)."""
    W = cur.hist.shape[0]
    m = ended & counted
    n = jnp.sum(m).astype(jnp.int32)
    rank = jnp.cumsum(m) - 1
    keep = m & (rank >= n - W)
    slot = jnp.where(keep, (cur.ptr + rank) % W, W)
    hist = cur.hist.at[slot].set(success, mode="drop")
    cur = cur.replace(hist=hist, ptr=(cur.ptr + n) % W, count=jnp.minimum(cur.count + n, W),
                      n_e=cur.n_e + n)
    rate = success_rate(cur)
    enough = cur.count >= cfg.min_episodes
    last = cur.stage >= n_levels
    advance = enough & (rate > cfg.beta) & ~last & (cfg.mode != "none")
    done = enough & (rate > cfg.stop_rate) & last
    z = jnp.zeros((), jnp.int32)
    cur = cur.replace(stage=cur.stage + advance.astype(jnp.int32),
                      hist=jnp.where(advance, False, cur.hist), ptr=jnp.where(advance, z, cur.ptr),
                      count=jnp.where(advance, z, cur.count), n_e=jnp.where(advance, z, cur.n_e),
                      finished=cur.finished | done, switches=cur.switches + advance)
    return cur, advance


def temperature(cur: Curriculum, alpha0: float, decay: float):
    """Eq. 8: alpha = alpha0 / (1 + tau * n_e)."""
    return alpha0 / (1.0 + decay * cur.n_e.astype(jnp.float32))
