"""Periodic-review curriculum (Algorithm 1, eq. 9), as a pytree that lives in the jitted loop.

Stage j holds levels 1..j; a reset draws level i with probability i^2 / sum_{k<=j} k^2
('review', CTSAC), only level j ('switch', C-TSAC), or only the final level ('none', TSAC).
The stage advances when the success rate over the recent `window` episodes of the stage
exceeds beta (once at least `min_episodes` are in the window); on the last stage a rate above
`stop_rate` ends training.

Which episodes are "the recent ones" matters with many robots. With one robot, episodes end in
the order they start, and the last `window` to end are an unbiased sample. With thousands,
the first episodes to end after a stage switch are the short ones (quick collisions, close
goals), so a window of the last episodes to *end* is biased by episode length. Here every
episode gets a ticket when it starts; the window holds the `window` most recent tickets of the
stage below the oldest episode of the stage still running, so it is a run of consecutive
starts, all finished: which episodes it holds does not depend on how they end. With one robot
this is exactly the original window. Episodes that began in an earlier stage are not counted.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Curriculum:
    stage: jax.Array  # int32, 1-based
    ring_ticket: jax.Array  # (R,) int32 ticket whose outcome slot ticket % R holds, -1 = none
    ring_success: jax.Array  # (R,) bool
    robot_ticket: jax.Array  # (N,) int32 ticket of each robot's running episode
    next_ticket: jax.Array  # int32 tickets issued so far
    stage_first: jax.Array  # int32 first ticket of the current stage
    count: jax.Array  # int32 episodes in the window (<= window)
    rate: jax.Array  # float32 success rate over the window
    n_e: jax.Array  # int32 episodes completed in this stage (eq. 8)
    finished: jax.Array  # bool: last stage passed stop_rate
    switches: jax.Array  # int32 stage changes so far


def ring_size(window: int, robots: int) -> int:
    """Outcomes kept: the window plus room for robots that cycle through many short episodes
    while one long episode holds the window back (16 each); if that is exceeded, the oldest
    outcomes of the window are lost and it holds fewer episodes, still unbiased."""
    return window + 16 * robots


def init(cfg, n_levels: int, robots: int) -> Curriculum:
    stage = n_levels if cfg.mode == "none" else cfg.start_stage
    i0 = jnp.zeros((), jnp.int32)
    R = ring_size(cfg.window, robots)
    return Curriculum(stage=jnp.asarray(stage, jnp.int32),
                      ring_ticket=jnp.full((R,), -1, jnp.int32), ring_success=jnp.zeros(R, bool),
                      robot_ticket=jnp.arange(robots, dtype=jnp.int32),
                      next_ticket=jnp.asarray(robots, jnp.int32), stage_first=i0, count=i0,
                      rate=jnp.zeros((), jnp.float32), n_e=i0, finished=jnp.zeros((), bool),
                      switches=i0)


def level_probs(cur: Curriculum, mode: str, n_levels: int):
    """p(i, j) of eq. 9 for the current stage j (0-based level index i-1)."""
    i = jnp.arange(1, n_levels + 1, dtype=jnp.float32)
    if mode == "review":
        w = jnp.where(i <= cur.stage, i ** 2, 0.0)
    else:  # switch: the current level; none: the stage is pinned to the final level
        w = (i == cur.stage).astype(jnp.float32)
    return w / w.sum()


def success_rate(cur: Curriculum):
    return cur.rate


def update(cur: Curriculum, ended, success, cfg, n_levels: int):
    """Logs this iteration's ended episodes (ended, success: (N,) bool; every ended robot starts
    a new episode, drawn from the stage before this update); returns (curriculum, switched)."""
    R, W = cur.ring_ticket.shape[0], cfg.window
    in_stage = cur.robot_ticket >= cur.stage_first
    slot = jnp.where(ended, cur.robot_ticket % R, R)
    ring_ticket = cur.ring_ticket.at[slot].set(cur.robot_ticket, mode="drop")
    ring_success = cur.ring_success.at[slot].set(success, mode="drop")
    n_e = cur.n_e + jnp.sum(ended & in_stage).astype(jnp.int32)
    # The new episodes get the next tickets, in robot order.
    rank = jnp.cumsum(ended) - 1
    robot_ticket = jnp.where(ended, cur.next_ticket + rank, cur.robot_ticket).astype(jnp.int32)
    next_ticket = cur.next_ticket + jnp.sum(ended).astype(jnp.int32)
    running = robot_ticket >= cur.stage_first
    oldest = jnp.min(jnp.where(running, robot_ticket, next_ticket))
    lo = jnp.maximum(cur.stage_first, oldest - W)
    win = (ring_ticket >= lo) & (ring_ticket < oldest)
    count = jnp.sum(win).astype(jnp.int32)
    rate = jnp.sum(win & ring_success) / jnp.maximum(count, 1)
    enough = count >= cfg.min_episodes
    last = cur.stage >= n_levels
    advance = enough & (rate > cfg.beta) & ~last & (cfg.mode != "none")
    done = enough & (rate > cfg.stop_rate) & last
    z = jnp.zeros((), jnp.int32)
    cur = cur.replace(stage=cur.stage + advance.astype(jnp.int32), ring_ticket=ring_ticket,
                      ring_success=ring_success, robot_ticket=robot_ticket,
                      next_ticket=next_ticket,
                      stage_first=jnp.where(advance, next_ticket, cur.stage_first),
                      count=jnp.where(advance, z, count),
                      rate=jnp.where(advance, 0.0, rate).astype(jnp.float32),
                      n_e=jnp.where(advance, z, n_e), finished=cur.finished | done,
                      switches=cur.switches + advance)
    return cur, advance


def temperature(cur: Curriculum, alpha0, decay: float):
    """Eq. 8: alpha = alpha0 / (1 + tau * n_e)."""
    return alpha0 / (1.0 + decay * cur.n_e.astype(jnp.float32))
