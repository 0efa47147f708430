"""`python -m ctsac_jax.sweep --config CFG --seeds K [section.field=v1,v2,...] [section.field=v]`

Trains several agents side by side in one compiled program: `jax.vmap` over the seeds and over
the settings that change no shape (sweepable: agent.lr, agent.tau, agent.gamma,
agent.reward_scale, agent.alpha0, agent.target_entropy, env.lambda1 ... env.lambda7,
env.lambda_progress). A value list `a,b,c` makes an axis; the agents are every combination of
the axes times the K seeds (train.seed, train.seed + 1, ...). Plain `section.field=value` overrides set the base config.
All agents share the world bank of the base seed, so agent i is the same agent that
`python -m ctsac_jax.train` would train with its settings and that bank (tested).

Writes SWEEP_DIR/agent_NN/{config.json, metrics.jsonl, curves.png, checkpoints/ (policy)},
SWEEP_DIR/sweep.json (the agents, their stage times, final window success, when each passed its
last stage: env steps and seconds from the start, null if it did not) and
SWEEP_DIR/curves.png (every agent's curriculum stage and window success against wall-clock).
The wall-clock in the logs runs from the command's start: compile time included.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import itertools
import json
import os
import sys
import time

from ctsac_jax import config as config_mod
from ctsac_jax.config import Config, ConfigError
from ctsac_jax.stop_request import StopRequest, alive

SWEEPABLE = ("agent.lr", "agent.tau", "agent.gamma", "agent.reward_scale", "agent.alpha0",
             "agent.target_entropy") + tuple(f"env.lambda{i}" for i in range(1, 8)) + (
                 "env.lambda_progress",)


def parse_axes(overrides):
    """Splits overrides into sweep axes {field: [values]} and plain overrides."""
    axes, plain = {}, []
    for ov in overrides:
        lhs, _, value = ov.partition("=")
        if "," in value and lhs in SWEEPABLE:
            axes[lhs] = [v.strip() for v in value.split(",") if v.strip()]
        elif "," in value and "." in lhs and not value.strip().startswith(("(", "[")):
            raise ConfigError(f"{lhs}: only {', '.join(SWEEPABLE)} can take a list of values in "
                              f"one sweep (others change the compiled program: run them apart)")
        else:
            plain.append(ov)
    return axes, plain


def check_out(sweep_dir: str):
    """Refuses a folder that already holds a sweep's checkpoints: the new agents would write into
    the same agent_NN/checkpoints, orbax skips a step below the newest one there, and an
    evaluation of the folder would then load the old sweep's policies (it did on 2026-12-19)."""
    old = sorted(glob.glob(os.path.join(sweep_dir, "agent_*", "checkpoints", "*")))
    if old:
        raise ConfigError(f"--out {sweep_dir}: already holds a sweep's checkpoints "
                          f"({os.path.relpath(old[0], sweep_dir)}, {len(old)} in all); their "
                          f"policies would be mixed with this sweep's: give a new folder or "
                          f"remove it")


def agent_configs(base: Config, axes: dict, seeds: int):
    """[(label, config)], one per combination of the axes and seed."""
    names = list(axes)
    out = []
    for combo in itertools.product(*(axes[n] for n in names)):
        cfg = config_mod.apply_overrides(base, [f"{n}={v}" for n, v in zip(names, combo)])
        for s in range(seeds):
            c = cfg.replace(train=dataclasses.replace(cfg.train, seed=base.train.seed + s))
            label = " ".join(f"{n.split('.')[1]}={v}" for n, v in zip(names, combo))
            out.append(((label + " " if label else "") + f"seed={c.train.seed}",
                        config_mod.validate(c)))
    return out


class Sweep:
    """The vmapped trainer of several agents (shared bank, shapes of the base config)."""

    def __init__(self, base: Config, cfgs, bank=None):
        import jax
        import jax.numpy as jnp

        from ctsac_jax.trainer import Trainer, hyper

        self.trainer = Trainer(base, bank)
        self.cfgs = cfgs
        self.hp = jax.tree.map(lambda *x: jnp.stack(x), *[hyper(c) for c in cfgs])
        self.keys = jnp.stack([jax.random.PRNGKey(c.train.seed) for c in cfgs])
        tr = self.trainer
        self.init = jax.jit(jax.vmap(lambda k, b, h: tr.init(k, b, h), in_axes=(0, None, 0)))
        self.chunk = jax.jit(jax.vmap(tr.chunk, in_axes=(0, None)), donate_argnums=(0,))

    def start(self):
        return self.init(self.keys, self.trainer.bank, self.hp)


