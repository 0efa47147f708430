"""Flax modules: the Transformer trunk of CTSAC (paper Fig. 5) and an MLP trunk (CSAC, TD3).

Every network maps a sequence (B, T, D) of states (or state-action pairs) with per-step episode
ids (B, T) to per-step outputs (B, T, out). Step t attends to steps k <= t of its own episode
(causal mask and a mask for steps before the episode start), attention runs over the time axis
(the original code's defect: it attended across the batch).

Heads (Fig. 5): the per-step feature is the mean of the Transformer's outputs over the visible
sequence, concatenated with the step's own input embedding, then two FC layers.

Acting and learning run the same function on the same input: the T observations that end at
the current step (left-padded where the robot has fewer), read at the last position. Acting
(Actor Select) gets the robot's history; learning (Actor Improve) gets a replayed window of T
steps ending at the transition being learned, the T-1 steps before it a burn-in whose outputs
take no loss (sac.py). The current step therefore always sits at position T-1 and sees the
same past steps in both, so the policy that acts is exactly the policy being improved (tested
in tests/test_networks.py on a robot's real history).
"""

from __future__ import annotations

import math
from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


def segment_ids(first, valid=None):
    """Episode id per step from 'first step of an episode' flags (B, T); invalid steps (padding)
    get a unique negative id so that only they themselves see them."""
    seg = jnp.cumsum(first.astype(jnp.int32), axis=-1)
    if valid is not None:
        seg = jnp.where(valid, seg, -1 - jnp.arange(first.shape[-1]))
    return seg


def visibility(seg):
    """(B, T, T) bool: step t sees step k iff k <= t and both belong to the same episode."""
    T = seg.shape[-1]
    causal = jnp.tril(jnp.ones((T, T), bool))
    return causal & (seg[..., :, None] == seg[..., None, :])


