"""The seven-part reward of eq. 2-7. The paper's eq. 2 writes +lambda4*r2, which would reward
being far from the goal; its text says the term pulls towards the goal, and the original code
subtracts it, as we do."""

from __future__ import annotations

import jax.numpy as jnp

from envs.config import EnvConfig

TERMS = ("goal", "collision", "turn", "goal_proximity", "obstacle", "wander", "step")


WEIGHTS = ("lambda1", "lambda2", "lambda3", "lambda4", "lambda5", "lambda6", "lambda7")


def weights(cfg: EnvConfig) -> dict:
    """The reward weights as arrays: a pytree the trainer can batch over agents (sweep.py)."""
    return {k: jnp.asarray(getattr(cfg, k), jnp.float32) for k in WEIGHTS}


def wander_count(pos, hist, hist_t, n_stored, t, delta, min_age):
    """r_p (eq. 6-7): stored positions of this episode within Manhattan distance delta of pos.

    hist is a ring of W positions (slot n % W holds the n-th stored one), hist_t the step at
    which each was stored; the first min(n_stored, W) slots are filled. Positions stored less
    than min_age steps ago are not counted: they are the ones just left behind, not revisits."""
    manhattan = jnp.abs(hist - pos).sum(-1)
    valid = (jnp.arange(hist.shape[0]) < n_stored) & (t - hist_t >= min_age)
    return jnp.sum(valid & (manhattan < delta)).astype(jnp.float32)


def wander_store(hist, hist_t, n_stored, pos, t, stride):
    """Stores pos every `stride` steps into the ring; returns (hist, hist_t, n_stored)."""
    store = (t % stride) == 0
    slot = n_stored % hist.shape[0]
    return (jnp.where(store, hist.at[slot].set(pos), hist),
            jnp.where(store, hist_t.at[slot].set(t), hist_t), n_stored + store.astype(jnp.int32))


def reward(cfg: EnvConfig, reached, collided, w, d_goal, min_range, r_p, lam: dict | None = None):
    """Total reward and each term as it entered the total (shaping terms are 0 on a terminal).
    `lam` overrides the config's weights (a dict from weights(), possibly traced)."""
    lam = weights(cfg) if lam is None else lam
    shaping = ~(reached | collided)
    z = jnp.zeros_like(d_goal)
    terms = {
        "goal": jnp.where(reached, lam["lambda1"], z),
        "collision": jnp.where(collided & ~reached, -lam["lambda2"], z),
        "turn": jnp.where(shaping & (jnp.abs(w) > cfg.turn_threshold), -lam["lambda3"], z),
        "goal_proximity": jnp.where(shaping, -lam["lambda4"] * jnp.minimum(d_goal / 10.0, 1.0),
                                    z),
        "obstacle": jnp.where(shaping & (min_range < 1.0), -lam["lambda5"] * (1.0 - min_range),
                              z),
        "wander": jnp.where(shaping, -lam["lambda6"] * r_p, z),
        "step": jnp.where(shaping, -lam["lambda7"], z),
    }
    return sum(terms.values()), terms
