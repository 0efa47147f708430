"""The rollout under the evaluation command (ctsac_jax/evaluate.py), the physics check
(ctsac_jax/sim2sim.py) and the validation while training (ctsac_jax/validation.py): all runs of a
policy in one vmapped, jitted rollout (a finished run is frozen), the classical planners' runs,
the per-world evaluation of the paper's protocol (IV-A) with its summaries (Wilson and bootstrap
95% CIs, SET), and the SR / SET bar panels the evaluation and the physics check both draw.

Imports run one way: evaluate (the command) imports sim2sim (the physics check) and this module,
sim2sim and validation import this module, and this module imports none of them.
"""

from __future__ import annotations

import functools
import os
import time
import zlib

import jax
import jax.numpy as jnp
import numpy as np

from ctsac_jax import stats
from envs.config import EnvConfig
from envs.nav_env import NavEnv

PLANNER_NAMES = ("rrt_star_dwa", "far")


def rollout_policy(env: NavEnv, bank, world, agent, params, keys, max_steps: int, T: int,
                   deterministic: bool = True):
    """All runs at once, of one world or of `world[i]` for run i; a finished run is frozen.
    Returns numpy arrays. The jitted rollout is built once per (env, agent, length) and takes
    the bank and the worlds as data. deterministic=False samples actions as training does."""
    R = keys.shape[0]
    f = compiled_rollout(env, agent, max_steps, T, deterministic)
    out, traj, start = f(bank, jnp.asarray(world, jnp.int32), params, keys)
    out = {k: np.asarray(v) for k, v in out.items()}
    traj = np.concatenate([np.asarray(start)[None], np.asarray(traj)], 0).transpose(1, 0, 2)
    lengths = np.where(out["steps"] > 0, out["steps"], max_steps).astype(int)
    return out, [traj[i, : lengths[i] + 1] for i in range(R)]


@functools.lru_cache(maxsize=8)  # env and agent hash by identity
def compiled_rollout(env: NavEnv, agent, max_steps: int, T: int, deterministic: bool = True,
                     trajectories: bool = True):
    """trajectories=False (validation): the outcomes alone, from a loop that stops once every
    run has ended (the same outcomes, bit for bit: the same per-step keys); traj is None."""
    return jax.jit(_make_rollout(env, agent, max_steps, T, deterministic, trajectories))


def _make_rollout(env: NavEnv, agent, max_steps: int, T: int, deterministic: bool = True,
                  trajectories: bool = True):
    def rollout(bank, world, params, keys):
        R = keys.shape[0]
        worlds = jnp.broadcast_to(world, (R,))
        st = jax.vmap(lambda k, w: env.reset_with(bank, k, world=w))(keys, worlds)
        last = jnp.arange(T) == T - 1
        hist = (jnp.zeros((R, T, env.observation_size)).at[:, -1].set(st.obs),
                jnp.broadcast_to(last, (R, T)), jnp.broadcast_to(last, (R, T)))
        zeros = jnp.zeros((R,))
        out0 = dict(success=zeros, collision=zeros, timeout=zeros, steps=zeros,
                    time_to_goal=zeros, path_length=zeros)
        rb0 = st.pipeline_state.robot
        start = jnp.stack([rb0.x, rb0.y], -1)

        def body(carry, k):
            st, (ho, hf, hv), done, out = carry
            act = agent.act(params, ho, hf, hv, k, deterministic=deterministic)
            nxt = jax.vmap(lambda s, a: env.step_with(bank, s, a, auto_reset=False))(st, act)
            new = (nxt.done > 0) & ~done
            m = nxt.metrics
            out = {key: jnp.where(new, m[src], out[key]) for key, src in (
                ("success", "success"), ("collision", "collision"), ("timeout", "timeout"),
                ("steps", "episode_length"), ("time_to_goal", "time_to_goal"),
                ("path_length", "path_length"))}
            st = jax.tree.map(lambda a, b: jnp.where(
                done.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), st, nxt)
            roll = lambda h, x: jnp.concatenate([h[:, 1:], x[:, None]], 1)  # noqa: E731
            hist = (roll(ho, st.obs), roll(hf, jnp.zeros((R,), bool)),
                    roll(hv, jnp.ones((R,), bool)))
            rb = st.pipeline_state.robot
            return (st, hist, done | new, out), jnp.stack([rb.x, rb.y], -1)

        step_keys = jax.random.split(keys[0], max_steps)
        init = (st, hist, jnp.zeros((R,), bool), out0)
        if not trajectories:
            def going(c):
                return (c[0] < max_steps) & ~jnp.all(c[1][2])

            def step(c):
                t, carry = c
                return t + 1, body(carry, step_keys[t])[0]

            _, (st, _, done, out) = jax.lax.while_loop(going, step, (jnp.zeros((), jnp.int32),
                                                                      init))
            return out, None, start
        (st, _, done, out), traj = jax.lax.scan(body, init, step_keys)
        return out, traj, start

    return rollout


