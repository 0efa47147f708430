"""How knife-edge a policy's test-world outcomes are in its weights (issue 24, docs/LEVEL3.md
section 19): the policy's SR on each test world with every actor weight moved by Gaussian
noise of `--scale` times that array's own standard deviation, for K independent draws (the
same runs and keys as the evaluation; draw 0 is the policy itself).

    python scripts/weight_noise.py POLICY_DIR [--scale 0.001] [--draws 8] [--runs 10]
        [--worlds 1 2 3 4 5 6] [--json F]
    python scripts/weight_noise.py POLICY_DIR --diff OTHER_POLICY_DIR

--diff prints how far apart two policies' actor weights are in the same unit: per array, the
root mean square of the difference over the first policy's standard deviation (median, min,
max over the arrays), e.g. for two checkpoints 1,000 updates apart.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def perturb(params, key, scale: float):
    """params with each floating array x moved by scale * std(x) * N(0, 1), elementwise."""
    import jax
    import jax.numpy as jnp

    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    out = [x + scale * jnp.std(x) * jax.random.normal(k, x.shape, x.dtype)
           if jnp.issubdtype(x.dtype, jnp.floating) and x.size > 1 else x
           for x, k in zip(leaves, keys)]
    return jax.tree.unflatten(tree, out)


def relative_diff(a, b):
    """Per floating array of more than one value: rms(a - b) / std(a)."""
    import jax
    import jax.numpy as jnp

    return [float(jnp.sqrt(jnp.mean((x - y) ** 2)) / jnp.std(x))
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))
            if jnp.issubdtype(x.dtype, jnp.floating) and x.size > 1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy_dir")
    ap.add_argument("--scale", type=float, default=1e-3)
    ap.add_argument("--draws", type=int, default=8)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--worlds", type=int, nargs="*", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--json", default=None)
    ap.add_argument("--diff", default=None, metavar="OTHER_POLICY_DIR")
    a = ap.parse_args(argv)
    if not (a.scale >= 0 and a.draws >= 1 and a.runs >= 1
            and all(1 <= w <= 6 for w in a.worlds)):
        ap.error("--scale must be >= 0, --draws and --runs >= 1, --worlds among 1-6")
    import jax

    from ctsac_jax.rollout import PolicyMethod, outcome_shares
    from envs.nav_env import NavEnv
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

    m = PolicyMethod(a.policy_dir)
    if a.diff:
        r = relative_diff(m.params, PolicyMethod(a.diff).params)
        print(f"rms(difference) / std over {len(r)} arrays: median {np.median(r):.4f}, "
              f"min {min(r):.4f}, max {max(r):.4f}")
        return 0
    cfg = m.cfg.env
    bank = build_test_bank(cfg)
    env = NavEnv(cfg, bank, episode_steps=cfg.eval_max_steps)
    rows = []
    for d in range(a.draws + 1):
        p = m.params if d == 0 else perturb(m.params, jax.random.PRNGKey(d), a.scale)
        sr = [r["success"] for r in outcome_shares(env, bank, [w - 1 for w in a.worlds],
                                                   m.agent, p, m.cfg.agent.history, a.runs,
                                                   cfg.eval_max_steps)]
        rows.append(sr)
        print(("policy   " if d == 0 else f"draw {d:3d} ") + "  ".join(
            f"T{w} {x:.2f}" for w, x in zip(a.worlds, sr)), flush=True)
    arr = np.array(rows[1:])
    print("draws: mean " + "  ".join(f"T{w} {x:.2f}" for w, x in zip(a.worlds, arr.mean(0)))
          + " | min-max " + "  ".join(f"T{w} {lo:.1f}-{hi:.1f}" for w, lo, hi in
                                      zip(a.worlds, arr.min(0), arr.max(0))))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(policy=a.policy_dir, scale=a.scale, runs=a.runs,
                           worlds=[TEST_WORLD_NAMES[w - 1] for w in a.worlds],
                           policy_sr=rows[0], draws_sr=rows[1:]), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
