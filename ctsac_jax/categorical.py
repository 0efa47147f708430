"""(ours) A categorical return distribution for SAC's V, V target and Q (agent.critic_atoms):
C51's fixed support and its projection (Bellemare, Dabney and Munos 2017, Algorithm 1), as
FastTD3's and FlashNav's distributional critics use it.

Why: with the goal's +120 and a collision's -100 in one window of returns, the squared TD error
of a scalar critic is dominated by the rare large surprises, and under the per-network gradient
clip (0.5) those set the step size of every update; a cross-entropy to a projected target has
a bounded gradient per sample whatever the reward's scale, and it keeps "likely to crash"
apart from "a little worse" where a scalar averages them."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def support(atoms: int, vrange) -> jax.Array:
    """The K returns the logits stand for, evenly spaced on [lo, hi]."""
    lo, hi = vrange
    return jnp.linspace(lo, hi, atoms, dtype=jnp.float32)


def project(values, probs, z):
    """C51's projection: the mass probs[b, j] sits at return values[b, j] (off the support in
    general); each is clipped to [z_0, z_{K-1}] and split between its two neighbouring atoms in
    proportion to closeness, (B, K) -> (B, K), total mass kept. Written as a triangular kernel,
    max(0, 1 - |b_j - i|) with b_j the value's position in atom units, which is Algorithm 1's
    floor/ceil split, a value exactly on an atom included."""
    K = z.shape[0]
    dz = (z[-1] - z[0]) / (K - 1)
    b = (jnp.clip(values, z[0], z[-1]) - z[0]) / dz  # (B, K_src)
    w = jnp.maximum(0.0, 1.0 - jnp.abs(b[:, :, None] - jnp.arange(K, dtype=b.dtype)))
    return jnp.einsum("bj,bji->bi", probs, w)


def cross_entropy(target, logits):
    """-sum_i target_i log softmax(logits)_i, (B,)."""
    return -jnp.sum(target * jax.nn.log_softmax(logits, -1), -1)
