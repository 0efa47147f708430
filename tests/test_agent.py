"""SAC and TD3 updates: finite, learning on a fixed problem, targets, temperature."""

import jax
import jax.numpy as jnp
import numpy as np

from ctsac_jax.config import AgentConfig
from ctsac_jax.sac import SAC, clip_per_network
from ctsac_jax.td3 import TD3
from batches import random_batch

D = 8


def _batch(B, T, seed=0):
    return random_batch(B, T, D, seed)


# One configuration for the SAC tests: each distinct one costs a compile of about 15 s on CPU.
SMALL = AgentConfig(embed=16, heads=2, enc_layers=1, dec_layers=1, history=2, lr=1e-3,
                    dropout=0.0, policy_every=2, target_every=2, tau=0.05,
                    temperature="learned", target_entropy=-2.0)


def test_sac_update_is_finite_and_fits_a_fixed_batch():
    sac = SAC(SMALL, D)
    st = sac.init(jax.random.PRNGKey(0))
    batch = _batch(32, 2)
    losses = []
    update = jax.jit(sac.update)
    for i in range(150):
        st, aux = update(st, batch, jax.random.PRNGKey(i), 0.1)
        assert all(np.isfinite(float(v)) for v in aux.values())
        losses.append(float(aux["loss_q"]))
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:5])


def test_policy_delay_and_target_update():
    sac = SAC(SMALL, D)
    st0 = sac.init(jax.random.PRNGKey(0))
    update = jax.jit(sac.update)
    st1, _ = update(st0, _batch(32, 2), jax.random.PRNGKey(1), 1.0)  # step 0: both update
    changed = lambda x, y: any(not np.allclose(u, v) for u, v in  # noqa: E731
                               zip(jax.tree.leaves(x), jax.tree.leaves(y)))
    assert changed(st0.actor, st1.actor) and changed(st0.v_target, st1.v_target)
    st2, _ = update(st1, _batch(32, 2), jax.random.PRNGKey(2), 1.0)  # step 1: neither
    assert not changed(st1.actor, st2.actor) and not changed(st1.v_target, st2.v_target)
    assert changed(st1.critic, st2.critic)


def test_learned_temperature_moves_towards_target_entropy():
    sac = SAC(SMALL, D)
    st = sac.init(jax.random.PRNGKey(0))
    update = jax.jit(sac.update)
    for i in range(5):
        st, aux = update(st, _batch(32, 2), jax.random.PRNGKey(i), 1.0)
    # a fresh policy's entropy is far above -2, so alpha must fall
    assert float(jnp.exp(st.log_alpha)) < 1.0


def test_per_network_clipping():
    g = {"w": jnp.stack([jnp.full((3,), 10.0), jnp.full((3,), 0.01)])}
    c = clip_per_network(g, 0.5, stacked=True)
    n = np.linalg.norm(np.asarray(c["w"]), axis=1)
    np.testing.assert_allclose(n[0], 0.5, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(c["w"][1]), 0.01)


def test_td3_update_and_exploration_noise():
    a = AgentConfig(algo="td3", network="mlp", history=1, td3_hidden=(32, 32), lr=1e-3)
    td3 = TD3(a, D)
    st = td3.init(jax.random.PRNGKey(0))
    update = jax.jit(td3.update)
    for i in range(20):
        st, aux = update(st, _batch(16, 1, i), jax.random.PRNGKey(i))
        assert all(np.isfinite(float(v)) for v in aux.values())
    obs = jnp.ones((4, 1, D))
    det = td3.act(st.actor, obs, None, None, jax.random.PRNGKey(0), deterministic=True)
    assert det.shape == (4, 2) and bool(jnp.all(jnp.abs(det) <= 1))
    assert abs(float(td3.noise_std(0)) - 1.0) < 1e-6
    assert abs(float(td3.noise_std(10**7)) - 0.1) < 1e-6


def test_td3_exploration_noise_decays_per_robot_not_over_all_robots():
    """Defect fixed: with 16 robots the noise must still be on after 5 iterations of a
    10-step decay (the old code counted 16 robot-steps per iteration and was at 0 after 1)."""
    from ctsac_jax import config as C
    from ctsac_jax.trainer import Trainer

    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        "agent.algo=td3", "agent.network=mlp", "agent.history=1", "agent.td3_hidden=(16,16)",
        "agent.td3_expl_noise=(1.0,0.0)", "agent.td3_expl_decay_steps=10",
        "train.learning_starts=0", "train.grad_steps=0", "train.chunk_rounds=6",
        "train.update_every=2"]))
    tr = Trainer(cfg)
    ts, _ = tr.jit_chunk()(tr.init(jax.random.PRNGKey(0)), tr.bank)  # 12 iterations
    rb, agent = ts.replay, tr.agent
    greedy = lambda row: np.asarray(agent.act(ts.agent.actor, rb.obs[row][:, None], None,  # noqa
                                              None, None, deterministic=True))
    gap = lambda row: np.abs(np.asarray(rb.action[row]) - greedy(row)).mean()  # noqa: E731
    assert gap(4) > 0.2, "iteration 5 of 10: the noise (std 0.5) is still on"
    assert gap(11) < 1e-6, "after 10 iterations the noise has decayed to 0"


def test_sac_critic_target_built_by_hand():
    """loss_q against NumPy: y = r + gamma (1 - term) V_target(h'), time-outs masked out,
    on the last transition of each window (a dropped (1 - term), a bootstrap through a
    terminal or an unmasked time-out changes the number)."""
    cfg = AgentConfig(network="mlp", history=1, mlp_hidden=(16,), dropout=0.0, gamma=0.9,
                      reward_scale=2.0, temperature="learned", alpha0=0.1)
    sac = SAC(cfg, D)
    st = sac.init(jax.random.PRNGKey(0))
    st = st.replace(v_target=jax.tree.map(lambda p: p + 0.3, st.v_target))  # V target != V
    b = _batch(64, 1, seed=3)
    term = np.zeros((64, 1), bool)
    term[::3] = True
    trunc = np.zeros((64, 1), bool)
    trunc[1::5] = True
    b = dict(b, term=jnp.asarray(term), trunc=jnp.asarray(trunc))
    _, aux = sac._losses(st.actor, st.critic, st, b, jax.random.PRNGKey(1), 0.1)
    net = lambda p, s, a: np.asarray(sac.critic_net.apply(  # noqa: E731
        {"params": p}, jnp.concatenate([s, a], -1)))[:, -1, 0]
    S, S2, A = b["obs"][:, :1], b["obs"][:, 1:], b["action"]
    q = [net(jax.tree.map(lambda p: p[i], st.critic), S, A) for i in (1, 2)]
    v_next = net(st.v_target, S2, jnp.zeros_like(A))
    y = 2.0 * np.asarray(b["reward"][:, 0]) + 0.9 * (1.0 - term[:, 0]) * v_next
    m = ~trunc[:, 0]
    ref = 0.5 * np.sum(m * ((q[0] - y) ** 2 + (q[1] - y) ** 2)) / m.sum()
    np.testing.assert_allclose(float(aux["loss_q"]), ref, rtol=1e-5)
