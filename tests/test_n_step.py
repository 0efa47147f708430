"""n-step targets (agent.n_step, ours): the return against a plain-Python episode walk, SAC's and
TD3's critic losses against NumPy on replayed windows of T + n - 1 transitions, n = 1 as the
one-step target."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctsac_jax import replay as R
from ctsac_jax.config import AgentConfig
from ctsac_jax.sac import SAC, n_step_target
from ctsac_jax.td3 import TD3

D = 6


def _walk(r, term, trunc, gamma, n):
    """One window by hand: (return, bootstrap weight, mask) for y = ret + w * V(h_{t+n})."""
    ret = 0.0
    for k in range(n):
        if trunc[k]:
            return ret, 0.0, 0.0  # a time-out: no stored successor, no loss
        ret += gamma ** k * r[k]
        if term[k]:
            return ret, 0.0, 1.0
    return ret, gamma ** n, 1.0


def _windows(W, B):
    """B windows of W transitions from the replay of 3 robots' random episodes."""
    rng = np.random.default_rng(0)
    rb = R.init(200, 3, D, 2)
    for _ in range(120):
        term = rng.uniform(size=3) < 0.08
        trunc = ~term & (rng.uniform(size=3) < 0.05)
        rb = R.add(rb, jnp.asarray(rng.uniform(size=(3, D)), jnp.float32),
                   jnp.asarray(rng.uniform(-1, 1, (3, 2)), jnp.float32),
                   jnp.asarray(rng.normal(size=3), jnp.float32), jnp.asarray(term),
                   jnp.asarray(trunc), jnp.asarray(rng.uniform(size=3) < 0.1))
    return R.sample(rb, jax.random.PRNGKey(3), B, W)


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_n_step_target_is_the_episode_walk(n):
    rng = np.random.default_rng(n)
    B = 400
    r = rng.normal(size=(B, n)).astype(np.float32)
    term = rng.uniform(size=(B, n)) < 0.15
    trunc = rng.uniform(size=(B, n)) < 0.1
    ret, boot, mask = (np.asarray(x) for x in n_step_target(
        jnp.asarray(r), jnp.asarray(term), jnp.asarray(trunc), jnp.float32(0.9)))
    ref = np.array([_walk(r[i], term[i], trunc[i], 0.9, n) for i in range(B)])
    m = ref[:, 2] > 0
    np.testing.assert_array_equal(mask, ref[:, 2])
    # Masked windows take no loss: their return is not used.
    np.testing.assert_allclose(ret[m], ref[m, 0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(boot[m], ref[m, 1], rtol=1e-5, atol=1e-7)
    assert 0 < m.sum() < B and (ref[m, 1] == 0).any() and (ref[m, 1] > 0).any()


def test_n_step_loss_on_replayed_windows_against_numpy():
    """A robot's stored steps, windows of T + n - 1 transitions sampled from the replay buffer,
    and loss_q built by hand from the critic networks and the episode walk."""
    T, n, B = 2, 3, 64
    cfg = AgentConfig(network="mlp", history=T, n_step=n, mlp_hidden=(16,), dropout=0.0,
                      gamma=0.9, reward_scale=2.0, temperature="learned", alpha0=0.1)
    sac = SAC(cfg, D)
    assert sac.window() == T + n - 1
    st = sac.init(jax.random.PRNGKey(0))
    st = st.replace(v_target=jax.tree.map(lambda p: p + 0.3, st.v_target))
    b = _windows(sac.window(), B)
    assert b["obs"].shape == (B, T + n, D) and b["reward"].shape == (B, T + n - 1)
    _, aux = sac._losses(st.actor, st.critic, st, b, jax.random.PRNGKey(1), 0.1)
    net = lambda p, s, a: np.asarray(sac.critic_net.apply(  # noqa: E731
        {"params": p}, jnp.concatenate([s, a], -1)))[:, -1, 0]
    A = b["action"][:, :T]
    q = [net(jax.tree.map(lambda p: p[i], st.critic), b["obs"][:, :T], A) for i in (1, 2)]
    v_n = net(st.v_target, b["obs"][:, n:n + T], jnp.zeros_like(A))
    r, te, tr = (np.asarray(b[k])[:, T - 1:] for k in ("reward", "term", "trunc"))
    walk = np.array([_walk(r[i], te[i], tr[i], 0.9, n) for i in range(B)])
    y = 2.0 * walk[:, 0] + walk[:, 1] * v_n
    m = walk[:, 2]
    assert 0 < m.sum() < B or m.sum() == B
    ref = 0.5 * np.sum(m * ((q[0] - y) ** 2 + (q[1] - y) ** 2)) / m.sum()
    np.testing.assert_allclose(float(aux["loss_q"]), ref, rtol=1e-5)


@pytest.mark.parametrize("n", [1, 3])
def test_td3_n_step_loss_on_replayed_windows_against_numpy(n):
    """TD3 learns transition T-1 of a window of T + n - 1 against r_t .. r_{t+n-1} and
    min Q_target(s_{t+n}, pi_target(s_{t+n})) (target smoothing off so the hand value is exact)."""
    T, B = 2, 64
    cfg = AgentConfig(algo="td3", network="mlp", history=T, n_step=n, td3_hidden=(16,),
                      gamma=0.9, reward_scale=2.0, td3_policy_noise=0.0)
    td3 = TD3(cfg, D)
    assert td3.window() == T + n - 1
    st = td3.init(jax.random.PRNGKey(0))
    st = st.replace(critic_target=jax.tree.map(lambda p: p + 0.3, st.critic_target))
    b = _windows(td3.window(), B)
    assert b["obs"].shape == (B, T + n, D)
    _, aux = td3.update(st, b, jax.random.PRNGKey(1))
    obs = np.asarray(b["obs"])
    q = lambda p, s, a: np.asarray(td3.critic_net.apply(  # noqa: E731
        {"params": p}, jnp.concatenate([s, a], -1)))[..., 0]
    crit = lambda tree, i: jax.tree.map(lambda p: p[i], tree)  # noqa: E731
    s_n = obs[:, T - 1 + n]
    a_n = np.asarray(td3.pi(st.actor_target, s_n))
    q_n = np.minimum(q(crit(st.critic_target, 0), s_n, a_n), q(crit(st.critic_target, 1), s_n, a_n))
    r, te, tr = (np.asarray(b[k])[:, T - 1:] for k in ("reward", "term", "trunc"))
    walk = np.array([_walk(r[i], te[i], tr[i], 0.9, n) for i in range(B)])
    y = 2.0 * walk[:, 0] + walk[:, 1] * q_n
    m = walk[:, 2]
    s, a = obs[:, T - 1], np.asarray(b["action"])[:, T - 1]
    err = sum((q(crit(st.critic, i), s, a) - y) ** 2 for i in (0, 1))
    assert 0 < m.sum() < B and (walk[m > 0, 1] == 0).any()
    np.testing.assert_allclose(float(aux["loss_q"]), 0.5 * np.sum(m * err) / m.sum(), rtol=1e-5)


def test_n_step_one_is_the_one_step_target():
    r = jnp.asarray([[1.0], [2.0], [3.0]])
    term = jnp.asarray([[False], [True], [False]])
    trunc = jnp.asarray([[False], [False], [True]])
    ret, boot, mask = n_step_target(r, term, trunc, jnp.float32(0.9))
    np.testing.assert_allclose(ret, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(boot, [0.9, 0.0, 0.9])  # the time-out is masked, not terminal
    np.testing.assert_allclose(mask, [1.0, 1.0, 0.0])
