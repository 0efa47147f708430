"""Categorical critics (agent.critic_atoms, ctsac_jax/categorical.py): C51's projection against
a plain NumPy transcription of Bellemare et al.'s Algorithm 1, the critics' shapes and
gradients, a terminal return learned as a distribution, and bad settings refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from batches import small_sac_and_labelled_batch

from ctsac_jax import categorical
from ctsac_jax import config as C
from ctsac_jax.config import ConfigError


def _project_numpy(values, probs, z):
    """Algorithm 1 of Bellemare et al. 2017, one sample and one atom at a time."""
    K, lo, hi = len(z), z[0], z[-1]
    dz = (hi - lo) / (K - 1)
    out = np.zeros(probs.shape)
    for b in range(values.shape[0]):
        for j in range(values.shape[1]):
            tz = min(max(values[b, j], lo), hi)
            pos = (tz - lo) / dz
            lower, upper = int(np.floor(pos)), int(np.ceil(pos))
            if lower == upper:
                out[b, lower] += probs[b, j]
            else:
                out[b, lower] += probs[b, j] * (upper - pos)
                out[b, upper] += probs[b, j] * (pos - lower)
    return out


def test_projection_matches_algorithm_1():
    """Shifted and scaled supports, values beyond both ends and exactly on atoms."""
    rng = np.random.default_rng(0)
    z = np.asarray(categorical.support(11, (-5.0, 5.0)))
    probs = rng.dirichlet(np.ones(11), size=6)
    values = np.stack([
        0.9 * z + 0.37,           # inside, between atoms
        z + 3.0,                  # past the top: clipped
        z - 7.0,                  # below the bottom
        z.copy(),                 # on the atoms
        0.0 * z + 1.0,            # a point mass (a terminal target) on an atom
        2.0 * z - 0.5,            # spread past both ends
    ])
    got = np.asarray(categorical.project(jnp.asarray(values, jnp.float32),
                                         jnp.asarray(probs, jnp.float32), jnp.asarray(z)))
    want = _project_numpy(values, probs, z)
    np.testing.assert_allclose(got, want, atol=1e-6)
    np.testing.assert_allclose(got.sum(-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(got[3], probs[3], atol=1e-6)  # no shift: unchanged
    # a mean inside the support is kept by the projection
    np.testing.assert_allclose(got[0] @ z, probs[0] @ values[0], atol=1e-5)


def _agent(atoms, **kw):
    from ctsac_jax.sac import SAC

    a, batch = small_sac_and_labelled_batch(critic_atoms=atoms, bc_weight=2.0, **kw)
    agent = SAC(a, obs_dim=batch["obs"].shape[-1])
    return agent, batch


def test_critics_read_out_atoms_and_every_parameter_gets_a_gradient():
    agent, batch = _agent(21)
    st = agent.init(jax.random.PRNGKey(0))
    last = [p for p in jax.tree.leaves(st.critic) if p.ndim == 2][-1]  # the output bias
    assert last.shape == (3, 21)
    # jitted: op by op the same gradient took 27 s on a 2-core CPU
    (loss, aux), (g_a, g_c) = jax.jit(jax.value_and_grad(agent._losses, argnums=(0, 1),
                                                         has_aux=True))(
        st.actor, st.critic, st, batch, jax.random.PRNGKey(1), 0.1)
    assert np.isfinite(float(loss))
    for k in ("loss_v", "loss_q", "loss_pi", "q", "v"):
        assert np.isfinite(float(aux[k])), k
    # the support's middle is 50: a fresh critic's near-uniform distribution means about that
    assert abs(float(aux["q"]) - 50.0) < 20.0
    for name, g in (("actor", g_a), ("critic", g_c)):
        for leaf in jax.tree.leaves(g):
            assert np.abs(np.asarray(leaf)).sum() > 0, name
    # V, Q1 and Q2 are each fitted: every stacked network's gradient is non-zero
    per_net = sum(np.abs(np.asarray(x)).reshape(3, -1).sum(-1) for x in jax.tree.leaves(g_c))
    assert (per_net > 0).all()


def test_a_terminal_return_is_learned_as_its_mean():
    """Every window ends its episode with reward 29: the Q means must go to 29, the projection
    of that point mass onto the step-4 support (3/4 at atom 28, 1/4 at 32); a loss that only
    rewarded mass near the target, not its split, would settle at 28."""
    agent, batch = _agent(101, lr=3e-3, grad_clip=10.0)
    batch = dict(batch, reward=jnp.full_like(batch["reward"], 29.0),
                 term=jnp.ones_like(batch["term"]), trunc=jnp.zeros_like(batch["trunc"]))
    st = agent.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(2)
    for _ in range(300):
        key, k = jax.random.split(key)
        st, aux = agent.update(st, batch, k, 0.1)
    assert float(aux["q"]) == pytest.approx(29.0, abs=0.4)


def test_off_means_scalar_critics():
    agent, _ = _agent(0)
    st = agent.init(jax.random.PRNGKey(0))
    last = [p for p in jax.tree.leaves(st.critic) if p.ndim == 2][-1]
    assert last.shape == (3, 1)


def test_bad_settings_are_refused():
    cfg = C.load("cpu")
    with pytest.raises(ConfigError, match="agent.critic_atoms: must be 0"):
        C.validate(C.apply_overrides(cfg, ["agent.critic_atoms=2"]))
    with pytest.raises(ConfigError, match="agent.critic_vrange: must be LO,HI with LO < HI"):
        C.validate(C.apply_overrides(cfg, ["agent.critic_atoms=51", "agent.critic_vrange=5,5"]))
    with pytest.raises(ConfigError, match="agent.critic_atoms: categorical critics are SAC's"):
        C.validate(C.apply_overrides(cfg, ["agent.algo=td3", "agent.bc_weight=0",
                                           "agent.critic_priv=none", "agent.critic_atoms=51"]))
    C.validate(C.apply_overrides(cfg, ["agent.critic_atoms=51", "agent.critic_vrange=-100,200"]))