def sinusoid(T: int, E: int):
    pos = np.arange(T)[:, None]
    div = np.exp(np.arange(0, E, 2) * (-math.log(10000.0) / E))
    pe = np.zeros((T, E), np.float32)
    pe[:, 0::2] = np.sin(pos * div)
    pe[:, 1::2] = np.cos(pos * div)[:, : E // 2]
    return jnp.asarray(pe)


def _dropout(mod: nn.Module, x, rate: float, train):
    """Dropout whose on/off flag may be a traced value (vmapped networks differ in it)."""
    if rate == 0.0 or train is False:
        return x
    keep = 1.0 - rate
    m = jax.random.bernoulli(mod.make_rng("dropout"), keep, x.shape)
    return jnp.where(train, jnp.where(m, x / keep, 0.0).astype(x.dtype), x)


def attention_weights(q, k, vis, impl: str):
    """softmax_k(q_t . k_k / sqrt(dh)) over the visible steps: q, k (..., T, H, dh), vis
    (..., T, T) -> (..., H, T, T) for "einsum", (..., T, T, H) for "fused".

    "einsum": two batched matrix products (the original layout). "fused" (ours): the same sums
    as broadcast products reduced over one axis, which XLA fuses into elementwise-reduce
    kernels: at T = 10 and dh = 16 a batched product is thousands of 10 x 16 x 10 matrices,
    far below what a matrix unit needs, and its layout changes cost kernels of their own."""
    root = math.sqrt(q.shape[-1])
    if impl == "fused":
        logits = jnp.sum((q[..., :, None, :, :] * k[..., None, :, :, :]).astype(jnp.float32), -1)
        return jax.nn.softmax(jnp.where(vis[..., None], logits / root, -1e30), axis=-2)
    logits = jnp.einsum("...thd,...khd->...htk", q, k).astype(jnp.float32) / root
    return jax.nn.softmax(jnp.where(vis[..., None, :, :], logits, -1e30), axis=-1)


def attention_out(w, v, impl: str):
    """sum_k w[t, k] v[k] per head -> (..., T, H, dh), w in attention_weights' layout."""
    if impl == "fused":
        return jnp.sum(w[..., None] * v[..., None, :, :, :], -3)
    return jnp.einsum("...htk,...khd->...thd", w, v)


class Attention(nn.Module):
    embed: int
    heads: int
    dropout: float
    dtype: jnp.dtype
    impl: str = "einsum"

    @nn.compact
    def __call__(self, q_in, kv_in, vis, train):
        E, H = self.embed, self.heads
        dh = E // H
        dense = lambda n, name: nn.DenseGeneral(n, dtype=self.dtype, name=name)  # noqa: E731
        if q_in is kv_in:
            qkv = dense((3, H, dh), "qkv")(q_in)
            q, k, v = qkv[..., 0, :, :], qkv[..., 1, :, :], qkv[..., 2, :, :]
        else:
            q = dense((H, dh), "q")(q_in)
            kv = dense((2, H, dh), "kv")(kv_in)
            k, v = kv[..., 0, :, :], kv[..., 1, :, :]
        w = attention_weights(q, k, vis, self.impl)
        if self.impl == "fused":  # the einsum layout's dropout mask, so both draw the same
            w = jnp.moveaxis(_dropout(self, jnp.moveaxis(w, -1, -3), self.dropout, train), -3, -1)
        else:
            w = _dropout(self, w, self.dropout, train)
        out = attention_out(w.astype(self.dtype), v, self.impl)
        return nn.DenseGeneral(E, axis=(-2, -1), dtype=self.dtype, name="out")(out)


class Block(nn.Module):
    """Post-LayerNorm Transformer block (as the original code); cross-attends when `memory`."""

    embed: int
    heads: int
    ff_mult: int
    dropout: float
    dtype: jnp.dtype
    cross: bool = False
    attention: str = "einsum"

    @nn.compact
    def __call__(self, x, vis, train, memory=None):
        att = lambda name: Attention(self.embed, self.heads, self.dropout, self.dtype,  # noqa
                                     self.attention, name=name)
        ln = lambda name: nn.LayerNorm(dtype=jnp.float32, name=name)  # noqa: E731
        x = ln("ln_self")(x + _dropout(self, att("self")(x, x, vis, train), self.dropout, train))
        if self.cross:
            y = att("cross")(x, memory, vis, train)
            x = ln("ln_cross")(x + _dropout(self, y, self.dropout, train))
        h = nn.Dense(self.ff_mult * self.embed, dtype=self.dtype, name="ff1")(x)
        h = nn.Dense(self.embed, dtype=self.dtype, name="ff2")(nn.relu(h))
        return ln("ln_ff")(x + _dropout(self, h, self.dropout, train))


class TransformerNet(nn.Module):
    """FC up to the embedding, sinusoidal positions, encoder and decoder over the same input
    (source = target, as the original code), running-mean + current-embedding head."""

    out: int
    embed: int = 1024
    heads: int = 8
    enc_layers: int = 2
    dec_layers: int = 2
    ff_mult: int = 4
    dropout: float = 0.1
    dtype: jnp.dtype = jnp.float32
    attention: str = "einsum"

    @nn.compact
    def __call__(self, x, seg, train=False):
        T = x.shape[-2]
        vis = visibility(seg)
        h = nn.Dense(self.embed, dtype=self.dtype, name="embed")(x.astype(self.dtype))
        h = h + sinusoid(T, self.embed).astype(h.dtype)
        blk = dict(embed=self.embed, heads=self.heads, ff_mult=self.ff_mult,
                   dropout=self.dropout, dtype=self.dtype, attention=self.attention)
        e = _dropout(self, h, self.dropout, train)
        for i in range(self.enc_layers):
            e = Block(**blk, name=f"enc{i}")(e, vis, train)
        d = _dropout(self, h, self.dropout, train)
        for i in range(self.dec_layers):
            d = Block(**blk, cross=True, name=f"dec{i}")(d, vis, train, memory=e)
        w = vis.astype(jnp.float32)
        w = w / w.sum(-1, keepdims=True)
        if self.attention == "fused":
            mean = jnp.sum(w[..., None] * d.astype(jnp.float32)[..., None, :, :], -2)
        else:
            mean = jnp.einsum("...tk,...ke->...te", w, d.astype(jnp.float32))
        f = jnp.concatenate([mean, h.astype(jnp.float32)], -1)
        f = nn.relu(nn.Dense(self.embed, dtype=self.dtype, name="head1")(f))
        return nn.Dense(self.out, dtype=jnp.float32, name="head2")(f).astype(jnp.float32)


class MLPNet(nn.Module):
    """Per-step MLP (CSAC and TD3): sees only the current state; `seg` is accepted and ignored."""

    out: int
    hidden: Sequence[int] = (256, 256)
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, seg=None, train=False):
        h = x.astype(self.dtype)
        for i, n in enumerate(self.hidden):
            h = nn.relu(nn.Dense(n, dtype=self.dtype, name=f"fc{i}")(h))
        return nn.Dense(self.out, dtype=jnp.float32, name="out")(h).astype(jnp.float32)


