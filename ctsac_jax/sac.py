"""SAC as the paper writes it (III-B): actor, V, V target, twin Q (minimum), as pure functions.

Each replayed window holds T+1 steps of one robot; the transition learned is the last one (from
step T-1 to T), and the T-1 steps before it are burn-in: they form the history the networks
read, exactly as when acting (networks.py), and take no loss.
  Q_i:  1/2 (Q_i(h, a) - [r + gamma * (1 - term) * V_target(h')])^2, except at time-outs, whose
        successor is not stored (they are masked, not treated as terminal);
  V:    1/2 (V(h) - [min_i Q_i(h, a~) - alpha * log pi(a~|h)])^2;
  actor: alpha * log pi(a~|h) - min_i Q_i(h, a~).
With agent.critic_atoms > 0 (ours) V, V target and Q are categorical (ctsac_jax/categorical.py):
the squared errors become cross-entropies to the same targets as projected distributions (V's:
the smaller-mean critic's distribution at a~ shifted by -alpha log pi; Q's: r + gamma^n (1 -
term) times V target's atoms), and the actor's min_i Q_i is the smaller of the two means.
h is the window of T observations ending at the current step (for Q, with the stored actions
of the burn-in steps and the action being scored at the last step); h' the window one step on.
Fusion (small models are launch-bound): V, V target, Q1, Q2 share one architecture (V reads a
zero action) and run as one vmapped network over six (parameters, input) pairs, including the
stop-gradient copies of Q1, Q2 that score the actor's actions; one backward pass serves all
losses. Dropout is on in the networks being fitted and off in V target and in the Q copies that
form the targets and the actor objective.

The scalar settings (learning rate, tau, gamma, reward scale, temperature) live in the state
(`hp`), not in the compiled code, so that one program trains agents with different settings
side by side under `jax.vmap` (ctsac_jax/sweep.py).
"""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ctsac_jax import categorical, networks
from ctsac_jax.config import label_dim
from ctsac_jax.networks import segment_ids


@flax.struct.dataclass
class SACState:
    actor: dict
    critic: dict  # stacked (3, ...): V, Q1, Q2
    v_target: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    log_alpha: jax.Array
    alpha_opt: optax.OptState
    step: jax.Array
    hp: dict  # scalar settings, see hyper()
    # agent.actor_avg > 0: a Polyak average of the actor, the policy a run evaluates and saves
    # (eval_params); None when off, so the state and its checkpoints are as before
    actor_avg: dict | None = None


# agent.bc_loss=pre_tanh: labels clipped to +-BC_BOUND before atanh (the demonstrator's bang-bang
# +-1 has no finite pre-image), the error divided by atanh(BC_BOUND) so that a label at the
# bound against mu = 0 costs 1 as (tanh(0) - 0.95)^2 = 0.9 does
BC_BOUND = 0.95
AGENT_HYPER = ("lr", "tau", "gamma", "reward_scale", "alpha0", "target_entropy")


def hyper(agent_cfg) -> dict:
    """The agent's scalar settings as arrays (a pytree that jax.vmap can batch)."""
    return {k: jnp.asarray(getattr(agent_cfg, k), jnp.float32) for k in AGENT_HYPER}


def scaled(updates, lr):
    """Optimiser updates computed with learning rate 1, times the (traced) rate."""
    return jax.tree.map(lambda u: u * lr, updates)


def _decay_mask(min_ndim):
    return lambda params: jax.tree.map(lambda p: p.ndim >= min_ndim, params)


def actor_lr_factor(step, decay):
    """The actor's learning-rate multiplier at update `step` for agent.actor_lr_decay = (from,
    to, factor): 1 until `from`, linear to `factor` at `to`, `factor` after (ours, issue 24)."""
    if not decay:
        return 1.0
    lo, hi, f = decay
    frac = jnp.clip((jnp.asarray(step, jnp.float32) - lo) / (hi - lo), 0.0, 1.0)
    return 1.0 + (f - 1.0) * frac


