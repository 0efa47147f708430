"""A trained policy on its own training levels: success, collision and time-out rates per level,
with the mean action (as evaluate acts) and with sampled actions (as training acts, what the
curriculum counts), on the run's own world bank under the training episode limits.

    python scripts/level_success.py RUN_DIR [--levels 1 2 3] [--runs 8] [--out FILE.json]
                                    [--plot FILE.png]  (the last level's mean-action runs)
                                    [--episodes FILE.json]  (each mean-action episode's figures)
                                    [--no-dynamic]  (the same worlds without moving discs)
                                    [--expert]  (the privileged demonstrator on them too)

Why: a level the curriculum sees at 0.4 may be a policy that collides only when its sampling
noise is added, or one that cannot pass at all; the two call for different fixes.

--episodes writes, for every mean-action episode of every level, what a failure looked like:
the outcome (a collision's `hit`: "disc" where it ended clear of the static world, else
"static"), the distance covered, the time stopped (steps below 0.1 m/s), the closest
approach to a wall's gap (level 3's walls, found in the occupancy grid), the walls between
start and goal and how many of them it crossed, and the goal distance at the start, at its
closest and at the end; the summary prints the time-outs' medians.

--no-dynamic runs the same worlds, pairs and keys with no moving disc (levels 5-6 have 2-4):
beside a run without it, what the dynamic obstacles cost (the plot never draws them). Each
episode's `disc_gap_at_appearance_m` is the least room between the robot and a disc at the step
that disc appeared (from the episode's own reset): below the robot's radius, a disc appeared
on it. --expert adds a row a level for the privileged demonstrator (envs/expert.py, which
reads the map) from the same starts, keys and discs: what the policy trails it by."""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--runs", type=int, default=8, help="runs per world")
    ap.add_argument("--out", default=None)
    ap.add_argument("--plot", default=None, help="trajectories of the last level, mean actions")
    ap.add_argument("--episodes", default=None, help="each mean-action episode's figures (JSON)")
    ap.add_argument("--no-dynamic", action="store_true", help="no moving discs in any world")
    ap.add_argument("--expert", action="store_true", help="the demonstrator's row beside")
    a = ap.parse_args(argv)

    from ctsac_jax import policy_io
    from ctsac_jax.rollout import rollout_policy
    from ctsac_jax.trainer import bank_key
    from envs.nav_env import NavEnv
    from envs.worlds import build_bank

    cfg, agent, params, step = policy_io.load(a.run)
    bank = build_bank(bank_key(cfg), cfg.env)
    if a.no_dynamic:  # the worlds' layouts and pairs stay; none of their discs becomes active
        bank = bank.replace(n_dynamic=jnp.zeros_like(bank.n_dynamic))
    rows, episodes = [], []
    for lv in a.levels:
        if not 1 <= lv <= cfg.env.n_levels:
            sys.exit(f"error: --levels takes 1-{cfg.env.n_levels}, got {lv}")
        first, n = int(bank.level_start[lv - 1]), int(bank.level_count[lv - 1])
        world = np.repeat(np.arange(first, first + n), a.runs)
        env = NavEnv(cfg.env, bank, episode_steps=int(cfg.env.max_steps[lv - 1]))
        keys = jax.random.split(jax.random.PRNGKey(lv), len(world))
        reset = jax.vmap(lambda k, w: env.reset_with(bank, k, world=w))(
            keys, jnp.asarray(world)).pipeline_state  # as the rollout resets: its discs
        discs = [np.asarray(x) for x in (reset.dyn_pos, reset.dyn_rad, reset.dyn_appear,
                                         reset.dyn_on)]
        for det in (True, False):
            out, trajs = rollout_policy(env, bank, jnp.asarray(world), agent, params, keys,
                                    int(cfg.env.max_steps[lv - 1]), cfg.agent.history,
                                    deterministic=det)
            row = dict(level=lv, actions="mean" if det else "sampled", episodes=len(world),
                       dynamic=not a.no_dynamic,
                       **{k: float(np.mean(out[k] > 0)) for k in ("success", "collision",
                                                                   "timeout")})
            rows.append(row)
            print(f"level {lv}  {row['actions']:>7s} actions  {len(world)} episodes  "
                  f"success {row['success']:.2f}  collision {row['collision']:.2f}  "
                  f"time-out {row['timeout']:.2f}", flush=True)
            if det:
                shown = (lv, first, n, out, trajs)
                eps = [episode_figures(bank, cfg, int(w), out, i, trajs[i], lv,
                                       [d[i] for d in discs])
                       for i, w in enumerate(world)]
                episodes += eps
                print_failures(lv, eps)
        if a.expert:
            ex = expert_outcomes(cfg.env, bank, world, keys, int(cfg.env.max_steps[lv - 1]))
            row = dict(level=lv, actions="demonstrator", episodes=len(world),
                       dynamic=not a.no_dynamic,
                       **{k: float(np.mean(ex[:, j] > 0)) for j, k in enumerate(
                           ("success", "collision", "timeout"))})
            rows.append(row)
            print(f"level {lv}  demonstrator  {len(world)} episodes  success "
                  f"{row['success']:.2f}  collision {row['collision']:.2f}  time-out "
                  f"{row['timeout']:.2f}", flush=True)
    if a.plot:
        plot(a.plot, bank, cfg, a.runs, *shown)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(dict(run=a.run, step=step, rows=rows), f, indent=1)
    if a.episodes:
        with open(a.episodes, "w") as f:
            json.dump(dict(run=a.run, step=step, episodes=episodes), f, indent=1)