class HistoryMLPNet(nn.Module):
    """(ours) A critic that reads the whole T-step window as one flat vector: the steps the last
    one sees (same episode) with a visibility bit, others zeroed; LayerNorm after every hidden
    layer (as FastTD3's critics). Output only for the last step: (B, 1, out)."""

    out: int
    hidden: Sequence[int] = (512, 512)
    dtype: jnp.dtype = jnp.float32

    @nn.compact
    def __call__(self, x, seg, train=False):
        vis = (seg == seg[..., -1:]).astype(jnp.float32)[..., None]  # (B, T, 1)
        h = jnp.concatenate([x * vis, vis], -1).reshape(x.shape[:-2] + (-1,))
        h = h.astype(self.dtype)
        for i, n in enumerate(self.hidden):
            h = nn.Dense(n, dtype=self.dtype, name=f"fc{i}")(h)
            h = nn.relu(nn.LayerNorm(dtype=jnp.float32, name=f"ln{i}")(h))
        return nn.Dense(self.out, dtype=jnp.float32, name="out")(h)[..., None, :].astype(
            jnp.float32)


def make_net(agent_cfg, out: int, kind: str | None = None) -> nn.Module:
    """The actor's network (kind None: agent.network) or a critic's (kind: agent's critic)."""
    dtype = jnp.dtype(agent_cfg.compute_dtype)
    kind = kind or agent_cfg.network
    if kind == "history_mlp":
        return HistoryMLPNet(out=out, hidden=tuple(agent_cfg.critic_hidden), dtype=dtype)
    if kind == "transformer":
        return TransformerNet(out=out, embed=agent_cfg.embed, heads=agent_cfg.heads,
                              enc_layers=agent_cfg.enc_layers, dec_layers=agent_cfg.dec_layers,
                              ff_mult=agent_cfg.ff_mult, dropout=agent_cfg.dropout, dtype=dtype,
                              attention=agent_cfg.attention)
    return MLPNet(out=out, hidden=tuple(agent_cfg.mlp_hidden), dtype=dtype)


def squashed_gaussian(mu, log_std, key):
    """tanh(mu + std * eps) and its log-probability (per step, summed over action dims)."""
    eps = jax.random.normal(key, mu.shape)
    u = mu + jnp.exp(log_std) * eps
    logp = jnp.sum(-0.5 * eps ** 2 - log_std - 0.5 * math.log(2 * math.pi), -1)
    # log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u)), stable for large |u|.
    logp -= jnp.sum(2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u)), -1)
    return jnp.tanh(u), logp


def split_actor(out, log_std_min: float, log_std_max: float):
    mu, log_std = jnp.split(out, 2, axis=-1)
    return mu, jnp.clip(log_std, log_std_min, log_std_max)
