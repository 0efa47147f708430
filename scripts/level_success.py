"""A trained policy on its own training levels: success, collision and time-out rates per level,
with the mean action (as evaluate acts) and with sampled actions (as training acts, what the
curriculum counts), on the run's own world bank under the training episode limits.

    python scripts/level_success.py RUN_DIR [--levels 1 2 3] [--runs 8] [--out FILE.json]
                                    [--plot FILE.png]  (the last level's mean-action runs)

Why: a level the curriculum sees at 0.4 may be a policy that collides only when its sampling
noise is added, or one that cannot pass at all; the two call for different fixes."""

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
    a = ap.parse_args(argv)

    from ctsac_jax import policy_io
    from ctsac_jax.rollout import rollout_policy
    from ctsac_jax.trainer import bank_key
    from envs.nav_env import NavEnv
    from envs.worlds import build_bank

    cfg, agent, params, step = policy_io.load(a.run)
    bank = build_bank(bank_key(cfg), cfg.env)
    rows = []
    for lv in a.levels:
        if not 1 <= lv <= cfg.env.n_levels:
            sys.exit(f"error: --levels takes 1-{cfg.env.n_levels}, got {lv}")
        first, n = int(bank.level_start[lv - 1]), int(bank.level_count[lv - 1])
        world = np.repeat(np.arange(first, first + n), a.runs)
        env = NavEnv(cfg.env, bank, episode_steps=int(cfg.env.max_steps[lv - 1]))
        keys = jax.random.split(jax.random.PRNGKey(lv), len(world))
        for det in (True, False):
            out, trajs = rollout_policy(env, bank, jnp.asarray(world), agent, params, keys,
                                    int(cfg.env.max_steps[lv - 1]), cfg.agent.history,
                                    deterministic=det)
            row = dict(level=lv, actions="mean" if det else "sampled", episodes=len(world),
                       **{k: float(np.mean(out[k] > 0)) for k in ("success", "collision",
                                                                   "timeout")})
            rows.append(row)
            print(f"level {lv}  {row['actions']:>7s} actions  {len(world)} episodes  "
                  f"success {row['success']:.2f}  collision {row['collision']:.2f}  "
                  f"time-out {row['timeout']:.2f}", flush=True)
            if det:
                shown = (lv, first, n, out, trajs)
    if a.plot:
        plot(a.plot, bank, cfg, a.runs, *shown)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(dict(run=a.run, step=step, rows=rows), f, indent=1)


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
