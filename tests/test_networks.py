"""Networks: shapes, causality, episode masks, Select == Improve, finite gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctsac_jax import networks
from ctsac_jax.config import AgentConfig
from ctsac_jax.networks import segment_ids

B, T, D = 3, 6, 9


def _net(kind, out=4, dropout=0.1):
    a = AgentConfig(network=kind, embed=32, heads=4, enc_layers=2, dec_layers=2, dropout=dropout,
                    mlp_hidden=(16, 16))
    return networks.make_net(a, out)


@pytest.fixture(scope="module")
def tnet():
    net = _net("transformer")
    x = jax.random.normal(jax.random.PRNGKey(0), (B, T, D))
    params = net.init(jax.random.PRNGKey(1), x, jnp.zeros((B, T), jnp.int32))
    return net, params, x


def test_shapes(tnet):
    net, params, x = tnet
    seg = jnp.zeros((B, T), jnp.int32)
    assert net.apply(params, x, seg).shape == (B, T, 4)
    mlp = _net("mlp")
    p = mlp.init(jax.random.PRNGKey(0), x)
    assert mlp.apply(p, x, seg).shape == (B, T, 4)


def test_causal_later_steps_do_not_change_earlier_outputs(tnet):
    net, params, x = tnet
    seg = jnp.zeros((B, T), jnp.int32)
    y = net.apply(params, x, seg)
    x2 = x.at[:, 4:].set(jax.random.normal(jax.random.PRNGKey(5), (B, T - 4, D)))
    y2 = net.apply(params, x2, seg)
    np.testing.assert_allclose(y[:, :4], y2[:, :4], atol=1e-5)
    assert not np.allclose(y[:, 4:], y2[:, 4:])


def test_steps_before_episode_start_are_invisible(tnet):
    net, params, x = tnet
    first = jnp.zeros((B, T), bool).at[:, 3].set(True)  # a new episode starts at step 3
    seg = segment_ids(first)
    y = net.apply(params, x, seg)
    x2 = x.at[:, :3].set(jax.random.normal(jax.random.PRNGKey(6), (B, 3, D)))
    y2 = net.apply(params, x2, seg)
    np.testing.assert_allclose(y[:, 3:], y2[:, 3:], atol=1e-5)
    # padding (invalid steps) is invisible too
    valid = jnp.zeros((B, T), bool).at[:, 2:].set(True)
    segp = segment_ids(jnp.zeros((B, T), bool), valid)
    y3 = net.apply(params, x, segp)
    y4 = net.apply(params, x.at[:, :2].set(7.0), segp)
    np.testing.assert_allclose(y3[:, 2:], y4[:, 2:], atol=1e-5)


def test_padding_acts_like_an_earlier_episode(tnet):
    """A history shorter than T (left-padded, invalid) gives the output that a window whose
    first steps belong to an earlier episode gives: what a replayed window looks like."""
    net, params, x = tnet
    for t in range(1, T + 1):
        pad = T - t
        valid = jnp.broadcast_to(jnp.arange(T) >= pad, (B, T))
        first = jnp.broadcast_to(jnp.arange(T) == pad, (B, T))
        padded = jnp.where(valid[..., None], x, 0.0)
        select = net.apply(params, padded, segment_ids(first, valid))[:, -1]
        other = jax.random.normal(jax.random.PRNGKey(t), (B, T, D))
        replayed = jnp.where(valid[..., None], x, other)
        first_r = first | (jnp.arange(T) == 0)  # the earlier episode starts at step 0
        improve = net.apply(params, replayed, segment_ids(first_r))[:, -1]
        np.testing.assert_allclose(select, improve, atol=1e-5)


def test_dropout_only_in_training(tnet):
    net, params, x = tnet
    seg = jnp.zeros((B, T), jnp.int32)
    a = net.apply(params, x, seg, False)
    b = net.apply(params, x, seg, False)
    np.testing.assert_array_equal(a, b)
    c = net.apply(params, x, seg, True, rngs={"dropout": jax.random.PRNGKey(0)})
    assert not np.allclose(a, c)


def test_gradients_finite_and_nonzero(tnet):
    net, params, x = tnet
    seg = segment_ids(jnp.zeros((B, T), bool).at[:, 2].set(True))

    def loss(p):
        return jnp.mean(net.apply(p, x, seg, True, rngs={"dropout": jax.random.PRNGKey(2)}) ** 2)

    g = jax.jit(jax.grad(loss))(params)
    leaves = jax.tree.leaves(g)
    assert all(bool(jnp.all(jnp.isfinite(v))) for v in leaves)
    assert sum(float(jnp.abs(v).sum()) for v in leaves) > 0


def test_squashed_gaussian_logp_matches_change_of_variables():
    mu = jnp.array([[0.3, -0.2]])
    log_std = jnp.array([[-0.5, 0.1]])
    a, logp = networks.squashed_gaussian(mu, log_std, jax.random.PRNGKey(0))
    u = jnp.arctanh(a)
    std = jnp.exp(log_std)
    ref = jnp.sum(-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
                  - jnp.log(1 - a ** 2), -1)
    np.testing.assert_allclose(logp, ref, rtol=1e-4)
    assert bool(jnp.all(jnp.abs(a) < 1))


def test_acting_equals_learning_on_a_robots_real_history():
    """Defect fixed: the policy that acts is the policy being improved. Robots of the trainer
    act for 40 iterations; for every robot and step whose replay window exists, Actor Select
    on the history the robot acted on equals Actor Improve on the replayed window of that
    step, also where a new episode starts inside the window."""
    from ctsac_jax import config as C
    from ctsac_jax import replay as R
    from ctsac_jax.trainer import Trainer

    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        "agent.history=4", "train.num_envs=4", "train.learning_starts=0",
        "train.replay_capacity=400",
        # episodes of 10 steps: new episodes start inside windows whether or not robots collide
        "env.max_steps=10,10,10,10,10,10"]))
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(3))
    ts = ts.replace(agent=ts.agent.replace(actor=jax.tree.map(  # a policy far from uniform
        lambda p: p * 3.0, ts.agent.actor)))
    stats = tr.zero_stats()

    def body(carry, k):
        ts_, _ = carry
        seen = (ts_.hist_obs, ts_.hist_first, ts_.hist_valid)
        return tr._env_iter(tr.bank, carry, k), seen

    (ts, _), (h_obs, h_first, h_valid) = jax.jit(lambda c, ks: jax.lax.scan(
        lambda cr, k: (lambda out: (out[0][0], out[1]))(body(cr, k)), c, ks))(
        (ts, stats), jax.random.split(jax.random.PRNGKey(4), 40))
    T, N = cfg.agent.history, cfg.train.num_envs
    steps = np.arange(T - 1, 39)  # rows whose window (T + 1 rows) has been written
    robot = np.repeat(np.arange(N), len(steps))
    row = np.tile(steps, N)
    batch = R.window(ts.replay, jnp.asarray(row - (T - 1)), jnp.asarray(robot), T)
    agent, params = tr.agent, ts.agent.actor
    mu_i, ls_i = agent.improve(params, batch)
    mu_s, ls_s = agent.select(params, h_obs[row, robot], h_first[row, robot],
                              h_valid[row, robot])
    np.testing.assert_allclose(mu_i, mu_s, atol=2e-5)
    np.testing.assert_allclose(ls_i, ls_s, atol=2e-5)
    starts = np.asarray(batch["first"][:, 1:T]).any(1)
    assert starts.sum() >= 3, "some windows must hold an episode start after their first step"
