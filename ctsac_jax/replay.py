"""On-device sequence replay for N parallel robots.

Row k of each array holds, for every robot, one transition: the observation o_k, the action,
reward and end flags of the step taken from it, and whether o_k opens an episode. Each
transition is stored once; its next observation is row k+1. A sample is B windows of T+1
consecutive rows of one robot (T transitions and their T next observations), drawn among the
rows written so far and never across the write pointer, so every window is contiguous in time.
Windows may span episode boundaries: the `first` flags let the networks mask them.
"""

from __future__ import annotations

from typing import Optional

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Replay:
    obs: jax.Array  # (L, N, D)
    action: jax.Array  # (L, N, A)
    reward: jax.Array  # (L, N)
    term: jax.Array  # (L, N) bool: goal or collision, no bootstrap
    trunc: jax.Array  # (L, N) bool: time-out; its successor is not stored
    first: jax.Array  # (L, N) bool: o_k is the first observation of an episode
    ptr: jax.Array  # next row to write
    size: jax.Array  # rows holding data (<= L)
    # (L, N, 2): the demonstrator's action at o_k's state (agent.bc_weight); None without, so
    # that the state (and a checkpoint of it) is what it was before labels existed
    label: Optional[jax.Array] = None

    @property
    def rows(self) -> int:
        return self.obs.shape[0]

    @property
    def robots(self) -> int:
        return self.obs.shape[1]


def init(rows: int, robots: int, obs_dim: int, act_dim: int, label_dim: int = 0) -> Replay:
    z = lambda *s, d=jnp.float32: jnp.zeros(s, d)  # noqa: E731
    return Replay(obs=z(rows, robots, obs_dim), action=z(rows, robots, act_dim),
                  reward=z(rows, robots), term=z(rows, robots, d=bool),
                  trunc=z(rows, robots, d=bool), first=z(rows, robots, d=bool),
                  label=z(rows, robots, label_dim) if label_dim else None,
                  ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add(rb: Replay, obs, action, reward, term, trunc, first, label=None) -> Replay:
    """Writes one iteration (one transition per robot) at the pointer."""
    p = rb.ptr
    put = lambda buf, x: jax.lax.dynamic_update_index_in_dim(buf, x.astype(buf.dtype), p, 0)  # noqa
    lab = rb.label if label is None or rb.label is None else put(rb.label, label)
    return rb.replace(obs=put(rb.obs, obs), action=put(rb.action, action),
                      reward=put(rb.reward, reward), term=put(rb.term, term),
                      trunc=put(rb.trunc, trunc), first=put(rb.first, first), label=lab,
                      ptr=(p + 1) % rb.rows, size=jnp.minimum(rb.size + 1, rb.rows))


def can_sample(rb: Replay, T: int):
    return rb.size >= T + 1


def draw(rb: Replay, key, batch: int, T: int):
    """Where B windows start: (start row, robot), each (B,)."""
    k1, k2 = jax.random.split(key)
    robot = jax.random.randint(k1, (batch,), 0, rb.robots)
    span = jnp.maximum(rb.size - T, 1)  # window starts among the oldest size - T rows
    offset = jax.random.randint(k2, (batch,), 0, span)
    return rb.ptr - rb.size + offset, robot


def sample(rb: Replay, key, batch: int, T: int, window_fn=None):
    """B windows: obs/first/label (B, T+1, ...), action/reward/term/trunc (B, T, ...). window_fn
    replaces `window` (parallel.window_sampler: a buffer split over devices)."""
    start, robot = draw(rb, key, batch, T)
    return (window_fn or window)(rb, start, robot, T)


def window(rb: Replay, start, robot, T: int):
    """The windows of T+1 rows from row `start` (B,) (any integer, taken modulo the rows) of
    robot `robot` (B,)."""
    rows = (start[:, None] + jnp.arange(T + 1)[None, :]) % rb.rows  # (B, T+1)
    r = robot[:, None]
    tr = rows[:, :T]
    out = dict(obs=rb.obs[rows, r], first=rb.first[rows, r], action=rb.action[tr, r],
               reward=rb.reward[tr, r], term=rb.term[tr, r], trunc=rb.trunc[tr, r])
    if rb.label is not None:
        out["label"] = rb.label[rows, r]  # (B, T+1, ...): as obs, for the critics' next state
    return out


def clear(rb: Replay) -> Replay:
    return rb.replace(size=jnp.zeros_like(rb.size))