def wall_gaps(occ: np.ndarray, cell: float, min_gap: float = 0.4):
    """The interior walls that span the arena (rows or columns mostly occupied, away from the
    border) and their gaps: [(axis, offset m, [(gap centre along the wall m, width m)])]."""
    G = occ.shape[0]
    walls = []
    for axis, lines in ((0, occ), (1, occ.T)):  # axis 0: a wall along x (fixed y)
        full = lines.mean(1) > 0.6
        full[:3], full[-3:] = False, False
        i = 0
        while i < G:
            if not full[i]:
                i += 1
                continue
            j = i
            while j + 1 < G and full[j + 1]:
                j += 1
            free = ~lines[i:j + 1].any(0)
            gaps, k = [], 2
            while k < G - 2:
                if free[k]:
                    m = k
                    while m + 1 < G - 2 and free[m + 1]:
                        m += 1
                    if (m - k + 1) * cell >= min_gap:
                        gaps.append(((k + m + 1) / 2 * cell, (m - k + 1) * cell))
                    k = m + 1
                else:
                    k += 1
            walls.append((axis, (i + j + 1) / 2 * cell, gaps))
            i = j + 1
    return walls


def expert_outcomes(env_cfg, bank, world, keys, steps: int) -> np.ndarray:
    """The privileged demonstrator (envs/expert.py) driving run i in world[i] from
    reset_with(keys[i]) for at most `steps`: (runs, 4) success, collision, time-out, ended."""
    from envs import expert
    from envs.nav_env import NavEnv

    env = NavEnv(env_cfg, bank, episode_steps=steps)

    @jax.jit
    def roll(world, keys):
        st = jax.vmap(lambda k, w: env.reset_with(bank, k, world=w))(keys, world)

        def body(c, _):
            st, out = c
            a = jax.vmap(lambda s: expert.action(env_cfg, bank, s))(st.pipeline_state)
            nx = jax.vmap(lambda s, a: env.step_with(bank, s, a, auto_reset=False))(st, a)
            m = nx.metrics
            new = (nx.done > 0) & (out[:, 3] == 0)
            rec = jnp.stack([m["success"], m["collision"], m["timeout"],
                             jnp.ones_like(m["success"])], -1)
            out = jnp.where(new[:, None], rec, out)
            frozen = out[:, 3] > 0  # an ended run keeps its last state
            st = jax.tree.map(lambda a, b: jnp.where(
                frozen.reshape((-1,) + (1,) * (a.ndim - 1)) & ~new.reshape(
                    (-1,) + (1,) * (a.ndim - 1)), a, b), st, nx)
            return (st, out), None

        (_, out), _ = jax.lax.scan(body, (st, jnp.zeros((len(world), 4))), None, length=steps)
        return out

    return np.asarray(roll(jnp.asarray(world, jnp.int32), keys))


def disc_gap_at_appearance(traj, pos, rad, appear, on):
    """The least room (m) between the robot and a disc at the step that disc appeared, over
    the discs that appeared before the episode ended; None where none did."""
    gaps = [float(np.linalg.norm(traj[appear[j]] - pos[j]) - rad[j])
            for j in range(len(pos)) if on[j] and appear[j] < len(traj)]
    return min(gaps) if gaps else None