def _plot(sweep_dir, labels, recs, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(16, 4.6))
    for i, (label, rr) in enumerate(zip(labels, recs)):
        t = [r["wall_s"] for r in rr]
        c = f"C{i % 10}"
        ax[0].step(t, [r["stage"] for r in rr], where="post", color=c, label=label)
        ax[1].plot(t, [r["window_success_rate"] for r in rr], color=c)
        ax[2].plot(t, [r.get("level1/success", float("nan")) for r in rr], color=c)
    ax[0].set_ylabel("curriculum stage"), ax[0].set_yticks(range(1, 7))
    ax[1].set_ylabel("window success rate (curriculum)"), ax[1].set_ylim(-0.02, 1.02)
    ax[2].set_ylabel("level-1 success (episodes ending in the chunk)"), ax[2].set_ylim(-0.02, 1.02)
    for a in ax:
        a.set_xlabel("wall-clock from the command's start, s (compile included)")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=7)
    fig.suptitle(os.path.basename(os.path.normpath(sweep_dir)))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def at_finish(rec):
    """Where a chunk record lies (env steps, wall seconds), None for none."""
    return None if rec is None else dict(env_steps=rec["env_steps"], wall_s=round(rec["wall_s"], 1))


def run(base: Config, cfgs, sweep_dir: str, minutes: float = 0.0, quiet: bool = False,
        t_start: float | None = None):
    """Trains all agents until train.total_env_steps, the time budget or every agent finished
    the curriculum; returns the sweep summary (also sweep.json)."""
    import jax
    import numpy as np

    from ctsac_jax.checkpoint import Checkpointer
    from ctsac_jax.runlog import ChunkBook, NonFinite, first_finished, plot_curves

    t_start = time.time() if t_start is None else t_start
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    labels = [label for label, _ in cfgs]
    cfgs = [c for _, c in cfgs]
    os.makedirs(sweep_dir, exist_ok=True)
    dirs = [os.path.join(sweep_dir, f"agent_{i:02d}") for i in range(len(cfgs))]
    for d, c in zip(dirs, cfgs):
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "config.json"), "w") as f:
            json.dump(config_mod.to_dict(c), f, indent=1)
    say(f"sweep folder: {sweep_dir}\n{len(cfgs)} agents on {jax.devices()[0].device_kind}: "
        + "; ".join(labels))
    sw = Sweep(base, cfgs)
    say(f"world bank: {sw.trainer.bank.n_worlds} worlds, {time.time() - t_start:.1f} s")
    ts = sw.start()
    compiled = sw.chunk.lower(ts, sw.trainer.bank).compile()
    say(f"compiled the vmapped chunk: {time.time() - t_start:.1f} s after the start")
    tr = sw.trainer
    per_chunk = tr.steps_per_chunk()
    recs = [[] for _ in cfgs]
    stage_times = [[] for _ in cfgs]
    stage0, steps0 = (np.asarray(jax.device_get(x)) for x in (ts.cur.stage, ts.env_steps))
    books = [ChunkBook(tr.loss_keys, tr.N, stage_times[i], stage0[i], steps0[i], clock="wall_s")
             for i in range(len(cfgs))]
    files = [open(os.path.join(d, "metrics.jsonl"), "w") for d in dirs]
    status = "budget"
    # a signal read between chunks (ctsac_jax/stop_request.py)
    stop = StopRequest(quiet=quiet).__enter__()
    try:
        while True:
            ts, st = compiled(ts, tr.bank)
            st = jax.device_get(st)
            wall = time.time() - t_start
            steps = np.asarray(jax.device_get(ts.env_steps))
            upd = np.asarray(jax.device_get(ts.updates))
            chunk, bad = [], []
            for i, book in enumerate(books):  # every agent checked before any is logged
                try:
                    chunk.append(book.record({k: v[i] for k, v in st.items()}, int(steps[i]),
                                             int(upd[i]), wall))
                except NonFinite as e:
                    bad.append((i, e))
            if bad:
                i, e = bad[0]
                others = f" (and {len(bad) - 1} other agents)" if len(bad) > 1 else ""
                for f in files:
                    f.close()
                raise SystemExit(f"error: {e} in {os.path.basename(dirs[i])} ({labels[i]})"
                                 f"{others}; sweep stopped, this chunk not logged, no policy "
                                 f"written")
            for i, rec in enumerate(chunk):
                rec["wall_s"] = round(wall, 2)
                books[i].stage_change(rec, wall)
                recs[i].append(rec)
                files[i].write(json.dumps(rec) + "\n")
                files[i].flush()
            finished = np.asarray(st["finished"]) > 0
            say(f"{wall:7.1f} s  {int(steps[0]):>12,} steps/agent  stages "
                + " ".join(str(r[-1]["stage"]) + ("*" if f else "")
                           for r, f in zip(recs, finished))
                + "  window SR " + " ".join(f"{r[-1]['window_success_rate']:.2f}" for r in recs)
                + ("  (* all stages passed)" if finished.any() else ""))
            if stop:
                status = "interrupted"
                break
            if finished.all():
                status = "curriculum complete"
                break
            if int(steps[0]) + per_chunk > base.train.total_env_steps:
                break
            if minutes and wall / 60 >= minutes:
                status = "time budget"
                break
    except KeyboardInterrupt:
        status = "interrupted"
    finally:
        stop.__exit__(None, None, None)
    for f in files:
        f.close()
    if not alive(ts):  # the second signal landed after a chunk took the state, before its result
        raise SystemExit("interrupted twice: stopped at once, the chunk in flight lost; no "
                         "policy written (metrics.jsonl holds the logged chunks)")
    actors = jax.device_get(tr.agent.eval_params(ts.agent))  # the averaged actor if on
    finished = np.asarray(jax.device_get(ts.cur.finished))
    out = []
    for i, d in enumerate(dirs):
        ck = Checkpointer(d)
        ck.save(int(steps[i]), None, {}, policy=dict(actor=jax.tree.map(lambda x: x[i], actors)))
        ck.close()
        plot_curves(d)
        out.append(dict(agent=os.path.basename(d), label=labels[i], stage_times=stage_times[i],
                        final_stage=recs[i][-1]["stage"], curriculum_finished=bool(finished[i]),
                        # an agent that passed its last stage trained on beside the others
                        curriculum_finished_at=at_finish(first_finished(recs[i])),
                        window_success_rate=recs[i][-1]["window_success_rate"],
                        env_steps=int(steps[i]), updates=int(upd[i])))
    summary = dict(status=status, device=jax.devices()[0].device_kind,
                   wall_clock_s=round(time.time() - t_start, 1), agents=out)
    with open(os.path.join(sweep_dir, "sweep.json"), "w") as f:
        json.dump(summary, f, indent=1)
    png = _plot(sweep_dir, labels, recs, os.path.join(sweep_dir, "curves.png"))
    say(f"{status} after {summary['wall_clock_s']:.0f} s; curves: {png}")
    return summary