def rollout_planner(name, env, bank, world, keys, max_steps):
    from ctsac_jax.planners import run_episode

    rows, trajs = [], []
    for i, k in enumerate(keys):
        r = run_episode(name, env, bank, world, k, max_steps, seed=i)
        rows.append(r)
        trajs.append(np.asarray(r["trajectory"]))
    out = {k: np.array([float(r[k]) if k != "time_to_goal" or r["success"] else 0.0
                        for r in rows]) for k in ("success", "collision", "timeout",
                                                  "time_to_goal", "path_length")}
    out["steps"] = np.array([r["steps"] for r in rows], float)
    return out, trajs


def summarize(out: dict) -> dict:
    n = len(out["success"])
    ok = out["success"] > 0
    k = int(ok.sum())
    res = dict(runs=n)
    for name in ("success", "collision", "timeout"):
        r, lo, hi = stats.wilson(int((out[name] > 0).sum()), n)
        res[{"success": "SR"}.get(name, name + "_rate")] = dict(value=r, ci=[lo, hi])
    for name, key in (("time_to_goal_s", "time_to_goal"), ("path_length_m", "path_length")):
        m, lo, hi = stats.bootstrap_mean(out[key][ok])
        res[name] = dict(value=m, ci=[lo, hi])
    v, lo, hi = stats.set_with_ci(out["time_to_goal"][ok], k, n)
    res["SET_s"] = dict(value=v, ci=[lo, hi])
    return res


def pool(outs):
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


class PolicyMethod:
    """A trained policy as an evaluation method. deterministic=False: it acts with sampled
    actions (as training acts) instead of its mean action, and its name says so."""

    def __init__(self, path: str, deterministic: bool = True):
        from ctsac_jax import policy_io

        self.cfg, self.agent, self.params, self.step = policy_io.load(path)
        self.name = self.cfg.name
        self.path = path
        self.deterministic = deterministic
        if os.path.isfile(os.path.join(path, "best.json")):  # RUN/best beside RUN in a table
            self.name += " (best on validation)"
        elif os.path.isfile(os.path.join(path, "live.json")):  # RUN/live (agent.actor_avg)
            self.name += " (last, live actor)"
        if not deterministic:
            self.name += " (sampled actions)"

    def run(self, env, bank, world, keys, max_steps):
        return rollout_policy(env, bank, world, self.agent, self.params, keys, max_steps,
                              self.cfg.agent.history, self.deterministic)


class PlannerMethod:
    def __init__(self, name: str):
        if name not in PLANNER_NAMES:
            raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}")
        self.name = name

    def run(self, env, bank, world, keys, max_steps):
        return rollout_planner(self.name, env, bank, world, keys, max_steps)


def world_key(seed: int, bank, w: int):
    """The runs' key for world w of a bank: from the seed and the world's own identity (its
    occupancy, first start-goal pair and heading), not its place in the bank, so a world or map
    scores the same alone and inside any suite."""
    ident = zlib.crc32(b"".join(np.ascontiguousarray(np.asarray(x)).tobytes() for x in (
        bank.occ[w], bank.pairs[w, 0], bank.heading[w])))
    return jax.random.fold_in(jax.random.PRNGKey(seed), ident & 0x7FFFFFFF)