def episode_figures(bank, cfg, world, out, i, traj, level, discs=None):
    """One episode's figures (see the module docstring); discs: the episode's (positions,
    radii, appearance steps, active) at its reset."""
    occ = np.asarray(bank.occ[world]).astype(bool)
    goal = np.asarray(bank.pairs[world])  # the run's pair is not returned: match the start
    start = traj[0]
    pair = int(np.argmin(np.linalg.norm(goal[:, :2] - start, axis=1)))
    g = goal[pair, 2:]
    step_len = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    d_goal = np.linalg.norm(traj - g, axis=1)
    walls = wall_gaps(occ, cfg.env.cell_size)
    between = crossed = 0
    approach = None
    for axis, off, gaps in walls:
        coord = traj[:, 1] if axis == 0 else traj[:, 0]
        side_goal = (g[1] if axis == 0 else g[0]) > off
        if (coord[0] > off) != side_goal:
            between += 1
            crossed += int((coord[-1] > off) == side_goal)
            for c, _ in gaps:
                centre = np.array([c, off]) if axis == 0 else np.array([off, c])
                dist = float(np.linalg.norm(traj - centre, axis=1).min())
                approach = dist if approach is None else min(approach, dist)
    outcome = "success" if out["success"][i] > 0 else ("collision" if out["collision"][i] > 0
                                                        else "timeout")
    clear = wall_clearance(occ, cfg.env.cell_size, traj[-1])
    return dict(level=level, world=world, outcome=outcome, steps=int(len(traj) - 1),
                distance_covered_m=float(step_len.sum()),
                time_stopped_s=float((step_len < 0.01).sum() * cfg.env.dt),
                walls_between=between, walls_crossed=crossed,
                closest_to_gap_m=approach, goal_start_m=float(d_goal[0]),
                goal_closest_m=float(d_goal.min()), goal_end_m=float(d_goal[-1]),
                wall_clearance_end_m=clear,
                disc_gap_at_appearance_m=(None if discs is None
                                          else disc_gap_at_appearance(traj, *discs)),
                # the grid's cells overstate a wall by at most one cell: beyond that, a disc
                hit=(None if outcome != "collision" else
                     "disc" if clear > cfg.env.robot_radius + cfg.env.cell_size else "static"))


def wall_clearance(occ: np.ndarray, cell: float, p) -> float:
    """Distance from p to the nearest occupied cell of the grid (walls, boxes, discs: the
    static world): a collision ended above the robot's radius was with a moving disc."""
    iy, ix = np.nonzero(occ)
    dx = np.maximum(np.abs((ix + 0.5) * cell - p[0]) - cell / 2, 0.0)
    dy = np.maximum(np.abs((iy + 0.5) * cell - p[1]) - cell / 2, 0.0)
    return float(np.sqrt(dx ** 2 + dy ** 2).min()) if len(ix) else float("inf")


def print_failures(level, eps):
    for kind in ("timeout", "collision"):
        e = [x for x in eps if x["outcome"] == kind]
        if not e:
            continue
        med = lambda k: float(np.median([x[k] for x in e if x[k] is not None] or [np.nan]))  # noqa
        unc = sum(x["walls_crossed"] < x["walls_between"] for x in e)
        print(f"  level {level} {kind}s ({len(e)}): median distance covered "
              f"{med('distance_covered_m'):.1f} m, stopped {med('time_stopped_s'):.1f} s, closest "
              f"to a gap {med('closest_to_gap_m'):.2f} m, goal {med('goal_start_m'):.1f} -> "
              f"closest {med('goal_closest_m'):.1f} -> end {med('goal_end_m'):.1f} m; "
              f"{unc} of {len(e)} did not cross every wall between start and goal"
              + (f"; {sum(x['hit'] == 'disc' for x in e)} with a moving disc (ended "
                 f"clear of the static world)" if kind == "collision" else ""), flush=True)


def plot(path, bank, cfg, runs, lv, first, n, out, trajs):
    """One panel a world: its walls, each run's path (green: goal, red with x: collision,
    blue: time-out)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ctsac_jax.evaluate import save_trajectory_grid

    cols = min(4, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    S = cfg.env.arena_size
    for w in range(n):
        ax = axes[w // cols, w % cols]
        ax.imshow(np.asarray(bank.occ[first + w]), origin="lower", extent=(0, S, 0, S),
                  cmap="Greys")
        for i in range(runs):
            k = w * runs + i
            t = trajs[k]
            c = "g" if out["success"][k] > 0 else ("r" if out["collision"][k] > 0 else "b")
            ax.plot(t[:, 0], t[:, 1], color=c, lw=0.8)
            if out["collision"][k] > 0:
                ax.plot(t[-1, 0], t[-1, 1], "x", color="r")
        ax.set_xticks([]), ax.set_yticks([])
        sr = out["success"][w * runs:(w + 1) * runs].mean()
        ax.set_title(f"level {lv}, world {w + 1}: success {sr:.2f}", fontsize=9)
    save_trajectory_grid(fig, axes, n, path, dpi=80,
                         title="mean actions; green: goal, red x: collision, blue: time-out")


if __name__ == "__main__":
    main()
