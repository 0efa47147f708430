"""The seven-part reward of eq. 2-7. The paper's eq. 2 writes +lambda4*r2, which would reward
being far from the goal; its text says the term pulls towards the goal, and the original code
subtracts it, as we do."""

from __future__ import annotations

import jax.numpy as jnp

from envs.config import EnvConfig

TERMS = ("goal", "collision", "turn", "goal_proximity", "obstacle", "wander", "step")


def wander_count(pos, hist, n_valid, delta):
    """r_p (eq. 6-7): stored positions of this episode within Manhattan distance delta."""
    manhattan = jnp.abs(hist - pos).sum(-1)
    valid = jnp.arange(hist.shape[0]) < n_valid
    return jnp.sum(valid & (manhattan < delta)).astype(jnp.float32)


def reward(cfg: EnvConfig, reached, collided, w, d_goal, min_range, r_p):
    """Total reward and each term as it entered the total (shaping terms are 0 on a terminal)."""
    shaping = ~(reached | collided)
    z = jnp.zeros_like(d_goal)
    terms = {
        "goal": jnp.where(reached, cfg.lambda1, z),
        "collision": jnp.where(collided & ~reached, -cfg.lambda2, z),
        "turn": jnp.where(shaping & (jnp.abs(w) > cfg.turn_threshold), -cfg.lambda3, z),
        "goal_proximity": jnp.where(shaping, -cfg.lambda4 * jnp.minimum(d_goal / 10.0, 1.0), z),
        "obstacle": jnp.where(shaping & (min_range < 1.0), -cfg.lambda5 * (1.0 - min_range), z),
        "wander": jnp.where(shaping, -cfg.lambda6 * r_p, z),
        "step": jnp.where(shaping, -cfg.lambda7, z),
    }
    return sum(terms.values()), terms
