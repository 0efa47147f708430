"""The fast SAC update (fused attention, one flat AdamW per network) computes what the original
update computes (einsum attention, optax.adamw per parameter array): same losses, same new
parameters and temperature on a fixed batch, within float32 rounding (issue 19)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctsac_jax import networks
from ctsac_jax.config import AgentConfig
from ctsac_jax.sac import SAC
from batches import random_batch

D, T, B = 12, 4, 24

# The GPU default's structure at test size: Transformer actor, LayerNorm MLP critics, learned
# temperature; dropout and weight decay on, so that both take part in the comparison.
BASE = AgentConfig(embed=32, heads=4, enc_layers=1, dec_layers=1, history=T, dropout=0.1,
                   critic_network="history_mlp", critic_hidden=(32, 32), lr=1e-3,
                   weight_decay=1e-2, temperature="learned", alpha0=0.1, tau=0.05,
                   target_every=1, policy_every=1, batch_size=B)


def _batch(seed=0):
    return random_batch(B, T, D, seed, first_p=0.2)


def _run(agent_cfg, steps=3):
    sac = SAC(agent_cfg, D)
    st = sac.init(jax.random.PRNGKey(0))
    start = st
    batch = _batch()
    auxes = []
    for i in range(steps):
        st, aux = sac.update(st, batch, jax.random.PRNGKey(10 + i), 0.1)
        auxes.append({k: float(v) for k, v in aux.items()})
    return start, st, auxes


def _max_rel(a, b):
    """Largest |a - b| over all leaves, relative to the largest |a| of each leaf."""
    return max(float(jnp.max(jnp.abs(x - y)) / (jnp.max(jnp.abs(x)) + 1e-12))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.fixture(scope="module")
def runs():
    old = _run(BASE)
    new = _run(dataclasses.replace(BASE, attention="fused", optimizer="flat"))
    return old, new


def test_same_initial_parameters(runs):
    (s_old, _, _), (s_new, _, _) = runs
    for name in ("actor", "critic", "v_target"):
        assert _max_rel(getattr(s_old, name), getattr(s_new, name)) == 0.0


def test_same_losses_at_every_step(runs):
    (_, _, a_old), (_, _, a_new) = runs
    for o, n in zip(a_old, a_new):
        assert o.keys() == n.keys()
        for k in o:
            assert abs(o[k] - n[k]) <= 1e-4 * max(1.0, abs(o[k])), (k, o[k], n[k])


def test_same_new_parameters_and_temperature(runs):
    (s0, s_old, _), (_, s_new, _) = runs
    for name in ("actor", "critic", "v_target"):
        moved = _max_rel(getattr(s0, name), getattr(s_old, name))
        diff = _max_rel(getattr(s_old, name), getattr(s_new, name))
        assert moved > 1e-4, name  # the comparison would be empty without a real step
        assert diff < 1e-3 * moved, (name, diff, moved)
    assert abs(float(s_old.log_alpha) - float(s_new.log_alpha)) < 1e-6
    assert int(s_old.step) == int(s_new.step) == 3


def test_fused_attention_is_einsum_attention_on_random_inputs():
    k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(7), 4)
    q, k, v = (jax.random.normal(kk, (5, 7, 3, 8)) for kk in (k1, k2, k3))
    seg = jnp.cumsum(jax.random.uniform(k4, (5, 7)) < 0.3, -1)
    vis = networks.visibility(seg)
    w_e = networks.attention_weights(q, k, vis, "einsum")  # (..., H, T, T)
    w_f = networks.attention_weights(q, k, vis, "fused")  # (..., T, T, H)
    np.testing.assert_allclose(np.moveaxis(np.asarray(w_f), -1, -3), w_e, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(networks.attention_out(w_f, v, "fused"),
                               networks.attention_out(w_e, v, "einsum"), rtol=1e-5, atol=1e-6)
