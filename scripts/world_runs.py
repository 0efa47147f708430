"""Where a policy's runs on one test world go (issue 24, docs/LEVEL3.md section 34): per run its
outcome, steps, end point and, for each band of the arena BAND m wide in x (T6's four corridors,
T4's three), the first step it entered the band and the lowest and highest y it reached there.
The runs and keys are evaluate's (`python -m ctsac_jax.evaluate POLICY --runs R` scores the
same runs), mean actions, 1,000 steps.

    python scripts/world_runs.py POLICY [POLICY ...] [--world 6] [--runs 10] [--band 5]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def bands(traj: np.ndarray, width: float, arena: float):
    """Per band [k w, (k + 1) w) of x: (first step in it, min y, max y), or None if never in."""
    out = []
    for k in range(int(np.ceil(arena / width))):
        inside = np.nonzero((traj[:, 0] >= k * width) & (traj[:, 0] < (k + 1) * width))[0]
        out.append(None if len(inside) == 0 else
                   (int(inside[0]), float(traj[inside, 1].min()), float(traj[inside, 1].max())))
    return out


def outcome(out: dict, i: int) -> str:
    return ("success" if out["success"][i] > 0 else "collision" if out["collision"][i] > 0
            else "time-out")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--world", type=int, default=6, help="test world, 1-6")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--band", type=float, default=5.0, help="band width in x (m)")
    a = ap.parse_args(argv)
    if not 1 <= a.world <= 6:
        sys.exit(f"world_runs: --world must be 1-6, not {a.world}")
    if a.runs < 1 or a.band <= 0:
        sys.exit("world_runs: --runs must be >= 1 and --band > 0")
    from ctsac_jax.policy_io import PolicyLoadError
    from ctsac_jax.rollout import PolicyMethod, run_keys
    from envs.nav_env import NavEnv
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

    for path in a.policies:
        try:
            m = PolicyMethod(path)
        except PolicyLoadError as e:
            sys.exit(f"world_runs: {e}")
        cfg = m.cfg.env
        bank = build_test_bank(cfg)
        env = NavEnv(cfg, bank, episode_steps=cfg.eval_max_steps)
        w = a.world - 1
        out, trajs = m.run(env, bank, w, run_keys(0, bank, w, a.runs), cfg.eval_max_steps)
        n = int(np.ceil(cfg.arena_size / a.band))
        print(f"\n{path} (step {m.step}) on {TEST_WORLD_NAMES[w]}, {a.runs} runs")
        head = " | ".join(f"x {k * a.band:g}-{(k + 1) * a.band:g} m: first step, y min-max"
                          for k in range(n))
        print(f"| run | outcome | steps | end (x, y) | {head} |\n|" + "---|" * (4 + n))
        for i, tr in enumerate(trajs):
            cells = [("-" if b is None else f"{b[0]}, {b[1]:.1f}-{b[2]:.1f}")
                     for b in bands(tr, a.band, cfg.arena_size)]
            print(f"| {i} | {outcome(out, i)} | {len(tr) - 1} | ({tr[-1, 0]:.1f}, {tr[-1, 1]:.1f}) "
                  f"| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
