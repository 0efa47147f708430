"""The paper's evaluation protocol (IV-A): held-out test worlds, R runs per world from the
world's fixed start and goal (runs differ in sensor noise, delays, dynamic obstacles and seed),
at most 1000 steps a run, all runs of a world in one vmapped, jitted rollout.

    python -m ctsac_jax.evaluate RUN_DIR [RUN_DIR ...] [--planner rrt_star_dwa far]
        [--runs 100] [--max-steps 1000] [--map MAP.yaml --start X Y YAW --goal X Y] [--out DIR]
        [--maps DIR_OR_SUITE] [--sample]
        [--sim mjx [--friction 0.3,1.0] [--motor-limit 0.02,1.5]]

Metrics per world and overall: success rate (SR), collision and time-out rates (Wilson 95% CIs),
mean time to goal of the successful runs and mean path length (bootstrap 95% CIs), and the
success-rate-weighted exploration time SET = (mean time to goal of successful runs) / SR, in
seconds (the paper does not define SET; lower is better, and it grows as SR falls). Outputs:
results.json, results.md, sr_set.png (bars with CIs, as the paper's Fig. 7 d-f) and
trajectories.png (each world with every method's runs drawn over it).

--maps evaluates a suite of ROS maps instead of the test worlds, every map from its own start and
goal (the held-out suite: `--maps maps/heldout`, written by envs/heldout_maps.py); results.md
then has a row per map and method, and SR, collision and time-out rates per family and as the
mean over all maps.

--sample: the policies act with sampled actions (as training does, what the curriculum counts)
instead of their mean action (what an exported policy does); the runs' starts, goals, sensor
draws and discs are the same as without it.

--sim mjx adds a sim-to-sim check (ctsac_jax/sim2sim.py): each policy also runs in MuJoCo MJX
physics (envs/mjx_env.py) at every floor friction x wheel motor torque limit (N m), from the same
starts, goals and sensor draws; results.md then ends with a side-by-side table (SR / SET per
world, kinematic vs each MJX setting) and sim2sim.png shows it as bars.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from ctsac_jax.networks import segment_ids  # noqa: F401  (policies build masks from it)
from ctsac_jax.rollout import (PLANNER_NAMES, PlannerMethod, PolicyMethod, Recorder, bar_panels,
                               concat_banks, evaluate, pool, summarize)
from envs.config import EnvConfig


def _fmt(d, digits=2):
    v = d["value"]
    if v != v:  # NaN
        return "-"
    lo, hi = d["ci"]
    return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def markdown(res) -> str:
    lines = [f"Runs per world: {res['runs']}, at most {res['max_steps']} steps (dt 0.1 s). "
             f"95% CIs: Wilson for rates, bootstrap for times. SET = mean time to goal of "
             f"successful runs / SR (s).", ""]
    head = "| world | method | SR | SET (s) | time to goal (s) | collision | time-out | path (m) |"
    lines += [head, "|" + "---|" * 8]
    for wi, wname in enumerate(res["worlds"] + ["overall"]):
        for name, m in res["methods"].items():
            r = m["overall"] if wname == "overall" else m["per_world"][wi]
            lines.append(f"| {wname} | {name} | {_fmt(r['SR'])} | {_fmt(r['SET_s'], 1)} | "
                         f"{_fmt(r['time_to_goal_s'], 1)} | {_fmt(r['collision_rate'])} | "
                         f"{_fmt(r['timeout_rate'])} | {_fmt(r['path_length_m'], 1)} |")
    return "\n".join(lines) + "\n"


def plot_bars(res, out: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    W = len(res["worlds"])
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * W + 3), 3.8))
    bar_panels(axes, res, list(res["methods"]))
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


TRAJECTORY_LEGEND = "trajectories (solid: success, dotted: failure, x: collision)"


def save_trajectory_grid(fig, axes, n_used: int, out: str, dpi: int,
                         title: str = TRAJECTORY_LEGEND):
    """Blank the grid's unused panels, title it with the line legend, write it and close it."""
    import matplotlib.pyplot as plt
    rows, cols = axes.shape
    for w in range(n_used, rows * cols):
        axes[w // cols, w % cols].axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def plot_trajectories(res, trajs, bank, cfg: EnvConfig, out: str, per_method: int = 10):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res["methods"])
    W = bank.n_worlds
    cols = min(W, 3)
    rows = (W + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    S = cfg.arena_size
    for w in range(W):
        ax = axes[w // cols, w % cols]
        ax.imshow(np.asarray(bank.occ[w]), origin="lower", extent=[0, S, 0, S], cmap="Greys",
                  vmin=0, vmax=1.3)
        p = np.asarray(bank.pairs[w, 0])
        for j, n in enumerate(names):
            tr, ok, col = trajs[(n, w)]
            for i, t in enumerate(tr[:per_method]):
                ax.plot(t[:, 0], t[:, 1], color=colors[j % len(colors)], lw=0.8, alpha=0.7,
                        label=n if i == 0 else None, ls="-" if ok[i] else ":")
                if col[i]:
                    ax.plot(t[-1, 0], t[-1, 1], "x", color=colors[j % len(colors)], ms=4)
        ax.plot(p[0], p[1], "o", color="tab:green", ms=7)
        ax.plot(p[2], p[3], "*", color="gold", ms=13, markeredgecolor="k")
        ax.set_title(res["worlds"][w][:45], fontsize=8)
        ax.set_xticks([]), ax.set_yticks([]), ax.set_xlim(0, S), ax.set_ylim(0, S)
        if w == 0:
            ax.legend(fontsize=6, loc="lower right")
    save_trajectory_grid(fig, axes, W, out, dpi=110)


def write_outputs(res, trajs, bank, cfg, out_dir: str):
    """results.json, results.md, sr_set.png, trajectories.png; with a sim-to-sim check also
    its side-by-side table (in results.md) and sim2sim.png."""
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "results.json"), "w") as f:
        json.dump(res, f, indent=1)
    text = markdown(res)
    if res.get("sim2sim"):
        from ctsac_jax import sim2sim

        text += "\n" + sim2sim.side_by_side(res)
        sim2sim.plot(res, os.path.join(out_dir, "sim2sim.png"))
    with open(os.path.join(out_dir, "results.md"), "w") as f:
        f.write(text)
    plot_bars(res, os.path.join(out_dir, "sr_set.png"))
    plot_trajectories(res, trajs, bank, cfg, os.path.join(out_dir, "trajectories.png"))
    return out_dir


def evaluate_run(run_dir: str, runs: int = 100, max_steps: int = 1000, best_dir=None,
                 live_dir=None):
    """The run's last policy on the test worlds, and with best_dir (RUN/best, the policy the
    run recommends when validation is on) that one too, and with live_dir (RUN/live: the live
    actor when the run's policy is the averaged one, agent.actor_avg) that one, each labelled,
    into RUN/eval/."""
    methods = [PolicyMethod(run_dir)]
    if best_dir is not None or live_dir is not None:
        methods[0].name += " (last, averaged actor)" if live_dir else " (last)"
    if best_dir is not None:
        methods.append(PolicyMethod(best_dir))  # named "... (best on validation)" by best.json
    if live_dir is not None:
        methods.append(PolicyMethod(live_dir))  # named "... (last, live actor)" by live.json
    res, trajs, bank = evaluate(methods, methods[0].cfg.env, runs=runs, max_steps=max_steps)
    out = write_outputs(res, trajs, bank, methods[0].cfg.env, os.path.join(run_dir, "eval"))
    print(f"evaluation: {os.path.join(out, 'results.md')}")
    return res


# ---- map suites (--maps) -------------------------------------------------------------------
def load_suite(path: str, cfg: EnvConfig):
    """(entries, MapWorlds) of the suite at `path` (envs.maps.read_suite), each map with its
    start and goal, under the policy's env config `cfg`. Raises MapError (one line)."""
    from envs.maps import MapWorld, read_suite

    entries = read_suite(path)
    return entries, [MapWorld(e["yaml"], cfg, start=e["start"], goal=e["goal"]) for e in entries]


def evaluate_suite(methods, entries, worlds, runs: int = 100, max_steps: int = 1000,
                   seed: int = 0, progress=True):
    """evaluate() on every map of a suite: maps whose env configs agree (same resolution and
    size) share one bank, so that a policy's rollout compiles once per group; the runs of a
    map use the keys of its own identity (rollout.world_key), wherever it sits in the suite. Returns (res, trajs): res as evaluate()'s
    (one 'world' per map, 'overall' pooling every run) plus the suite's maps and families and,
    per method, 'per_family' and 'mean_over_maps' (the mean of the maps' SR, collision and
    time-out rates); trajs[(method, map index)] in each map's env frame."""
    groups = {}
    for i, mw in enumerate(worlds):
        groups.setdefault(mw.cfg, []).append(i)
    names = [e["name"] for e in entries]
    per = {m.name: [None] * len(worlds) for m in methods}
    outs = {m.name: [None] * len(worlds) for m in methods}
    secs = {m.name: 0.0 for m in methods}
    trajs = {}
    for gcfg, idx in groups.items():
        recs = [Recorder(m) for m in methods]
        bank = concat_banks([worlds[i].bank for i in idx])
        g, tr, _ = evaluate(recs, gcfg, runs, max_steps, seed, bank, [names[i] for i in idx],
                            progress)
        for m, rec in zip(methods, recs):
            r = g["methods"][m.name]
            secs[m.name] += r["seconds"]
            for j, i in enumerate(idx):
                per[m.name][i] = r["per_world"][j]
                outs[m.name][i] = rec.outs[j]
                trajs[(m.name, i)] = tr[(m.name, j)]
    families = list(dict.fromkeys(e["family"] for e in entries))
    res = dict(worlds=names, runs=runs, max_steps=max_steps, seed=seed, families=families,
               maps=[dict(name=e["name"], family=e["family"], yaml=e["yaml"],
                          start=list(e["start"]), goal=list(e["goal"]),
                          resolution=w.cfg.cell_size) for e, w in zip(entries, worlds)],
               methods={})
    for m in methods:
        rows = per[m.name]

        def block(sel):
            return dict(maps=len(sel), **{k: float(np.mean([rows[i][k]["value"] for i in sel]))
                                          for k in ("SR", "collision_rate", "timeout_rate")})

        fam = {f: block([i for i, e in enumerate(entries) if e["family"] == f])
               for f in families}
        res["methods"][m.name] = dict(per_world=rows, per_family=fam,
                                      mean_over_maps=block(range(len(entries))),
                                      overall=summarize(pool(outs[m.name])),
                                      seconds=round(secs[m.name], 1),
                                      source=getattr(m, "path", "planner"))
    return res, trajs


def suite_markdown(res) -> str:
    names = list(res["methods"])
    lines = [f"{len(res['worlds'])} maps in {len(res['families'])} families, {res['runs']} runs "
             f"per map from its start and goal, at most {res['max_steps']} steps (dt 0.1 s). "
             f"Rates with Wilson 95% CIs; SET = mean time to goal of successful runs / SR (s).",
             "", "| map | family | method | SR | collision | time-out | SET (s) | path (m) |",
             "|" + "---|" * 8]
    for i, mp in enumerate(res["maps"]):
        for n in names:
            r = res["methods"][n]["per_world"][i]
            lines.append(f"| {mp['name']} | {mp['family']} | {n} | {_fmt(r['SR'])} | "
                         f"{_fmt(r['collision_rate'])} | {_fmt(r['timeout_rate'])} | "
                         f"{_fmt(r['SET_s'], 1)} | {_fmt(r['path_length_m'], 1)} |")
    lines += ["", "Per family and over all maps (the mean of the maps' rates):", "",
              "| family | maps | method | SR | collision | time-out |", "|" + "---|" * 6]
    for f in res["families"] + [None]:
        for n in names:
            m = res["methods"][n]
            b = m["mean_over_maps"] if f is None else m["per_family"][f]
            label = "**all maps**" if f is None else f
            lines.append(f"| {label} | {b['maps']} | {n} | {b['SR']:.2f} | "
                         f"{b['collision_rate']:.2f} | {b['timeout_rate']:.2f} |")
    lines += ["", "All runs pooled (95% Wilson CIs): " + "; ".join(
        f"{n} SR {_fmt(res['methods'][n]['overall']['SR'])}" for n in names)]
    return "\n".join(lines) + "\n"


def plot_suite_trajectories(res, trajs, worlds, out: str, per_method: int = 10):
    """Every map in its own frame (metres) with every method's runs drawn over it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res["methods"])
    W = len(worlds)
    cols = min(W, 4)
    rows = (W + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.7 * rows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for w, mw in enumerate(worlds):
        ax = axes[w // cols, w % cols]
        S = mw.cfg.arena_size
        ox, oy = mw.origin
        ax.imshow(np.asarray(mw.bank.occ[0]), origin="lower", extent=[ox, ox + S, oy, oy + S],
                  cmap="Greys", vmin=0, vmax=1.3, interpolation="nearest")
        p = np.asarray(mw.bank.pairs[0, 0])
        for j, n in enumerate(names):
            tr, ok, col = trajs[(n, w)]
            c = colors[j % len(colors)]
            for i, t in enumerate(tr[:per_method]):
                ax.plot(t[:, 0] + ox, t[:, 1] + oy, color=c, lw=0.8, alpha=0.7,
                        label=n if i == 0 else None, ls="-" if ok[i] else ":")
                if col[i]:
                    ax.plot(t[-1, 0] + ox, t[-1, 1] + oy, "x", color=c, ms=4)
        ax.plot(p[0] + ox, p[1] + oy, "o", color="tab:green", ms=6)
        ax.plot(p[2] + ox, p[3] + oy, "*", color="gold", ms=11, markeredgecolor="k")
        srs = ", ".join(f"{res['methods'][n]['per_world'][w]['SR']['value']:.2f}" for n in names)
        ax.set_title(f"{res['worlds'][w][:30]} ({res['maps'][w]['family']}): SR {srs}",
                     fontsize=7)
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_xlim(ox, ox + S), ax.set_ylim(oy, oy + S)
        if w == 0:
            ax.legend(fontsize=6, loc="lower right")
    save_trajectory_grid(fig, axes, W, out, dpi=90)


def write_suite_outputs(res, trajs, worlds, out_dir: str):
    """results.json, results.md, sr_set.png and trajectories.png of a suite evaluation."""
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "results.json"), "w") as f:
        json.dump(res, f, indent=1)
    with open(os.path.join(out_dir, "results.md"), "w") as f:
        f.write(suite_markdown(res))
    plot_bars(res, os.path.join(out_dir, "sr_set.png"))
    plot_suite_trajectories(res, trajs, worlds, os.path.join(out_dir, "trajectories.png"))
    return out_dir


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ctsac_jax.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs_dirs", nargs="*", metavar="RUN_DIR",
                    help="trained runs (or their checkpoints/ folders or checkpoint steps)")
    ap.add_argument("--planner", nargs="*", default=[], choices=PLANNER_NAMES,
                    help="classical planners to evaluate alongside")
    ap.add_argument("--runs", type=int, default=100, help="runs per world (paper: 100)")
    ap.add_argument("--max-steps", type=int, default=1000, help="steps per run (paper: 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--map", default=None, help="evaluate on a ROS map_server YAML instead")
    ap.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "YAW"))
    ap.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"))
    ap.add_argument("--maps", default=None, metavar="DIR_OR_SUITE",
                    help="evaluate on every map of a suite, each from its own start and goal: "
                         "a folder of map YAMLs with start/goal keys (maps/heldout), a folder "
                         "with suite.json, or a suite JSON file (envs.maps.read_suite)")
    ap.add_argument("--out", default=None, help="output folder (default: eval-<time>)")
    ap.add_argument("--sample", action="store_true",
                    help="the policies act with sampled actions, as in training, instead of "
                         "their mean action (each method's name says so)")
    ap.add_argument("--sim", default="kinematic", choices=("kinematic", "mjx"),
                    help="mjx: also run each policy in MuJoCo MJX physics (sim-to-sim check)")
    ap.add_argument("--friction", default=None,
                    help="with --sim mjx: wheel-floor friction values, comma-separated "
                         "(default 0.3,1.0)")
    ap.add_argument("--motor-limit", default=None,
                    help="with --sim mjx: wheel motor torque limits in N m, comma-separated "
                         "(default 0.02,1.5)")
    a = ap.parse_intermixed_args(argv)  # RUN_DIRs before and after options
    from ctsac_jax import xla_cache

    xla_cache.enable()  # before the first compile
    from ctsac_jax.policy_io import PolicyLoadError
    from envs.maps import MapError, MapWorld

    if not a.runs_dirs and not a.planner:
        ap.error("give at least one RUN_DIR or --planner")
    if a.runs < 1 or a.max_steps < 1:
        ap.error("--runs and --max-steps must be positive")
    if a.maps is not None and (a.map or a.start or a.goal):
        ap.error("--maps evaluates a suite, each map from its own start and goal: drop --map, "
                 "--start and --goal")
    if a.maps is not None and a.sim == "mjx":
        ap.error("--sim mjx is not available with --maps")
    if a.sample and (a.sim == "mjx" or not a.runs_dirs):
        ap.error("--sample samples trained policies' actions: give a RUN_DIR, without --sim mjx")
    physics = None
    if a.sim == "mjx":
        from ctsac_jax import sim2sim

        if a.planner:
            ap.error("--sim mjx checks trained policies; evaluate planners without it")
        if not a.runs_dirs:
            ap.error("--sim mjx needs at least one RUN_DIR")
        try:
            physics = (sim2sim.parse_values(a.friction or sim2sim.DEFAULT_FRICTIONS,
                                            "--friction", positive=False),
                       sim2sim.parse_values(a.motor_limit or sim2sim.DEFAULT_MOTOR_LIMITS,
                                            "--motor-limit", positive=True))
        except ValueError as e:
            ap.error(str(e))
    elif a.friction is not None or a.motor_limit is not None:
        ap.error("--friction and --motor-limit need --sim mjx")
    try:
        methods = ([PolicyMethod(p, deterministic=not a.sample) for p in a.runs_dirs]
                   + [PlannerMethod(p) for p in a.planner])
        cfg = methods[0].cfg.env if a.runs_dirs else EnvConfig()
        for m in methods[1:]:
            if hasattr(m, "cfg") and m.cfg.env.obs_size != cfg.obs_size:
                raise PolicyLoadError(f"{m.path}: its observation differs from {methods[0].path}")
        bank, names, suite = None, None, None
        if a.maps is not None:
            suite = load_suite(a.maps, cfg)
        elif a.map:
            mw = MapWorld(a.map, cfg, start=a.start, goal=a.goal)
            cfg, bank, names = mw.cfg, mw.bank, [os.path.basename(a.map)]
    except (PolicyLoadError, MapError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    seen = {}
    for m in methods:  # two runs of one config would collide in the tables
        seen[m.name] = seen.get(m.name, 0) + 1
        if seen[m.name] > 1:
            m.name = f"{m.name}#{seen[m.name]}"
    if suite is not None:
        res, trajs = evaluate_suite(methods, *suite, a.runs, a.max_steps, a.seed)
        res["suite"] = a.maps
        out = write_suite_outputs(res, trajs, suite[1],
                                  a.out or time.strftime("eval-%Y%m%d-%H%M%S"))
        print(suite_markdown(res))
        print(f"written: {out}/results.json, results.md, sr_set.png, trajectories.png")
        return 0
    res, trajs, bank = evaluate(methods, cfg, a.runs, a.max_steps, a.seed, bank, names)
    files = "results.json, results.md, sr_set.png, trajectories.png"
    if physics is not None:
        res["sim2sim"] = []
        for m in methods:
            variants, tr, info = sim2sim.evaluate_mjx(m, cfg, bank, *physics, runs=a.runs,
                                                      max_steps=a.max_steps, seed=a.seed)
            res["methods"].update(variants)
            trajs.update(tr)
            res["sim2sim"].append(info)
        files += ", sim2sim.png"
    out = write_outputs(res, trajs, bank, cfg, a.out or time.strftime("eval-%Y%m%d-%H%M%S"))
    print(markdown(res))
    if physics is not None:
        print(sim2sim.side_by_side(res))
    print(f"written: {out}/{files}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
