"""`python -m ctsac_jax.ceiling`: each training level's ceiling, measured by the classical planners.

    python -m ctsac_jax.ceiling --out docs/ceiling                   # 16 worlds x 2 pairs a level
    python -m ctsac_jax.ceiling --worlds 2 --pairs 1 --levels 3 5    # a quick look

For every level it generates `--worlds` training worlds (envs.worlds, as a training bank does),
draws `--pairs` random start-goal pairs in each (with the heading, dynamic obstacles and sensor
imperfections of a training reset), and drives each planner (ctsac_jax/planners: the FAR-style
replanner and RRT* + DWA) through each episode under the level's training episode limit
(env.max_steps). Both planners meet the same episodes. A level's ceiling is the share of its
episodes that at least one planner completes: the curriculum passes a level above beta (0.8),
and a level whose pairs no planner reaches caps what any policy can pass; fix the generator
then, not beta. Run it again whenever the generator changes.

Writes OUT/results.json (per level and planner: success, time-out and collision rates with 95%
Wilson intervals, mean time to goal, every failed episode) and OUT/results.md (the table).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from ctsac_jax import stats

BETA = 0.8  # Algorithm 1's advance threshold, which a level's ceiling must clear


def _git_commit() -> str:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "-C", here, "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return out.stdout.strip() + ("+changes" if dirty else "")
    except Exception:  # noqa: BLE001 - no git: the figures stand without it
        return "unknown"


def _rate(k: int, n: int) -> dict:
    r, lo, hi = stats.wilson(k, n)
    return dict(value=r, ci=[lo, hi], count=k)


def run_level(level: int, cfg, worlds: int, pairs: int, planners, seed: int = 0,
              progress=print) -> dict:
    """The planners on `worlds` x `pairs` episodes of training level `level` (1-based)."""
    import jax
    import jax.numpy as jnp

    from ctsac_jax.planners import env_functions, run_episode
    from envs.nav_env import NavEnv
    from envs.worlds import LEVELS, build_bank

    lv = level - 1
    limit = int(cfg.max_steps[lv])
    key = jax.random.fold_in(jax.random.PRNGKey(seed), level)
    bank = build_bank(jax.random.fold_in(key, 0), cfg, worlds_per_level=worlds, levels=(lv,))
    env = NavEnv(cfg, bank, episode_steps=limit)
    reset, _ = env_functions(env)
    B = cfg.n_beams
    episodes = []
    for w in range(worlds):
        for j in range(pairs):
            k = jax.random.fold_in(jax.random.fold_in(key, 1 + w), j)
            row = dict(world=w, pair=j, outcomes={})
            for name in planners:
                t0 = time.time()
                r = run_episode(name, env, bank, w, k, limit, seed=w * pairs + j)
                traj = r["trajectory"]
                if "start" not in row:  # the episode's pair, as run_episode's reset drew it
                    _, first = reset(bank, k, jnp.asarray(w, jnp.int32), k)
                    first = np.asarray(first, float)
                    start, goal = first[B:B + 2], first[B + 5:B + 7]
                    row.update(start=start.round(2).tolist(), goal=goal.round(2).tolist(),
                               distance_m=round(float(np.linalg.norm(goal - start)), 2))
                outcome = "success" if r["success"] else "collision" if r["collision"] else \
                    "timeout"
                row["outcomes"][name] = dict(
                    outcome=outcome, steps=r["steps"], path_m=round(r["path_length"], 2),
                    end=np.asarray(traj[-1]).round(2).tolist(),
                    seconds=round(time.time() - t0, 1))
            episodes.append(row)
            if progress:
                progress(f"  level {level} world {w:2d} pair {j}  {row['distance_m']:5.1f} m  "
                         + "  ".join(f"{n} {o['outcome']} ({o['steps']})"
                                     for n, o in row["outcomes"].items()), flush=True)
    n = len(episodes)
    out = dict(level=level, name=LEVELS[lv].name, max_steps=limit, episodes=n,
               pair_dist=[LEVELS[lv].pair_dist[0], LEVELS[lv].pair_dist[1]
                          if np.isfinite(LEVELS[lv].pair_dist[1]) else None],
               distance_m=dict(min=min(e["distance_m"] for e in episodes),
                               median=float(np.median([e["distance_m"] for e in episodes])),
                               max=max(e["distance_m"] for e in episodes)),
               planners={})
    for name in planners:
        oc = [e["outcomes"][name] for e in episodes]
        ok = [o for o in oc if o["outcome"] == "success"]
        out["planners"][name] = dict(
            success=_rate(len(ok), n),
            timeout=_rate(sum(o["outcome"] == "timeout" for o in oc), n),
            collision=_rate(sum(o["outcome"] == "collision" for o in oc), n),
            time_to_goal_s=float(np.mean([o["steps"] for o in ok]) * cfg.dt) if ok else None)
    any_ok = sum(any(o["outcome"] == "success" for o in e["outcomes"].values())
                 for e in episodes)
    out["ceiling"] = _rate(any_ok, n)
    out["failures"] = [e for e in episodes
                       if any(o["outcome"] != "success" for o in e["outcomes"].values())]
    return out


def markdown(res: dict) -> str:
    names = res["planners"]
    lines = [f"Each level: {res['worlds']} training worlds x {res['pairs']} random start-goal "
             f"pairs, the training episode limit (env.max_steps), seed {res['seed']}; "
             f"generator at {res['commit']}; {res['wall_s']:.0f} s on {res['host']}. "
             f"Rates with 95% Wilson intervals. Ceiling: the share of episodes that at least one "
             f"planner completes (beta = {BETA}).", "",
             "| level | steps | pairs (m) | " + " | ".join(
                 f"{n} success | {n} time-out | {n} collision" for n in names)
             + " | ceiling |",
             "|" + "---|" * (4 + 3 * len(names))]

    def f(r):
        return f"{r['value']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}]"

    for lv in res["levels"]:
        d = lv["distance_m"]
        cells = [f"{lv['level']} {lv['name']}", str(lv["max_steps"]),
                 f"{d['min']:.1f}-{d['max']:.1f} (median {d['median']:.1f})"]
        for n in names:
            p = lv["planners"][n]
            cells += [f(p["success"]), f(p["timeout"]), f(p["collision"])]
        cells.append(f(lv["ceiling"]) + (" **below beta**" if lv["ceiling"]["value"] <= BETA
                                         else ""))
        lines.append("| " + " | ".join(cells) + " |")
    fails = [(lv["level"], e) for lv in res["levels"] for e in lv["failures"]]
    if fails:
        lines += ["", "Failed episodes (world, pair, start -> goal, distance; each planner's "
                  "outcome after its steps):", ""]
        for level, e in fails:
            lines.append(f"- level {level}, world {e['world']} pair {e['pair']}: {e['start']} -> "
                         f"{e['goal']}, {e['distance_m']} m: " + "; ".join(
                             f"{n} {o['outcome']} at {o['steps']} steps, {o['path_m']} m driven, "
                             f"ended at {o['end']}" for n, o in e["outcomes"].items()))
    return "\n".join(lines) + "\n"


def main(argv=None):
    from ctsac_jax.planners import PLANNERS

    ap = argparse.ArgumentParser(prog="python -m ctsac_jax.ceiling", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worlds", type=int, default=16, help="training worlds a level (16)")
    ap.add_argument("--pairs", type=int, default=2, help="random start-goal pairs a world (2)")
    ap.add_argument("--levels", type=int, nargs="*", default=[1, 2, 3, 4, 5, 6],
                    choices=range(1, 7), metavar="LEVEL", help="levels 1-6 (all)")
    ap.add_argument("--planners", nargs="*", default=["far", "rrt_star_dwa"],
                    choices=sorted(PLANNERS), help="planners (both)")
    ap.add_argument("--config", default=None,
                    help="take the env section of this config (default: EnvConfig())")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="output folder (default: ceiling-<time>)")
    a = ap.parse_args(argv)
    if a.worlds < 1 or a.pairs < 1 or not a.planners or not a.levels:
        ap.error("--worlds and --pairs must be positive; give at least one level and planner")
    if a.config:
        from ctsac_jax import config as config_mod

        cfg = config_mod.load(a.config).env
    else:
        from envs.config import EnvConfig

        cfg = EnvConfig()
    t0, commit = time.time(), _git_commit()  # the code that runs, not the one at the end
    levels = []
    for level in sorted(set(a.levels)):
        t1 = time.time()
        levels.append(run_level(level, cfg, a.worlds, a.pairs, a.planners, a.seed))
        lv = levels[-1]
        lv["seconds"] = round(time.time() - t1, 1)
        print(f"level {level}: ceiling {lv['ceiling']['value']:.2f}, " + ", ".join(
            f"{n} {p['success']['value']:.2f} success / {p['timeout']['value']:.2f} time-out / "
            f"{p['collision']['value']:.2f} collision" for n, p in lv["planners"].items())
              + f" ({time.time() - t1:.0f} s)", flush=True)
    import platform

    res = dict(worlds=a.worlds, pairs=a.pairs, seed=a.seed, planners=a.planners,
               config=a.config or "EnvConfig()", commit=commit,
               host=f"{platform.node()} ({os.cpu_count()} CPUs)",
               wall_s=round(time.time() - t0, 1), levels=levels)
    out = a.out or time.strftime("ceiling-%Y%m%d-%H%M%S")
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(res, f, indent=1)
    md = markdown(res)
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(md)
    print(md)
    low = [lv["level"] for lv in levels if lv["ceiling"]["value"] <= BETA]
    if low:
        print(f"levels {low}: ceiling at or below beta = {BETA}: no policy can pass them; fix "
              f"the generator (envs/worlds.py)", file=sys.stderr)
    print(f"written: {out}/results.json, results.md ({res['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
