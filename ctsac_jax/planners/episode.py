"""Drives a classical planner through one episode of the JAX environment from a host loop.

The env calls are jitted once per env object (cached by id, with the env kept alive beside its
functions so that a recycled id cannot hit a stale entry); each step is one jitted call that
steps the env and scans the new pose, returning everything the host needs in one array.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ctsac_jax.planners.far import FARPlanner
from ctsac_jax.planners.rrt_star_dwa import RRTStarDWA
from envs import lidar

PLANNERS = {RRTStarDWA.name: RRTStarDWA, FARPlanner.name: FARPlanner}
_FNS = {}
SCAN_SALT = 0x5CA9  # separates the planner's scan noise stream from the episode key


def _pack(env, bank, st, scan_key):
    # The planner's scan (perceived ranges) of the state's pose, with its own noise draw.
    _, noisy = env.scan(bank, st, jax.random.fold_in(scan_key, st.pipeline_state.t))
    rb, m = st.pipeline_state.robot, st.metrics
    return jnp.concatenate([
        noisy, jnp.stack([rb.x, rb.y, rb.theta, rb.v, rb.w]), st.pipeline_state.goal,
        jnp.stack([st.done, m["success"], m["collision"], m["timeout"], m["path_length"],
                   m["time_to_goal"]])])


def env_functions(env):
    """(reset(bank, key, world, scan_key), step(bank, st, action, scan_key)), jitted once."""
    hit = _FNS.get(id(env))
    if hit is not None and hit[0] is env:
        return hit[1]

    def reset(bank, key, world, scan_key):
        st = env.reset_with(bank, key, world=world)
        return st, _pack(env, bank, st, scan_key)

    def step(bank, st, action, scan_key):
        st = env.step_with(bank, st, action, auto_reset=False)
        return st, _pack(env, bank, st, scan_key)

    fns = (jax.jit(reset), jax.jit(step))
    _FNS[id(env)] = (env, fns)
    return fns


def run_episode(name, env, bank, world, key, max_steps, seed=0, planner=None):
    """One episode of planner `name` in bank world `world`; see ctsac_jax.planners.

    `planner` may pass a ready instance (e.g. with non-default parameters) instead of building
    PLANNERS[name](env.cfg, seed)."""
    cfg = env.cfg
    if planner is None:
        planner = PLANNERS[name](cfg, seed)
    reset, step = env_functions(env)
    B = cfg.n_beams
    angles = lidar.beam_angles(B)
    scan_key = jax.random.fold_in(key, SCAN_SALT)
    st, out = reset(bank, key, jnp.asarray(world, jnp.int32), scan_key)
    out = np.asarray(out, np.float64)
    planner.reset(out[B + 5:B + 7])
    traj = [out[B:B + 2].copy()]
    done = False
    steps = 0
    for steps in range(1, int(max_steps) + 1):
        v, w = planner.act(out[B:B + 5], out[:B], angles)
        a = np.array([2.0 * v / cfg.v_max - 1.0, w / cfg.w_max], np.float32)
        st, out = step(bank, st, a, scan_key)
        out = np.asarray(out, np.float64)
        traj.append(out[B:B + 2].copy())
        if out[B + 7] > 0:
            done = True
            break
    flags = out[B + 8:B + 11] > 0.5 if done else np.array([False, False, True])
    success, collision = bool(flags[0]), bool(flags[1])
    return dict(success=success, collision=collision, timeout=not (success or collision),
                steps=int(steps), time_to_goal=float(steps * cfg.dt) if success else float("nan"),
                path_length=float(out[B + 11]), trajectory=np.asarray(traj))
