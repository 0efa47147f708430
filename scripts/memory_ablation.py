"""Whether a policy trained with env.obs_progress_memory (or env.obs_visit_memory) acts on it
(issue 24, docs/LEVEL3.md sections 20-21): its SR, collision and time-out shares on each test
world with the memory as the environment computes it, and with its values held at zero (the
progress memory: what a robot that never left its best point reads; the visit memory: what one
that has stored no position reads), on the same runs and keys as the evaluation.

    python scripts/memory_ablation.py POLICY_DIR [--hold progress|visit] [--runs 20]
        [--worlds 1 2 3 4 5 6] [--json F] [--validation]

--validation scores on the run's validation bank instead (training's Validation: its worlds of
levels 4-6 and the test worlds, --runs runs each, its keys), where choosing between the two
is not choosing on the test worlds.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


MEMORIES = {"progress": ("obs_progress_memory", "progress_memory"),
            "visit": ("obs_visit_memory", "visit_memory")}


@contextlib.contextmanager
def memory_at_zero(which: str = "progress"):
    """Inside, NavEnv observes zeros for that memory's values; environments built or traced
    inside only (the observation is traced into the jitted rollout)."""
    import jax.numpy as jnp

    from envs import nav_env

    name = MEMORIES[which][1]
    real = getattr(nav_env, name)
    setattr(nav_env, name, lambda *a: jnp.zeros_like(real(*a)))
    try:
        yield
    finally:
        setattr(nav_env, name, real)


def outcomes(m, cfg, worlds, runs):
    from ctsac_jax.rollout import outcome_shares
    from envs.nav_env import NavEnv
    from envs.test_worlds import build_test_bank

    bank = build_test_bank(cfg)
    env = NavEnv(cfg, bank, episode_steps=cfg.eval_max_steps)  # a new env: a new trace
    return outcome_shares(env, bank, [w - 1 for w in worlds], m.agent, m.params,
                          m.cfg.agent.history, runs, cfg.eval_max_steps)


def validation_outcomes(m, runs):
    """Validation's record fields (val/..., test/...) of the policy, --runs runs a world."""
    import dataclasses

    from ctsac_jax import validation as V

    cfg = dataclasses.replace(m.cfg, train=dataclasses.replace(m.cfg.train, val_episodes=runs))
    val = V.Validation(cfg, m.agent, m.path, primary=False)  # a new env: a new trace
    return V.outcomes(val.rollout(m.params), val.world, val.n_val, val.test_names)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy_dir")
    ap.add_argument("--hold", choices=sorted(MEMORIES), default="progress")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--worlds", type=int, nargs="*", default=[1, 2, 3, 4, 5, 6])
    ap.add_argument("--json", default=None)
    ap.add_argument("--validation", action="store_true")
    a = ap.parse_args(argv)
    if a.runs < 1 or not a.worlds or not all(1 <= w <= 6 for w in a.worlds):
        ap.error("--runs must be >= 1, --worlds among 1-6")
    from ctsac_jax.rollout import PolicyMethod

    m = PolicyMethod(a.policy_dir)
    flag = MEMORIES[a.hold][0]
    if not getattr(m.cfg.env, flag):
        ap.error(f"{a.policy_dir}: trained without env.{flag}: nothing to hold")
    if a.validation:
        res = {"as computed": validation_outcomes(m, a.runs)}
        with memory_at_zero(a.hold):
            res["held at zero"] = validation_outcomes(m, a.runs)
        for name, r in res.items():
            print(f"{name:>12s}  " + "  ".join(f"{k} {v:.3f}" for k, v in r.items()))
        if a.json:
            with open(a.json, "w") as f:
                json.dump(dict(policy=a.policy_dir, held=a.hold, runs=a.runs, bank="validation",
                               **res), f, indent=1)
        return 0
    res = {"as computed": outcomes(m, m.cfg.env, a.worlds, a.runs)}
    with memory_at_zero(a.hold):
        res["held at zero"] = outcomes(m, m.cfg.env, a.worlds, a.runs)
    for name, rows in res.items():
        print(f"{name:>12s}  " + "  ".join(
            f"T{w} {r['success']:.2f} ({r['collision']:.2f}/{r['timeout']:.2f})"
            for w, r in zip(a.worlds, rows))
            + f"  mean {np.mean([r['success'] for r in rows]):.2f}")
    print("(SR, then collision / time-out shares in brackets)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(dict(policy=a.policy_dir, held=a.hold, runs=a.runs, worlds=a.worlds,
                           **res), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
