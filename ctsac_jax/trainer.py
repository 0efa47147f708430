"""The jitted collect-and-learn loop: all robots act, step, store, the curriculum counts their
episodes, and the agent learns, inside `lax.scan` under `jit`.

One round = `update_every` environment iterations (every robot steps once per iteration)
followed by `grad_steps` gradient updates; a chunk is `chunk_rounds` rounds. `make_train`
returns a pure `train(key)` (for jit/vmap over seeds); the command line drives `init` and
`chunk` from the host, which only logs and checkpoints between chunks.

The scalar settings that change no shape (the agent's learning rate, tau, gamma, temperature,
reward scale; the reward weights) are data in the state (`hyper`), so `jax.vmap` over
`init(key, hp)` and `chunk` trains several agents in one compiled program (sweep.py).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from ctsac_jax import curriculum as cur_mod
from ctsac_jax import parallel
from ctsac_jax import replay as rb_mod
from ctsac_jax.config import Config, label_dim
from ctsac_jax.sac import SAC, hyper as agent_hyper
from ctsac_jax.td3 import TD3
from envs import expert as expert_mod
from envs import privileged
from envs.nav_env import NavEnv
from envs.reward import TERMS, term_key, weights as reward_weights
from envs.worlds import WorldBank, build_bank

NEVER = 2 ** 31 - 1  # the first iteration of a quantity that stayed finite

LOSS_KEYS = {"sac": ("loss_v", "loss_q", "loss_pi", "entropy", "q", "v", "alpha"),
             "td3": ("loss_q", "loss_pi", "q")}


@flax.struct.dataclass
class TrainState:
    agent: object
    env: object  # batched brax State
    hist_obs: jax.Array  # (N, T, D) each robot's last T observations, newest last
    hist_first: jax.Array  # (N, T) bool
    hist_valid: jax.Array  # (N, T) bool, False before the first observation ever
    replay: rb_mod.Replay
    cur: cur_mod.Curriculum
    reward_w: dict  # the reward weights (envs.reward.weights), data so that sweeps batch them
    key: jax.Array
    iteration: jax.Array
    env_steps: jax.Array
    updates: jax.Array


def hyper(cfg: Config) -> dict:
    """The settings a sweep may vary without recompiling: {"agent": {...}, "env": {...}}."""
    return {"agent": agent_hyper(cfg.agent), "env": reward_weights(cfg.env)}


def make_agent(cfg: Config, obs_dim: int):
    return (TD3 if cfg.agent.algo == "td3" else SAC)(cfg.agent, obs_dim)


def bank_key(cfg: Config, refresh: int = 0):
    return jax.random.fold_in(jax.random.PRNGKey(cfg.train.seed), 1000 + refresh)


class Trainer:
    def __init__(self, cfg: Config, bank: WorldBank | None = None, mesh=None):
        """mesh: a `parallel.make_mesh` to split the robots over its devices (None: one
        device, the program unchanged)."""
        self.cfg = cfg
        self.mesh = mesh
        self._window = None if mesh is None else parallel.window_sampler(mesh, rb_mod.window)
        self._state_sh = None
        self.bank = self.place(bank if bank is not None else build_bank(bank_key(cfg), cfg.env))
        self.env = NavEnv(cfg.env, self.bank)
        self.agent = make_agent(cfg, cfg.env.obs_size)
        self.N = cfg.train.num_envs
        self.E = cfg.train.expert_robots  # robots 0..E-1 follow the demonstrator
        self.T = cfg.agent.history
        self.L = cfg.env.n_levels
        self.rows = cfg.train.replay_capacity // self.N
        self.labels = cfg.agent.bc_weight > 0  # the demonstrator labels every transition
        self.loss_keys = (LOSS_KEYS[cfg.agent.algo] + (("loss_bc",) if self.labels else ())
                          + (("bc_kept",) if self.labels and cfg.agent.bc_filter else ()))
        # Built once: a fresh jax.jit per init() call would compile the reset again.
        self._reset = jax.jit(jax.vmap(self.env.reset_with, in_axes=(None, 0, None)))
        self._init_jit = None

    # ---- placement over devices ---------------------------------------------------------------
    def place(self, bank: WorldBank) -> WorldBank:
        """The world bank where the chunk reads it: copied on every device of the mesh."""
        return bank if self.mesh is None else parallel.copy_to_all(bank, self.mesh)

    def state_sharding(self):
        """Where the TrainState's arrays live: split over the mesh, or (no mesh) all on this
        host's first device. A restored checkpoint is placed so, whatever devices wrote it."""
        if self._state_sh is None:
            shape = jax.eval_shape(self._init, jax.random.PRNGKey(0), self.bank, hyper(self.cfg))
            if self.mesh is None:
                one = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
                self._state_sh = jax.tree.map(lambda _: one, shape)
            else:
                self._state_sh = parallel.state_sharding(shape, self.mesh, self.N)
        return self._state_sh

    # ---- state ----------------------------------------------------------------------------
    def init(self, key, bank: WorldBank | None = None, hp: dict | None = None) -> TrainState:
        """The initial state, from one compiled program (op by op it took some 80 small
        compiles; the values are the same, bit for bit)."""
        bank = self.bank if bank is None else bank
        hp = hyper(self.cfg) if hp is None else hp
        if self._init_jit is None:
            self._init_jit = (jax.jit(self._init) if self.mesh is None else
                              jax.jit(self._init, out_shardings=self.state_sharding()))
        return self._init_jit(key, bank, hp)

    def _init(self, key, bank: WorldBank, hp: dict) -> TrainState:
        c, N, T, D = self.cfg, self.N, self.T, self.cfg.env.obs_size
        k_agent, k_env, key = jax.random.split(key, 3)
        cur = cur_mod.init(c.curriculum, self.L, N - self.E)
        probs = cur_mod.level_probs(cur, c.curriculum.mode, self.L)
        env = self._reset(bank, jax.random.split(k_env, N), probs)
        last = jnp.arange(T) == T - 1
        z = jnp.zeros((), jnp.int32)
        ts = TrainState(
            agent=self.agent.init(k_agent, hp["agent"]), env=env,
            hist_obs=jnp.zeros((N, T, D)).at[:, -1].set(env.obs),
            hist_first=jnp.broadcast_to(last, (N, T)), hist_valid=jnp.broadcast_to(last, (N, T)),
            replay=rb_mod.init(self.rows, N, D, 2, label_dim(c.agent)), cur=cur,
            reward_w=dict(hp["env"]), key=key, iteration=z, env_steps=z,
            updates=z)
        # Distinct buffers for every leaf (targets start as copies): the chunk donates them all.
        return jax.tree.map(jnp.copy, ts)

    def zero_stats(self):
        f = lambda *s: jnp.zeros(s, jnp.float32)  # noqa: E731
        st = {k: f() for k in ("episodes", "success", "collision", "timeout", "ep_return",
                               "ep_length", "time_to_goal", "steps", "n_updates")}
        st.update(level_episodes=f(self.L), level_success=f(self.L))
        if self.E:
            st.update(expert_episodes=f(), expert_success=f())
        st.update({f"r_{k}": f() for k in TERMS})
        st.update({k: f() for k in self.loss_keys})
        # Non-finite values: how many, and the first iteration (counted as ts.iteration after
        # the step that made them) each quantity had one, so train.run can name the origin of
        # a NaN rather than the quantities it spread to later in the chunk.
        st.update(nonfinite_obs=f(), nonfinite_reward=f())
        st.update({f"nonfinite_{k}_at": jnp.full((), NEVER, jnp.int32)
                   for k in ("obs", "reward", *self.loss_keys)})
        return st

    # ---- one environment iteration ----------------------------------------------------------
    def _env_iter(self, bank, carry, key):
        ts, st = carry
        c, N = self.cfg, self.N
        k_act, k_rand = jax.random.split(key)
        warm = ts.replay.size * N < c.train.learning_starts
        # ts.iteration = steps of each robot (TD3's exploration noise decays over those)
        act = self.agent.act(self.agent.policy_params(ts.agent), ts.hist_obs, ts.hist_first,
                             ts.hist_valid, k_act, ts.iteration)
        act = jnp.where(warm, jax.random.uniform(k_rand, act.shape, minval=-1, maxval=1), act)
        E = self.E
        label = None
        if self.labels:  # the demonstrator's action at every robot's state (and the critic's
            # privileged values, agent.critic_priv)
            label = jax.vmap(lambda s: privileged.row(c.env, bank, s, c.agent.critic_priv))(
                ts.env.pipeline_state)
        if E:  # the demonstrator's robots, from the first iteration on
            if label is None:
                first_e = jax.tree.map(lambda x: x[:E], ts.env.pipeline_state)
                demo = jax.vmap(lambda s: expert_mod.action(c.env, bank, s))(first_e)
            else:
                demo = label[:E, :2]
            act = jnp.concatenate([demo, act[E:]])
        prev = ts.env
        nxt = jax.vmap(self.env.step_with, in_axes=(None, 0, 0, None, None))(
            bank, prev, act, True, ts.reward_w)
        done = nxt.done > 0
        trunc = nxt.info["truncation"] > 0
        replay = rb_mod.add(ts.replay, prev.obs, act, nxt.reward, done & ~trunc, trunc,
                            prev.info["first"] > 0, label)
        first = nxt.info["first"] > 0
        roll = lambda h, x: jnp.concatenate([h[:, 1:], x[:, None]], 1)  # noqa: E731
        m = nxt.metrics
        success = m["success"] > 0
        # m["level"]: the level of the episode that ended (the env resets after measuring it)
        # the curriculum and the logged rates count the policy's robots only (E onwards)
        cur, switched = cur_mod.update(ts.cur, done[E:], success[E:], c.curriculum, self.L,
                                       level=m["level"][E:].astype(jnp.int32))
        probs = cur_mod.level_probs(cur, c.curriculum.mode, self.L)
        nxt = nxt.replace(info=dict(nxt.info, level_probs=jnp.broadcast_to(probs, (N, self.L))))
        if c.curriculum.clear_replay_on_switch:
            replay = replay.replace(size=jnp.where(switched, 0, replay.size))
        own = jnp.arange(N) >= E
        df = (done & own).astype(jnp.float32)
        lvl = jax.nn.one_hot(m["level"].astype(jnp.int32), self.L) * df[:, None]
        st = dict(st)
        st["episodes"] += df.sum()
        for k in ("success", "collision", "timeout"):
            st[k] += (m[k] * df).sum()
        st["ep_return"] += (m["episode_return"] * df).sum()
        st["ep_length"] += (m["episode_length"] * df).sum()
        st["time_to_goal"] += (m["time_to_goal"] * df).sum()
        st["level_episodes"] += lvl.sum(0)
        st["level_success"] += (lvl * success[:, None]).sum(0)
        st["steps"] += N
        if E:
            de = (done & ~own).astype(jnp.float32)
            st["expert_episodes"] += de.sum()
            st["expert_success"] += (m["success"] * de).sum()
        for k in TERMS:
            st[f"r_{k}"] += m[term_key(k)].sum()
        for k, x in (("obs", nxt.obs), ("reward", nxt.reward)):
            bad = ~jnp.isfinite(x)
            st[f"nonfinite_{k}"] += bad.sum()
            st[f"nonfinite_{k}_at"] = jnp.where(bad.any(), jnp.minimum(
                st[f"nonfinite_{k}_at"], ts.iteration + 1), st[f"nonfinite_{k}_at"])
        ts = ts.replace(env=nxt, replay=replay, cur=cur,
                        hist_obs=roll(ts.hist_obs, nxt.obs), hist_first=roll(ts.hist_first, first),
                        hist_valid=roll(ts.hist_valid, jnp.ones((N,), bool)),
                        iteration=ts.iteration + 1, env_steps=ts.env_steps + N)
        return (ts, st), None

    # ---- one round: update_every iterations, then grad_steps updates ------------------------
    def _round(self, bank, carry, key):
        c = self.cfg
        k_env, k_upd = jax.random.split(key)
        carry, _ = jax.lax.scan(lambda cr, k: self._env_iter(bank, cr, k), carry,
                                jax.random.split(k_env, c.train.update_every))
        ts, st = carry
        if c.train.grad_steps == 0:
            return (ts, st), None
        span = self.agent.window()
        ready = (ts.replay.size * self.N >= c.train.learning_starts) & rb_mod.can_sample(
            ts.replay, span)
        alpha = cur_mod.temperature(ts.cur, ts.agent.hp["alpha0"], c.agent.alpha_decay)

        def learn(agent_state):
            def one(a_state, k):
                k1, k2 = jax.random.split(k)
                batch = rb_mod.sample(ts.replay, k1, c.agent.batch_size, span, self._window)
                if c.agent.bc_filter and c.agent.bc_filter_from > 1:
                    batch = dict(batch, stage=ts.cur.stage)
                a_state, aux = self.agent.update(a_state, batch, k2, alpha)
                return a_state, {kk: aux[kk] for kk in self.loss_keys}

            agent_state, aux = jax.lax.scan(one, agent_state,
                                            jax.random.split(k_upd, c.train.grad_steps))
            return agent_state, {k: v.sum() for k, v in aux.items()}, jnp.float32(
                c.train.grad_steps)

        def skip(agent_state):
            return agent_state, {k: jnp.zeros((), jnp.float32) for k in self.loss_keys}, \
                jnp.float32(0.0)

        agent_state, losses, n = jax.lax.cond(ready, learn, skip, ts.agent)
        st = dict(st)
        for k, v in losses.items():
            st[k] += v
            at = f"nonfinite_{k}_at"
            st[at] = jnp.where(jnp.isfinite(v), st[at], jnp.minimum(st[at], ts.iteration))
        st["n_updates"] += n
        ts = ts.replace(agent=agent_state, updates=ts.updates + n.astype(jnp.int32))
        return (ts, st), None

    def chunk(self, ts: TrainState, bank: WorldBank):
        """chunk_rounds rounds; returns the new state and sums of this chunk's statistics."""
        key, sub = jax.random.split(ts.key)
        ts = ts.replace(key=key)
        (ts, st), _ = jax.lax.scan(lambda cr, k: self._round(bank, cr, k), (ts, self.zero_stats()),
                                   jax.random.split(sub, self.cfg.train.chunk_rounds))
        st = dict(st, stage=ts.cur.stage.astype(jnp.float32),
                  success_rate=cur_mod.success_rate(ts.cur), window=ts.cur.count.astype(
                      jnp.float32), finished=ts.cur.finished.astype(jnp.float32),
                  n_e=ts.cur.n_e.astype(jnp.float32),
                  # the last window the curriculum tested (estimate="bound") and its newest level
                  tests=ts.cur.tests.astype(jnp.float32),
                  block_episodes=ts.cur.block_n.astype(jnp.float32),
                  block_success=ts.cur.block_rate,
                  block_newest_episodes=ts.cur.block_newest_n.astype(jnp.float32),
                  block_newest_success=ts.cur.block_newest_rate,
                  alpha_eq8=cur_mod.temperature(ts.cur, ts.agent.hp["alpha0"],
                                                self.cfg.agent.alpha_decay),
                  replay_rows=ts.replay.size.astype(jnp.float32),
                  # the state a checkpoint would keep: train.run saves none that holds a NaN
                  nonfinite_params=sum(jnp.sum(~jnp.isfinite(x)) for x in jax.tree.leaves(
                      ts.agent) if jnp.issubdtype(x.dtype, jnp.inexact)).astype(jnp.float32))
        return ts, st

    def steps_per_chunk(self) -> int:
        t = self.cfg.train
        return self.N * t.update_every * t.chunk_rounds

    def jit_chunk(self):
        if self.mesh is None:
            return jax.jit(self.chunk, donate_argnums=(0,))
        sh, rep = self.state_sharding(), parallel.replicated(self.mesh)
        return jax.jit(self.chunk, in_shardings=(sh, rep), out_shardings=(sh, rep),
                       donate_argnums=(0,))


def make_train(cfg: Config, bank: WorldBank | None = None):
    """A pure train(key, hp=None) -> (final TrainState, per-chunk statistics) that can be jitted
    and vmapped over seeds and over `hyper(cfg)` settings. It runs total_env_steps (rounded to
    whole chunks), without the host."""
    trainer = Trainer(cfg, bank)
    n_chunks = max(1, cfg.train.total_env_steps // trainer.steps_per_chunk())

    def train(key, hp=None):
        ts = trainer.init(key, hp=hp)
        return jax.lax.scan(lambda s, _: trainer.chunk(s, trainer.bank), ts, None,
                            length=n_chunks)

    return train
