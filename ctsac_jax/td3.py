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


@flax.struct.dataclass
class TD3State:
    actor: dict
    critic: dict  # stacked (2, ...)
    actor_target: dict
    critic_target: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    step: jax.Array


class TD3:
    def __init__(self, agent_cfg, obs_dim: int, act_dim: int = 2):
        self.cfg = a = agent_cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        dtype = jnp.dtype(a.compute_dtype)
        self.actor_net = MLPNet(out=act_dim, hidden=tuple(a.td3_hidden), dtype=dtype)
        self.critic_net = MLPNet(out=1, hidden=tuple(a.td3_hidden), dtype=dtype)
        self.actor_tx = optax.adam(a.lr)
        self.critic_tx = optax.adam(a.lr)
        # Under jit: op by op, flax's init of the stacked critics took 20 s on a CPU.
        self._jit_init = jax.jit(self._init)

    def init(self, key) -> TD3State:
        return self._jit_init(key)

    def _init(self, key) -> TD3State:
        D, A = self.obs_dim, self.act_dim
        k1, k2 = jax.random.split(key)
        actor = self.actor_net.init(k1, jnp.zeros((1, 1, D)))["params"]
        critic = jax.vmap(lambda k: self.critic_net.init(k, jnp.zeros((1, 1, D + A)))["params"])(
            jax.random.split(k2, 2))
        return TD3State(actor=actor, critic=critic, actor_target=actor, critic_target=critic,
                        actor_opt=self.actor_tx.init(actor), critic_opt=self.critic_tx.init(critic),
                        step=jnp.zeros((), jnp.int32))

    def policy_params(self, state: TD3State):
        return state.actor

    def pi(self, actor_params, obs):
        return jnp.tanh(self.actor_net.apply({"params": actor_params}, obs))

    def noise_std(self, env_steps):
        a = self.cfg
        lo, hi = a.td3_expl_noise[1], a.td3_expl_noise[0]
        frac = jnp.clip(env_steps / a.td3_expl_decay_steps, 0.0, 1.0)
        return hi + (lo - hi) * frac

    def act(self, actor_params, obs_seq, first, valid, key, env_steps=0, deterministic=False):
        a = self.pi(actor_params, obs_seq[:, -1:])[:, 0]
        if deterministic:
            return a
        noise = self.noise_std(env_steps) * jax.random.normal(key, a.shape)
        return jnp.clip(a + noise, -1.0, 1.0)

    @functools.partial(jax.jit, static_argnums=0)
    def update(self, state: TD3State, batch, key, alpha_eq8=None):
        a = self.cfg
        T = batch["action"].shape[1]
        obs = batch["obs"]
        S, S2 = obs[:, :T], obs[:, 1:]
        term = batch["term"].astype(jnp.float32)
        mask = 1.0 - batch["trunc"].astype(jnp.float32)
        noise = jnp.clip(a.td3_policy_noise * jax.random.normal(key, batch["action"].shape),
                         -a.td3_noise_clip, a.td3_noise_clip)
        a2 = jnp.clip(self.pi(state.actor_target, S2) + noise, -1.0, 1.0)
        q = lambda p, s, act: self.critic_net.apply({"params": p}, jnp.concatenate([s, act], -1))[  # noqa
            ..., 0]
        qt = jax.vmap(q, in_axes=(0, None, None))(state.critic_target, S2, a2)
        y = jax.lax.stop_gradient(a.reward_scale * batch["reward"]
                                  + a.gamma * (1.0 - term) * jnp.min(qt, 0))

        def critic_loss(cp):
            qs = jax.vmap(q, in_axes=(0, None, None))(cp, S, batch["action"])
            return 0.5 * jnp.sum(mask * jnp.sum((qs - y) ** 2, 0)) / jnp.maximum(mask.sum(), 1), qs

        (loss_q, qs), g = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        upd, critic_opt = self.critic_tx.update(g, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, upd)

        def actor_loss(ap):
            q1 = jax.tree.map(lambda p: p[0], critic)
            return -jnp.mean(q(q1, S, self.pi(ap, S)))

        loss_pi, ga = jax.value_and_grad(actor_loss)(state.actor)
        upd, actor_opt_new = self.actor_tx.update(ga, state.actor_opt, state.actor)
        actor_new = optax.apply_updates(state.actor, upd)
        do = (state.step % a.policy_every) == 0
        sel = lambda n, o: jax.tree.map(lambda x, y: jnp.where(do, x, y), n, o)  # noqa: E731
        soft = lambda t, p: jax.tree.map(  # noqa: E731
            lambda x, y: jnp.where(do, (1 - a.tau) * x + a.tau * y, x), t, p)
        actor = sel(actor_new, state.actor)
        new = state.replace(actor=actor, actor_opt=sel(actor_opt_new, state.actor_opt),
                            critic=critic, critic_opt=critic_opt,
                            actor_target=soft(state.actor_target, actor),
                            critic_target=soft(state.critic_target, critic), step=state.step + 1)
        return new, dict(loss_q=loss_q, loss_pi=loss_pi, q=jnp.mean(qs))