def parse(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ctsac_jax.sweep", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="default")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--minutes", type=float, default=None,
                    help="wall-clock budget (default: the config's train.max_minutes)")
    ap.add_argument("--out", default=None, help="sweep folder (default runs/sweep-NAME-TIME)")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("overrides", nargs="*")
    # intermixed: `--seeds 3 agent.n_step=3` as well as `agent.n_step=3 --seeds 3` (the first
    # was refused on the one GPU lent on 2026-12-19)
    return ap.parse_intermixed_args(argv)


def main(argv=None):
    t_start = time.time()
    a = parse(argv)
    from ctsac_jax import xla_cache

    xla_cache.enable()  # before the first compile
    try:
        if a.seeds < 1:
            raise ConfigError(f"--seeds: must be >= 1, got {a.seeds}")
        axes, plain = parse_axes(a.overrides)
        base = config_mod.validate(config_mod.apply_overrides(config_mod.load(a.config), plain))
        cfgs = agent_configs(base, axes, a.seeds)
        out = a.out or os.path.join(base.train.run_dir,
                                    f"sweep-{base.name}-{time.strftime('%Y%m%d-%H%M%S')}")
        check_out(out)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    minutes = base.train.max_minutes if a.minutes is None else a.minutes
    run(base, cfgs, out, minutes=minutes, quiet=a.quiet, t_start=t_start)
    return 0


if __name__ == "__main__":
    sys.exit(main())
