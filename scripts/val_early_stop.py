"""What stopping the validation rollout early saves (issue 26, item 4): one validation pass
(train.val_worlds worlds of levels 4-6 and the six test worlds, train.val_episodes runs each)
timed with the loop that stops once every run has ended (what validation uses) and with the
fixed-length scan (every run to the step cap), for an untrained actor and, if given, a trained
policy. Both loops give the same outcomes (checked here too); the figure is the wall-clock.

    python scripts/val_early_stop.py [POLICY ...] [--reps 3] [--set SECTION.FIELD=VALUE ...]

POLICY: a run or policy folder (RUN, RUN/best); its config is used, with validation turned on
(train.val_every=200) when the run had it off. Without one: the CPU default, untrained.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np


def measure(cfg, agent, actor, reps: int, label: str) -> dict:
    from ctsac_jax.rollout import compiled_rollout
    from ctsac_jax.validation import Validation

    if cfg.train.val_every == 0:
        cfg = cfg.replace(train=dataclasses.replace(cfg.train, val_every=200))
    v = Validation(cfg, agent, "/tmp/val_early_stop_unused", primary=False)
    args = (v.bank, jnp.asarray(v.world), actor, v.keys)
    row = dict(policy=label, runs=int(len(v.world)), max_steps=int(v.max_steps))
    outs = {}
    for name, traj in (("early_stop", False), ("full_scan", True)):
        f = compiled_rollout(v.env, agent, v.max_steps, cfg.agent.history, True, traj)
        t = time.perf_counter()
        c = f.lower(*args).compile()
        row[f"{name}_compile_s"] = round(time.perf_counter() - t, 2)
        secs = []
        for _ in range(reps):
            t = time.perf_counter()
            out = jax.block_until_ready(c(*args)[0])
            secs.append(time.perf_counter() - t)
        row[f"{name}_s"] = round(float(np.median(secs)), 3)
        outs[name] = {k: np.asarray(x) for k, x in out.items()}
    steps = outs["early_stop"]["steps"]
    row["last_run_ended_at_step"] = int(np.where(steps > 0, steps, v.max_steps).max())
    row["same_outcomes"] = all(np.array_equal(outs["early_stop"][k], outs["full_scan"][k])
                               for k in outs["early_stop"])
    row["saving"] = round(1 - row["early_stop_s"] / row["full_scan_s"], 3)
    row["success"] = round(float((outs["early_stop"]["success"] > 0).mean()), 3)
    return row


def main(argv=None):
    from ctsac_jax import config as config_mod
    from ctsac_jax import policy_io
    from ctsac_jax.trainer import make_agent

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policies", nargs="*")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--out", default=None, help="write the rows as JSON here")
    a = ap.parse_args(argv)
    rows = []
    cfg = config_mod.validate(config_mod.apply_overrides(config_mod.load("default"), a.set))
    agent = make_agent(cfg, cfg.env.obs_size)
    actor = agent.policy_params(agent.init(jax.random.PRNGKey(0)))
    rows.append(measure(cfg, agent, actor, a.reps, "untrained (default config)"))
    print(json.dumps(rows[-1]), flush=True)
    for p in a.policies:
        pcfg, pagent, pactor, step = policy_io.load(p)
        rows.append(measure(pcfg, pagent, pactor, a.reps, f"{p} (step {step})"))
        print(json.dumps(rows[-1]), flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
