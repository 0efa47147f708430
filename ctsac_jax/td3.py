"""The TD3 baseline (Fujimoto et al.; hyperparameters of DRL-robot-navigation, Cimurs et al.):
deterministic tanh actor, twin critics with target policy smoothing, delayed policy and target
updates, Gaussian exploration noise decaying linearly. It sees the paper's state (the current
step only: MLP networks) and learns from the same replay, trainer and reward as CTSAC."""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp
import optax

from ctsac_jax.networks import MLPNet
from ctsac_jax.sac import hyper, n_step_target, scaled


@flax.struct.dataclass
class TD3State:
    actor: dict
    critic: dict  # stacked (2, ...)
    actor_target: dict
    critic_target: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    step: jax.Array
    hp: dict  # scalar settings (sac.hyper)


class TD3:
    def __init__(self, agent_cfg, obs_dim: int, act_dim: int = 2):
        self.cfg = a = agent_cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        dtype = jnp.dtype(a.compute_dtype)
        self.actor_net = MLPNet(out=act_dim, hidden=tuple(a.td3_hidden), dtype=dtype)
        self.critic_net = MLPNet(out=1, hidden=tuple(a.td3_hidden), dtype=dtype)
        self.actor_tx = optax.adam(1.0)  # times the state's hp["lr"] (sac.scaled)
        self.critic_tx = optax.adam(1.0)
        # Under jit: op by op, flax's init of the stacked critics took 20 s on a CPU.
        self._jit_init = jax.jit(self._init)

    def init(self, key, hp: dict | None = None) -> TD3State:
        return self._jit_init(key, hyper(self.cfg) if hp is None else hp)

    def _init(self, key, hp) -> TD3State:
        D, A = self.obs_dim, self.act_dim
        k1, k2 = jax.random.split(key)
        actor = self.actor_net.init(k1, jnp.zeros((1, 1, D)))["params"]
        critic = jax.vmap(lambda k: self.critic_net.init(k, jnp.zeros((1, 1, D + A)))["params"])(
            jax.random.split(k2, 2))
        return TD3State(actor=actor, critic=critic, actor_target=actor, critic_target=critic,
                        actor_opt=self.actor_tx.init(actor), critic_opt=self.critic_tx.init(critic),
                        step=jnp.zeros((), jnp.int32), hp=dict(hp))

    def policy_params(self, state: TD3State):
        return state.actor

    def eval_params(self, state: TD3State):
        return state.actor  # (agent.actor_avg is SAC's: config.validate)

    def pi(self, actor_params, obs):
        return jnp.tanh(self.actor_net.apply({"params": actor_params}, obs))

    def noise_std(self, robot_steps):
        """Exploration noise after `robot_steps` steps of one robot (the trainer passes its
        iteration count): the source decays it over one robot's 500k steps, so it must not
        count the steps of all parallel robots together."""
        a = self.cfg
        lo, hi = a.td3_expl_noise[1], a.td3_expl_noise[0]
        frac = jnp.clip(robot_steps / a.td3_expl_decay_steps, 0.0, 1.0)
        return hi + (lo - hi) * frac

    def window(self) -> int:
        """Transitions per replayed window: T (history; the last one learned) + n_step - 1."""
        return self.cfg.history + self.cfg.n_step - 1

    def act(self, actor_params, obs_seq, first, valid, key, robot_steps=0, deterministic=False):
        a = self.pi(actor_params, obs_seq[:, -1:])[:, 0]
        if deterministic:
            return a
        noise = self.noise_std(robot_steps) * jax.random.normal(key, a.shape)
        return jnp.clip(a + noise, -1.0, 1.0)

    @functools.partial(jax.jit, static_argnums=0)
    def update(self, state: TD3State, batch, key, alpha_eq8=None):
        """Learns transition T-1 of each window (the networks see the current step only)
        against the n-step target (sac.n_step_target; n = 1: the source's one-step target)."""
        a, hp = self.cfg, state.hp
        T = a.history
        obs = batch["obs"]
        S, S2 = obs[:, T - 1], obs[:, -1]  # the learned step and n steps on
        act = batch["action"][:, T - 1]
        ret, boot, mask = n_step_target(batch["reward"][:, T - 1:], batch["term"][:, T - 1:],
                                        batch["trunc"][:, T - 1:], hp["gamma"])
        noise = jnp.clip(a.td3_policy_noise * jax.random.normal(key, act.shape),
                         -a.td3_noise_clip, a.td3_noise_clip)
        a2 = jnp.clip(self.pi(state.actor_target, S2) + noise, -1.0, 1.0)
        q = lambda p, s, ac: self.critic_net.apply({"params": p}, jnp.concatenate([s, ac], -1))[  # noqa
            ..., 0]
        qt = jax.vmap(q, in_axes=(0, None, None))(state.critic_target, S2, a2)
        y = jax.lax.stop_gradient(hp["reward_scale"] * ret + boot * jnp.min(qt, 0))

        def critic_loss(cp):
            qs = jax.vmap(q, in_axes=(0, None, None))(cp, S, act)
            return 0.5 * jnp.sum(mask * jnp.sum((qs - y) ** 2, 0)) / jnp.maximum(mask.sum(), 1), qs

        (loss_q, qs), g = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        upd, critic_opt = self.critic_tx.update(g, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, scaled(upd, hp["lr"]))

        def actor_loss(ap):
            q1 = jax.tree.map(lambda p: p[0], critic)
            return -jnp.mean(q(q1, S, self.pi(ap, S)))

        loss_pi, ga = jax.value_and_grad(actor_loss)(state.actor)
        upd, actor_opt_new = self.actor_tx.update(ga, state.actor_opt, state.actor)
        actor_new = optax.apply_updates(state.actor, scaled(upd, hp["lr"]))
        do = (state.step % a.policy_every) == 0
        sel = lambda n, o: jax.tree.map(lambda x, y: jnp.where(do, x, y), n, o)  # noqa: E731
        tau = hp["tau"]
        soft = lambda t, p: jax.tree.map(  # noqa: E731
            lambda x, y: jnp.where(do, (1 - tau) * x + tau * y, x), t, p)
        actor = sel(actor_new, state.actor)
        new = state.replace(actor=actor, actor_opt=sel(actor_opt_new, state.actor_opt),
                            critic=critic, critic_opt=critic_opt,
                            actor_target=soft(state.actor_target, actor),
                            critic_target=soft(state.critic_target, critic), step=state.step + 1)
        return new, dict(loss_q=loss_q, loss_pi=loss_pi, q=jnp.mean(qs))