def run_keys(seed: int, bank, w: int, runs: int):
    """The `runs` runs' keys (runs, 2) for world w: what evaluate(), validation and the scripts
    that score a policy's variants all draw, so each scores the same runs."""
    return jax.random.split(world_key(seed, bank, w), runs)


def outcome_shares(env, bank, worlds, agent, params, history: int, runs: int, max_steps: int,
                   seed: int = 0):
    """Per world of `worlds` (0-based bank indices), the shares of success, collision and
    time-out and the mean path length (m) over `runs` runs on evaluate()'s keys: for scripts
    that score a policy's variants (other weights, an observation held) against its
    evaluation, run for run."""
    rows = []
    for w in worlds:
        keys = run_keys(seed, bank, w, runs)
        out, _ = rollout_policy(env, bank, w, agent, params, keys, max_steps, history)
        rows.append({k: float(np.mean(out[k])) for k in ("success", "collision", "timeout",
                                                         "path_length")})
    return rows


def evaluate(methods, env_cfg: EnvConfig, runs: int = 100, max_steps: int = 1000, seed: int = 0,
             bank=None, world_names=None, progress=True):
    """{'worlds': names, 'methods': {name: {'per_world': [...], 'overall': ...}}, 'traj': ...}."""
    if bank is None:
        from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

        bank, world_names = build_test_bank(env_cfg), list(TEST_WORLD_NAMES)
    world_names = world_names or [f"world {i + 1}" for i in range(bank.n_worlds)]
    env = NavEnv(env_cfg, bank, episode_steps=max_steps)
    res = dict(worlds=world_names, runs=runs, max_steps=max_steps, seed=seed, methods={})
    trajs = {}
    for m in methods:
        t0 = time.time()
        outs, per_world = [], []
        for w in range(bank.n_worlds):
            keys = run_keys(seed, bank, w, runs)
            out, tr = m.run(env, bank, w, keys, max_steps)
            outs.append(out)
            per_world.append(summarize(out))
            trajs[(m.name, w)] = (tr, out["success"] > 0, out["collision"] > 0)
            if progress:
                sr = per_world[-1]["SR"]["value"]
                print(f"  {m.name:>14s}  {world_names[w][:40]:<40s} SR {sr:.2f}", flush=True)
        res["methods"][m.name] = dict(per_world=per_world, overall=summarize(pool(outs)),
                                      seconds=round(time.time() - t0, 1),
                                      source=getattr(m, "path", "planner"))
    return res, trajs, bank


def bar_panels(axes, res, names):
    """SR and SET bars with CIs per world and overall for the methods `names` on two axes."""
    W = len(res["worlds"])
    width = 0.8 / max(len(names), 1)
    for ax, key, label in ((axes[0], "SR", "success rate"), (axes[1], "SET_s", "SET (s)")):
        for j, n in enumerate(names):
            rows = res["methods"][n]["per_world"] + [res["methods"][n]["overall"]]
            v = np.array([r[key]["value"] for r in rows], float)
            lo = np.array([r[key]["ci"][0] for r in rows], float)
            hi = np.array([r[key]["ci"][1] for r in rows], float)
            x = np.arange(W + 1) + (j - (len(names) - 1) / 2) * width
            ax.bar(x, np.nan_to_num(v), width, label=n,
                   yerr=np.maximum(np.nan_to_num(np.stack([v - lo, hi - v])), 0), capsize=2)
        ax.set_xticks(range(W + 1))
        ax.set_xticklabels([f"W{i + 1}" for i in range(W)] + ["all"])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(fontsize=7, ncol=2)


def concat_banks(banks):
    from envs.worlds import stack_bank

    keys = ("occ", "field", "pairs", "n_pairs", "spawn", "n_dynamic")
    return stack_bank([{k: getattr(b, k) for k in keys} for b in banks],
                      headings=np.concatenate([np.asarray(b.heading) for b in banks]))


class Recorder:
    """A method whose runs' outcome arrays are kept (evaluate() returns only summaries)."""

    def __init__(self, method):
        self.method, self.name, self.outs = method, method.name, []
        self.path = getattr(method, "path", "planner")

    def run(self, env, bank, world, keys, max_steps):
        out, tr = self.method.run(env, bank, world, keys, max_steps)
        self.outs.append(out)
        return out, tr