def flat_adamw(weight_decay: float, decay_mask_fn, eps: float = 1e-8):
    """(ours) AdamW at learning rate 1 over all of a network's parameters as one vector: the
    same arithmetic as optax.adamw(1.0, weight_decay, mask=...), in a couple of kernels
    instead of a few per parameter array (a step is launch-bound at these sizes). The state is
    one (mu, nu) vector pair plus the count."""
    from jax.flatten_util import ravel_pytree

    inner = optax.scale_by_adam(eps=eps)

    def init(params):
        return inner.init(ravel_pytree(params)[0])

    def update(grads, state, params):
        flat_p, unravel = ravel_pytree(params)
        wd = ravel_pytree(jax.tree.map(lambda p, m: jnp.full(p.shape, weight_decay * m, p.dtype),
                                       params, decay_mask_fn(params)))[0]
        u, state = inner.update(ravel_pytree(grads)[0], state, flat_p)
        return unravel(-(u + wd * flat_p)), state

    return optax.GradientTransformation(init, update)


def n_step_target(reward, term, trunc, gamma):
    """The n-step return of the learned transition (FastTD3's n-step, time-out aware): reward,
    term, trunc (B, n) for the steps t .. t+n-1 -> (return, bootstrap weight, mask), so that
    y = return + weight * V_target(h_{t+n}).
    The sum stops at the first terminal step (goal or collision: no bootstrap). A time-out
    inside the n steps leaves no stored successor to bootstrap from, so such windows take no
    loss (mask 0), as a time-out at step t itself always did. n = 1 is eq. SAC's one-step
    target: r_t + gamma (1 - term_t) V_target(h_{t+1}), masked at time-outs."""
    n = reward.shape[-1]
    term = term.astype(jnp.float32)
    trunc = trunc.astype(jnp.float32)
    ended = jnp.maximum(term, trunc)
    # alive[k]: no step before k ended the episode (alive[0] = 1).
    alive = jnp.concatenate([jnp.ones_like(ended[:, :1]),
                             jnp.cumprod(1.0 - ended, -1)[:, :-1]], -1)
    disc = gamma ** jnp.arange(n, dtype=jnp.float32)
    ret = jnp.sum(disc * alive * reward, -1) if n > 1 else reward[:, 0]
    boot = gamma ** n * jnp.prod(1.0 - ended, -1) if n > 1 else gamma * (1.0 - term[:, 0])
    mask = 1.0 - jnp.max(alive * trunc, -1)
    return ret, boot, mask


def clip_per_network(grads, max_norm, stacked: bool):
    """Gradient-norm clipping per network (the original code clips each one to 0.5)."""
    if not stacked:
        return optax.clip_by_global_norm(max_norm).update(grads, optax.EmptyState())[0]
    sq = sum(jnp.sum(g.reshape(g.shape[0], -1) ** 2, -1) for g in jax.tree.leaves(grads))
    scale = jnp.minimum(1.0, max_norm / (jnp.sqrt(sq) + 1e-6))
    return jax.tree.map(lambda g: g * scale.reshape((-1,) + (1,) * (g.ndim - 1)), grads)


