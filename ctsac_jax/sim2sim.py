"""Sim-to-sim check: a trained policy on the test worlds in MJX physics (envs/mjx_env.py) at each
floor friction x motor limit, beside its kinematic evaluation.

The MJX runs use the same per-world keys as the kinematic ones (ctsac_jax.rollout.evaluate), so
run i of a world has the same start, goal, sensor noise, delays and dynamic discs in every
simulator and setting: the runs differ only in how the robot moves. All worlds, settings and
runs go through one jitted, vmapped rollout (friction and motor limit are data of the bank's
worlds, envs.mjx_env.tile_physics).
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np

from ctsac_jax import rollout

DEFAULT_FRICTIONS = "0.3,1.0"
DEFAULT_MOTOR_LIMITS = "0.02,1.5"


def parse_values(text: str, what: str, positive: bool) -> list:
    """'0.3,1.0' -> [0.3, 1.0]; ValueError with a one-line message naming the option."""
    try:
        vals = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ValueError(f"{what}: expected at least one number, got {text!r}")
    for v in vals:
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            raise ValueError(f"{what}: every value must be a finite number "
                             f"{'> 0' if positive else '>= 0'}, got {v:g}")
    return vals


def variant_name(policy: str, friction: float, motor_limit: float) -> str:
    return f"{policy} mjx mu={friction:g} tau={motor_limit:g}"


def run_layout(n_worlds: int, n_settings: int, runs: int, seed: int):
    """(tiled world of each run, its key) for all worlds x settings x runs, in that order. The
    keys of world w are the kinematic evaluation's (rollout.evaluate) for every setting."""
    per_world = [np.asarray(jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), w),
                                             runs)) for w in range(n_worlds)]
    keys = np.concatenate([per_world[w] for w in range(n_worlds) for _ in range(n_settings)])
    return np.repeat(np.arange(n_worlds * n_settings), runs), keys


def runs_of(n_settings: int, runs: int, world: int, setting: int) -> np.ndarray:
    """Indices, in run_layout's order, of the runs of one world at one setting."""
    return np.arange(runs) + (world * n_settings + setting) * runs


def evaluate_mjx(method, cfg, bank, frictions, motor_limits, runs: int, max_steps: int,
                 seed: int = 0, spec=None, progress: bool = True):
    """({variant name: method entry as in evaluate()'s res['methods']}, trajs, info)."""
    from envs.mjx_env import MjxNavEnv, tile_physics
    from envs.mjx_scene import RobotSpec

    spec = spec or RobotSpec()
    t0 = time.time()
    env = MjxNavEnv(cfg, bank, spec=spec, episode_steps=max_steps)
    tiled, combos = tile_physics(env.bank, frictions, motor_limits)
    W, C = bank.n_worlds, len(combos)
    worlds, keys = run_layout(W, C, runs, seed)
    out, trajs = rollout.rollout_policy(env, tiled, worlds, method.agent, method.params,
                                        jax.numpy.asarray(keys), max_steps,
                                        method.cfg.agent.history)
    seconds = round(time.time() - t0, 1)
    methods, traj_out = {}, {}
    for c, (mu, tau) in enumerate(combos):
        name = variant_name(method.name, mu, tau)
        outs, per_world = [], []
        for w in range(W):
            idx = runs_of(C, runs, w, c)
            o = {k: v[idx] for k, v in out.items()}
            outs.append(o)
            per_world.append(rollout.summarize(o))
            traj_out[(name, w)] = ([trajs[i] for i in idx], o["success"] > 0, o["collision"] > 0)
        methods[name] = dict(per_world=per_world, overall=rollout.summarize(rollout.pool(outs)),
                             seconds=seconds, source=method.path, sim="mjx", friction=mu,
                             motor_limit=tau, policy=method.name)
        if progress:
            srs = " ".join(f"{r['SR']['value']:.2f}" for r in per_world)
            print(f"  {name:>40s}  SR per world {srs}", flush=True)
    info = dict(policy=method.name, kinematic=method.name, variants=list(methods),
                robot=dataclasses.asdict(spec), wall_slots=env.n_slots,
                physics_steps_per_control_step=env.n_sub, seconds=seconds,
                dynamic_obstacles="kinematic discs: moved by the kinematic rule, seen by the "
                                  "analytic disc caster, touching one is a collision; not "
                                  "bodies in the MuJoCo scene")
    return methods, traj_out, info


def side_by_side(res) -> str:
    """Markdown: SR / SET per world, kinematic vs each MJX setting, one table per policy."""
    lines = []
    for info in res.get("sim2sim", []):
        cols = [info["kinematic"]] + info["variants"]
        heads = ["kinematic"] + [
            f"MJX mu={res['methods'][v]['friction']:g}, tau={res['methods'][v]['motor_limit']:g}"
            f" N m" for v in info["variants"]]
        lines += [f"Sim-to-sim, policy {info['policy']}: SR / SET (s) per test world "
                  f"(mu: wheel-floor friction, tau: wheel motor torque limit).", "",
                  "| world | " + " | ".join(heads) + " |", "|" + "---|" * (len(heads) + 1)]
        for wi, wname in enumerate(res["worlds"] + ["overall"]):
            cells = []
            for c in cols:
                m = res["methods"][c]
                r = m["overall"] if wname == "overall" else m["per_world"][wi]
                sr, st = r["SR"]["value"], r["SET_s"]["value"]
                cells.append(f"{sr:.2f} / {'-' if st != st else f'{st:.1f}'}")
            lines.append(f"| {wname} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(res, out: str):
    """sim2sim.png: per policy, SR and SET bars per world for kinematic and each setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    infos = res.get("sim2sim", [])
    W = len(res["worlds"])
    fig, axes = plt.subplots(len(infos), 2, figsize=(max(8, 1.8 * W + 3), 3.8 * len(infos)),
                             squeeze=False)
    for row, info in zip(axes, infos):
        rollout.bar_panels(row, res, [info["kinematic"]] + info["variants"])
        row[0].set_title(f"{info['policy']}: kinematic vs MJX", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