class SAC:
    def __init__(self, agent_cfg, obs_dim: int, act_dim: int = 2):
        self.cfg = a = agent_cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.actor_net = networks.make_net(a, 2 * act_dim)
        # agent.critic_atoms > 0: each critic reads out that many logits (ctsac_jax/categorical.py)
        self.atoms = a.critic_atoms
        self.critic_net = networks.make_net(a, max(1, self.atoms), a.critic_network or a.network)
        # the label row's columns the critics read beside the observation (agent.critic_priv)
        self.priv_dim = 0 if a.critic_priv == "none" else label_dim(a)
        # Learning rate 1 here, the state's hp["lr"] applied in update(): see scaled().
        if a.optimizer == "flat":
            self.actor_tx = flat_adamw(a.weight_decay, _decay_mask(2))
            self.critic_tx = flat_adamw(a.weight_decay, _decay_mask(3))
        else:
            self.actor_tx = optax.adamw(1.0, weight_decay=a.weight_decay, mask=_decay_mask(2))
            self.critic_tx = optax.adamw(1.0, weight_decay=a.weight_decay, mask=_decay_mask(3))
        self.alpha_tx = optax.adam(1.0)
        # Under jit: op by op, flax's init of the stacked critics took 20 s on a CPU.
        self._jit_init = jax.jit(self._init)

    # ---- parameters -----------------------------------------------------------------------
    def init(self, key, hp: dict | None = None) -> SACState:
        return self._jit_init(key, hyper(self.cfg) if hp is None else hp)

    def _init(self, key, hp) -> SACState:
        T, D, A = self.cfg.history, self.obs_dim, self.act_dim
        k1, k2 = jax.random.split(key)
        seg = jnp.zeros((1, T), jnp.int32)
        actor = self.actor_net.init(k1, jnp.zeros((1, T, D)), seg)["params"]
        P = self.priv_dim
        critic = jax.vmap(lambda k: self.critic_net.init(k, jnp.zeros((1, T, D + P + A)), seg)[
            "params"])(jax.random.split(k2, 3))
        v_target = jax.tree.map(lambda p: p[0], critic)
        log_alpha = jnp.log(jnp.maximum(hp["alpha0"], 1e-8)).astype(jnp.float32)
        return SACState(actor=actor, critic=critic, v_target=v_target,
                        actor_opt=self.actor_tx.init(actor), critic_opt=self.critic_tx.init(critic),
                        log_alpha=log_alpha, alpha_opt=self.alpha_tx.init(log_alpha),
                        step=jnp.zeros((), jnp.int32), hp=dict(hp),
                        actor_avg=actor if self.cfg.actor_avg > 0 else None)

    # ---- acting ---------------------------------------------------------------------------
    def policy_out(self, actor_params, obs_seq, seg, train=False, rngs=None):
        out = self.actor_net.apply({"params": actor_params}, obs_seq, seg, train, rngs=rngs)
        return networks.split_actor(out, self.cfg.log_std_min, self.cfg.log_std_max)

    def policy_params(self, state: SACState):
        """The actor that acts while training (and explores)."""
        return state.actor

    def eval_params(self, state: SACState):
        """The actor a run validates, checkpoints as its policy and evaluates: the averaged one
        when agent.actor_avg > 0 (issue 24: the live actor's test-world outcomes flipped
        between validations while training success stayed flat), else the live one."""
        return state.actor if state.actor_avg is None else state.actor_avg

    def select(self, actor_params, obs_seq, first, valid):
        """Actor Select: (mu, log_std) (N, A) from each robot's last T observations."""
        mu, log_std = self.policy_out(actor_params, obs_seq, segment_ids(first, valid))
        return mu[:, -1], log_std[:, -1]

    def act(self, actor_params, obs_seq, first, valid, key, robot_steps=0, deterministic=False):
        """Actions (N, A) from each robot's last T observations (robot_steps: unused by SAC)."""
        mu, log_std = self.select(actor_params, obs_seq, first, valid)
        if deterministic:
            return jnp.tanh(mu)
        return networks.squashed_gaussian(mu, log_std, key)[0]

    def improve(self, actor_params, batch, train=False, rngs=None):
        """Actor Improve: (mu, log_std) (B, A) at the learned step of each replayed window,
        the same function of the same T observations that act() reads when acting there."""
        T = self.cfg.history
        seg = segment_ids(batch["first"])[:, :T]
        mu, log_std = self.policy_out(actor_params, batch["obs"][:, :T], seg, train, rngs)
        return mu[:, -1], log_std[:, -1]

    # ---- learning -------------------------------------------------------------------------
    def alpha(self, state: SACState, alpha_eq8):
        return jnp.exp(state.log_alpha) if self.cfg.temperature == "learned" else alpha_eq8

    def window(self) -> int:
        """Transitions per replayed window: T (history, the last one learned) + n_step - 1."""
        return self.cfg.history + self.cfg.n_step - 1

    def _losses(self, actor_p, critic_p, state: SACState, batch, key, alpha):
        T, n, hp = self.cfg.history, self.cfg.n_step, state.hp
        obs, first = batch["obs"], batch["first"]
        seg_all = segment_ids(first)
        S, S2 = obs[:, :T], obs[:, n:n + T]  # the history at the current step and n steps on
        seg, seg2 = seg_all[:, :T], seg_all[:, n:n + T]
        k_act, k_drop_a, k_drop_c = jax.random.split(key, 3)
        mu, log_std = self.improve(actor_p, batch, True, {"dropout": k_drop_a})
        pi, logp = networks.squashed_gaussian(mu, log_std, k_act)  # (B, A), (B,)
        acts = batch["action"][:, :T]  # (B, T, A): the burn-in steps' stored actions, then a_t
        zero_a = jnp.zeros_like(acts)
        if self.priv_dim:  # the asymmetric critic's state beside each step's observation
            S = jnp.concatenate([S, batch["label"][:, :T]], -1)
            S2 = jnp.concatenate([S2, batch["label"][:, n:n + T]], -1)
        with_a = lambda act: jnp.concatenate([S, act], -1)  # noqa: E731
        x = [with_a(zero_a), jnp.concatenate([S2, zero_a], -1), with_a(acts),
             with_a(acts), with_a(acts.at[:, -1].set(pi)), with_a(acts.at[:, -1].set(pi))]
        sg = jax.lax.stop_gradient
        pick = lambda i: jax.tree.map(lambda p: p[i], critic_p)  # noqa: E731
        nets = [pick(0), state.v_target, pick(1), pick(2), sg(pick(1)), sg(pick(2))]
        segs = [seg, seg2, seg, seg, seg, seg]
        train = [True, False, True, True, False, False]
        q_filter = self.cfg.bc_weight > 0 and self.cfg.bc_filter
        # the demonstrator's action at the learned step (the row's first two columns)
        label = batch["label"][:, T - 1, :2] if self.cfg.bc_weight > 0 else None
        if q_filter:  # both critics, frozen, at the demonstrator's action in the policy's place
            x += [with_a(acts.at[:, -1].set(label))] * 2
            nets += [sg(pick(1)), sg(pick(2))]
            segs += [seg, seg]
            train += [False, False]
        out = jax.vmap(lambda p, xi, si, ti, k: self.critic_net.apply(
            {"params": p}, xi, si, ti, rngs={"dropout": k})[:, -1])(
            jax.tree.map(lambda *p: jnp.stack(p), *nets), jnp.stack(x), jnp.stack(segs),
            jnp.array(train), jax.random.split(k_drop_c, len(x)))  # (networks, B, out)
        ret, boot, mask = n_step_target(batch["reward"][:, T - 1:], batch["term"][:, T - 1:],
                                        batch["trunc"][:, T - 1:], hp["gamma"])
        if self.atoms:  # each network's distribution and its mean
            logits = out
            z = categorical.support(self.atoms, self.cfg.critic_vrange)
            probs = jax.nn.softmax(logits, -1)
            out = jnp.sum(probs * z, -1)
        else:
            out = out[..., 0]
        v, v_next, q1, q2, q1_pi, q2_pi = out[:6]  # each (B,): the last step of its window
        min_q_pi = jnp.minimum(q1_pi, q2_pi)
        if self.atoms:  # C51: cross-entropy to the projected target distributions
            p_pi = jnp.where((q1_pi <= q2_pi)[:, None], probs[4], probs[5])
            v_goal = sg(categorical.project(z[None] - alpha * logp[:, None], p_pi, z))
            loss_v = jnp.mean(categorical.cross_entropy(v_goal, logits[0]))
            y = sg(categorical.project(hp["reward_scale"] * ret[:, None] + boot[:, None] * z[None],
                                       probs[1], z))
            ce = categorical.cross_entropy(y, logits[2]) + categorical.cross_entropy(y, logits[3])
            loss_q = jnp.sum(mask * ce) / jnp.maximum(mask.sum(), 1)
        else:
            v_goal = sg(min_q_pi - alpha * logp)
            loss_v = 0.5 * jnp.mean((v - v_goal) ** 2)
            y = sg(hp["reward_scale"] * ret + boot * v_next)
            loss_q = 0.5 * jnp.sum(mask * ((q1 - y) ** 2 + (q2 - y) ** 2)) / jnp.maximum(
                mask.sum(), 1)
        loss_pi = jnp.mean(alpha * logp - min_q_pi)
        aux = dict(loss_v=loss_v, loss_q=loss_q, loss_pi=loss_pi, entropy=-jnp.mean(logp),
                   q=jnp.mean(q1), v=jnp.mean(v), logp=sg(jnp.mean(logp)))
        if self.cfg.bc_weight > 0:  # the demonstrator's action at the learned step (config.py)
            dims = jnp.array([1.0, self.cfg.bc_turn_weight])  # (v, w): config.bc_turn_weight
            if self.cfg.bc_loss == "pre_tanh":  # config.py: the gradient does not fade at +-1
                pre = jnp.arctanh(jnp.clip(label, -BC_BOUND, BC_BOUND))
                gap = (mu - pre) / np.arctanh(BC_BOUND)
            else:
                gap = jnp.tanh(mu) - label
            err = jnp.sum(dims * (jnp.abs(gap) if self.cfg.bc_loss == "absolute" else gap ** 2), -1)
            if q_filter:  # Q-filter (Nair et al. 2018): imitate only where the critics prefer it
                keep = sg(jnp.minimum(out[6], out[7]) > min_q_pi).astype(err.dtype)
                if "stage" in batch:  # the trainer's stage (agent.bc_filter_from > 1)
                    keep = jnp.where(batch["stage"] >= self.cfg.bc_filter_from, keep, 1.0)
                loss_bc = jnp.sum(keep * err) / err.shape[0]
                aux["bc_kept"] = jnp.mean(keep)
            else:
                loss_bc = jnp.mean(err)
            loss_pi = loss_pi + self.cfg.bc_weight * loss_bc
            aux["loss_bc"] = loss_bc
        return loss_v + loss_q + loss_pi, aux

    @functools.partial(jax.jit, static_argnums=0)
    def update(self, state: SACState, batch, key, alpha_eq8):
        a, hp = self.cfg, state.hp
        alpha = self.alpha(state, alpha_eq8)
        (_, aux), (g_actor, g_critic) = jax.value_and_grad(self._losses, argnums=(0, 1),
                                                           has_aux=True)(
            state.actor, state.critic, state, batch, key, alpha)
        g_actor = clip_per_network(g_actor, a.grad_clip, stacked=False)
        g_critic = clip_per_network(g_critic, a.grad_clip, stacked=True)
        upd, critic_opt = self.critic_tx.update(g_critic, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, scaled(upd, hp["lr"]))
        upd, actor_opt_new = self.actor_tx.update(g_actor, state.actor_opt, state.actor)
        actor_new = optax.apply_updates(
            state.actor, scaled(upd, hp["lr"] * actor_lr_factor(state.step, a.actor_lr_decay)))
        do_pi = (state.step % a.policy_every) == 0
        pick = lambda new, old: jax.tree.map(lambda n, o: jnp.where(do_pi, n, o), new, old)  # noqa
        actor, actor_opt = pick(actor_new, state.actor), pick(actor_opt_new, state.actor_opt)
        do_t = (state.step % a.target_every) == 0
        v_now = jax.tree.map(lambda p: p[0], critic)
        tau = hp["tau"]
        v_target = jax.tree.map(lambda t, v: jnp.where(do_t, (1 - tau) * t + tau * v, t),
                                state.v_target, v_now)
        actor_avg = state.actor_avg
        if actor_avg is not None:  # follows the actor at each of its updates
            k = a.actor_avg
            actor_avg = jax.tree.map(lambda m, p: jnp.where(do_pi, (1 - k) * m + k * p, m),
                                     actor_avg, actor)
        log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
        if a.temperature == "learned":
            g = -(aux["logp"] + hp["target_entropy"])
            upd, alpha_opt = self.alpha_tx.update(g, state.alpha_opt, log_alpha)
            log_alpha = optax.apply_updates(log_alpha, scaled(upd, hp["lr"]))
        aux = dict(aux, alpha=alpha)
        aux.pop("logp")
        return state.replace(actor=actor, critic=critic, v_target=v_target, actor_opt=actor_opt,
                             critic_opt=critic_opt, log_alpha=log_alpha, alpha_opt=alpha_opt,
                             step=state.step + 1, actor_avg=actor_avg), aux
