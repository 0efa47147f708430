"""`python -m ctsac_jax.train [--config configs/NAME.py] [section.field=value ...]`

With no arguments it trains the default configuration, which sizes itself to the backend
(configs/default.py: a small CPU run that learns level 1 in minutes, or compact CTSAC on
thousands of robots on a GPU). A run folder under train.run_dir holds config.json,
metrics.jsonl, TensorBoard events, curves.png, summary.json and orbax checkpoints, and with
train.val_every > 0 best/, the policy best on the validation worlds (ctsac_jax/validation.py),
with train.snapshot_every > 0 snapshots/cNNNNNN, the policy every that many chunks;
`--resume RUN_DIR` continues a run exactly where its last checkpoint left it. Compiled programs
are kept in XLA's persistent cache (ctsac_jax/xla_cache.py: ~/.cache/ctsac_jax/xla, or
CTSAC_XLA_CACHE=DIR, CTSAC_XLA_CACHE=off), so a later start loads them instead of compiling.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

from ctsac_jax import config as config_mod, host_info, parallel, xla_cache
from ctsac_jax.checkpoint import CheckpointError, Checkpointer
from ctsac_jax.config import Config, ConfigError
from ctsac_jax.runlog import (ChunkBook, NonFinite, RunLog, plot_curves, read_metrics,
                             truncate_events)
from ctsac_jax.stop_request import StopRequest, alive


def truncate_metrics(path: str, chunks: int):
    """Keeps the first `chunks` records of metrics.jsonl: a run killed after the checkpoint it
    resumes from logged chunks that the resumed run logs again. Replaced whole, so a kill
    here loses nothing."""
    if not os.path.isfile(path):
        return
    with open(path) as f:
        lines = [x for x in f.readlines() if x.endswith("\n")]
    if len(lines) == chunks:
        return
    with open(path + ".tmp", "w") as f:
        f.writelines(lines[:chunks])
    os.replace(path + ".tmp", path)


def _new_run_dir(cfg: Config) -> str:
    now, hosts = time.time(), jax.process_count()
    if hosts > 1:  # every host must name the same folder: host 0's clock
        from jax.experimental import multihost_utils

        now = float(multihost_utils.broadcast_one_to_all(np.float64(now)))
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    d = os.path.join(cfg.train.run_dir, f"{cfg.name}-{stamp}")
    if hosts > 1:  # the other hosts create it too; a taken name cannot be agreed on here
        os.makedirs(d, exist_ok=True)
        return d
    n = 1
    while os.path.exists(d):
        n += 1
        d = os.path.join(cfg.train.run_dir, f"{cfg.name}-{stamp}-{n}")
    os.makedirs(d)
    return d


def run(cfg: Config, run_dir: str | None = None, resume: bool = False, quiet: bool = False):
    """Trains; returns the summary dict (also written to RUN_DIR/summary.json)."""
    from ctsac_jax.trainer import Trainer, bank_key
    from envs.worlds import build_bank

    config_mod.validate(cfg)
    t_start = time.time()
    if run_dir is None:
        run_dir = _new_run_dir(cfg)
    os.makedirs(run_dir, exist_ok=True)
    # Several hosts: host 0 writes the run's files; the others log to their own subfolder.
    primary = jax.process_index() == 0
    averaged = cfg.agent.actor_avg > 0  # validate, save and evaluate the averaged actor
    log_dir = run_dir if primary else os.path.join(run_dir, f"process{jax.process_index()}")
    os.makedirs(log_dir, exist_ok=True)
    quiet = quiet or not primary
    if primary:
        with open(os.path.join(run_dir, "config.json"), "w") as f:
            json.dump(config_mod.to_dict(cfg), f, indent=1)
    say = print if not quiet else (lambda *a, **k: None)
    say(f"run folder: {run_dir}")
    say(f"backend: {jax.default_backend()} ({jax.devices()[0].device_kind}); "
        f"{cfg.train.num_envs} robots, {cfg.agent.network} embed {cfg.agent.embed}, "
        f"curriculum {cfg.curriculum.mode}")
    note = config_mod.stop_note(cfg)
    if note:
        say(note)
    if resume:  # refused before the bank is built or loaded (closed: run's own one comes later)
        probe = Checkpointer(run_dir)
        ok = probe.resumable()
        probe.close()
        if not ok:
            raise SystemExit(f"error: --resume {run_dir}: no checkpoint there holds a training "
                             f"state with its progress (a policy-only folder evaluates and "
                             f"exports, it does not resume)")
    t = time.time()
    n_dev = config_mod.device_count(cfg)
    mesh = parallel.make_mesh(n_dev) if n_dev > 1 else None  # one device: the plain program
    from ctsac_jax.bank_store import load_or_build

    bank, how = load_or_build(bank_key(cfg), cfg.env)  # the next start loads it from disk
    trainer = Trainer(cfg, bank=bank, mesh=mesh)
    say(f"world bank: {trainer.bank.n_worlds} worlds in {time.time() - t:.1f} s ({how})")
    val = None
    if cfg.train.val_every:
        from ctsac_jax.validation import Validation, check_disjoint

        val = Validation(cfg, trainer.agent, run_dir, primary)
        check_disjoint(val.hashes, trainer.bank, "the training bank")
        say(val.describe())
    if mesh is not None:
        say(f"data parallel: {cfg.train.num_envs // n_dev} robots and batch "
            f"{cfg.agent.batch_size // n_dev} on each of {n_dev} devices "
            f"({jax.process_count()} host{'s' if jax.process_count() > 1 else ''})")
    ckpt = Checkpointer(run_dir)
    ts = trainer.init(jax.random.PRNGKey(cfg.train.seed))
    progress = dict(chunks=0, elapsed_s=0.0, stage_times=[], refresh=0)
    if resume:
        try:  # placed as this trainer places its state, whatever devices wrote it
            ts, progress, step = ckpt.restore(ts, sharding=trainer.state_sharding())
        except (FileNotFoundError, CheckpointError) as e:
            ckpt.close()
            raise SystemExit(f"error: --resume {run_dir}: {e}") from None
        truncate_metrics(os.path.join(log_dir, "metrics.jsonl"), progress["chunks"])
        truncate_events(os.path.join(log_dir, "tb"), int(ts.env_steps))
        if progress.get("refresh", 0):
            trainer.bank = trainer.place(build_bank(bank_key(cfg, progress["refresh"]), cfg.env))
            if val:
                check_disjoint(val.hashes, trainer.bank, "the refreshed training bank")
        if val:
            val.resume(ckpt, step, progress.get("best"), trainer.agent.eval_params(ts.agent))
        say(f"resumed from checkpoint {step} at {int(ts.env_steps):,} env steps")
    chunk = trainer.jit_chunk()
    t = time.time()
    compiled = chunk.lower(ts, trainer.bank).compile()
    compile_s = time.time() - t
    say(f"compiled the training chunk in {compile_s:.1f} s")
    if val:
        t = time.time()
        val.compile(trainer.agent.eval_params(ts.agent))
        say(f"compiled the validation rollout in {time.time() - t:.1f} s")
    log = RunLog(log_dir, cfg.train.total_env_steps, int(ts.env_steps), quiet=quiet,
                 max_minutes=cfg.train.max_minutes, t0=t_start)
    stage_times = progress["stage_times"]
    book = ChunkBook(trainer.loss_keys, trainer.N, stage_times, int(ts.cur.stage),
                     int(ts.env_steps))
    if jax.process_count() > 1:  # every host compiled: the first chunk's collectives meet in time
        t = time.time()
        parallel.sync("compiled")
        say(f"hosts met after compiling (waited {time.time() - t:.1f} s here)")
    elapsed0 = progress["elapsed_s"]
    t_loop = time.time()
    status, last_good = "budget", progress["chunks"]

    def save(ts_, chunks):
        prog = dict(chunks=chunks, elapsed_s=elapsed0 + time.time() - t_loop,
                    stage_times=stage_times, refresh=progress["refresh"])
        best = None
        if val and val.best is not None:
            prog["best"] = val.best
            best = None if val.best_actor is None else dict(actor=val.best_actor)
        ckpt.save(chunks, ts_, prog, policy=dict(actor=trainer.agent.eval_params(ts_.agent)),
                  best=best)

    def snapshot(ts_, chunks):  # train.snapshot_every: the policy alone, as the end's live/
        from ctsac_jax import policy_io

        policy_io.save(os.path.join(run_dir, "snapshots", f"c{chunks:06d}"), cfg,
                       jax.device_get(parallel.local(trainer.agent.eval_params(ts_.agent))),
                       chunks)

    # SIGTERM or Ctrl-C: the loop stops after the chunk in flight, the last state is
    # checkpointed and the summary written; a second one stops at once
    stop = StopRequest(quiet=quiet).__enter__()
    try:
        while True:
            t_chunk = time.time()
            ts, st = compiled(ts, trainer.bank)
            st = jax.device_get(st)
            dt = time.time() - t_chunk
            progress["chunks"] += 1
            elapsed = elapsed0 + time.time() - t_loop
            rec = book.record(st, int(ts.env_steps), int(ts.updates), elapsed)
            if val and progress["chunks"] % cfg.train.val_every == 0:
                try:
                    rec.update(val(trainer.agent.eval_params(ts.agent), progress["chunks"],
                                   rec["env_steps"]))
                    if averaged:  # the live actor too, recorded beside it (never the best)
                        rec.update(val.record(trainer.agent.policy_params(ts.agent), "live/"))
                    if not quiet:
                        log.message(val.line(rec, progress["chunks"]))
                except KeyboardInterrupt:  # the chunk is still logged and checkpointed
                    status = "interrupted"
            log.write(rec, trainer.steps_per_chunk() / dt)
            prev_stage = book.stage_change(rec, elapsed)
            if prev_stage is not None:
                log.message(f"stage {prev_stage} -> {rec['stage']} at {rec['env_steps']:,} env "
                            f"steps, {elapsed / 60:.1f} min")
            if progress["chunks"] % cfg.train.checkpoint_every == 0:
                save(ts, progress["chunks"])
                last_good = progress["chunks"]
            if cfg.train.snapshot_every and progress["chunks"] % cfg.train.snapshot_every == 0:
                snapshot(ts, progress["chunks"])
            if stop or status == "interrupted":
                status = "interrupted"
                break
            if st["finished"] > 0:
                status = "curriculum complete"
                break
            if rec["env_steps"] >= cfg.train.total_env_steps:
                break
            if cfg.train.max_minutes and (time.time() - t_start) / 60 >= cfg.train.max_minutes:
                status = "time budget"
                break
            r = cfg.train.bank_refresh_chunks
            if r and progress["chunks"] % r == 0:
                progress["refresh"] += 1
                trainer.bank = trainer.place(build_bank(bank_key(cfg, progress["refresh"]),
                                                        cfg.env))
                if val:
                    check_disjoint(val.hashes, trainer.bank, "the refreshed training bank")
    except NonFinite as e:
        log.close()
        where = (f"the last good checkpoint is {ckpt.latest()} in {ckpt.dir}"
                 if ckpt.latest() is not None else "no checkpoint was written")
        ckpt.close()
        raise SystemExit(f"error: {e}; training stopped, this chunk not saved; {where}")
    except KeyboardInterrupt:
        status = "interrupted"
    finally:
        stop.__exit__(None, None, None)
    log.close()
    if not alive(ts):  # the second signal landed after a chunk took the state, before its result
        where = (f"the last checkpoint is {ckpt.latest()} in {ckpt.dir}"
                 if ckpt.latest() is not None else "no checkpoint was written")
        ckpt.close()
        raise SystemExit(f"interrupted twice: stopped at once, the chunk in flight lost; {where}")
    if last_good != progress["chunks"]:
        save(ts, progress["chunks"])
    ckpt.close()
    live_dir = None
    if averaged:  # the checkpoints' policy is the averaged actor; the live one beside it
        from ctsac_jax import policy_io

        live_dir = os.path.join(run_dir, "live")
        policy_io.save(live_dir, cfg, jax.device_get(parallel.local(
            trainer.agent.policy_params(ts.agent))), progress["chunks"])
        if primary:  # PolicyMethod names it "(live actor)" by this file
            with open(os.path.join(live_dir, "live.json"), "w") as f:
                json.dump(dict(chunk=progress["chunks"], env_steps=int(ts.env_steps)), f)
    wall = time.time() - t_start
    recs = read_metrics(log_dir)
    lvl1 = [r["level1/success"] for r in recs if "level1/success" in r]
    summary = dict(
        status=status, run_dir=run_dir, backend=jax.default_backend(),
        device=jax.devices()[0].device_kind, env_steps=int(ts.env_steps),
        updates=int(ts.updates), final_stage=int(ts.cur.stage),
        curriculum_finished=bool(ts.cur.finished), window_success_rate=rec["window_success_rate"],
        wall_clock_s=round(wall, 1), compile_s=round(compile_s, 1),
        train_loop_s=round(elapsed0 + time.time() - t_loop, 1),
        env_steps_per_s=round(int(ts.env_steps) / max(time.time() - t_loop + elapsed0, 1e-9)),
        stage_times=stage_times,
        level1_success_first_last=[lvl1[0], lvl1[-1]] if lvl1 else None,
        best_on_validation=val.summary() if val else None,
        host=host_info.describe())  # runs match bit for bit only on one host key
    with open(os.path.join(log_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    png = plot_curves(log_dir)
    say(f"{status}: {summary['env_steps']:,} env steps, {summary['updates']:,} updates, stage "
        f"{summary['final_stage']}, window success {summary['window_success_rate']:.2f}, "
        f"{wall / 60:.1f} min")
    say(f"curves: {png}\nsummary: {os.path.join(run_dir, 'summary.json')}\n"
        f"checkpoints: {ckpt.dir}")
    if val and val.best is not None:
        say(f"best on validation: chunk {val.best['chunk']}, val SR "
            f"{val.best['val/success']:.2f}: {val.dir}")
    if cfg.train.eval_episodes and primary:
        from ctsac_jax.evaluate import evaluate_run

        # with validation on, the run recommends RUN/best: both are scored, labelled
        best_dir = val.dir if val and val.best is not None else None
        res = evaluate_run(run_dir, runs=cfg.train.eval_episodes, best_dir=best_dir,
                           live_dir=live_dir)
        summary["end_evaluation"] = dict(
            recommended=("best on validation" if best_dir else "last")
            + (" (averaged actor)" if averaged else ""),
            runs_per_world=cfg.train.eval_episodes,
            policies={name: dict(path=m["source"], SR=m["overall"]["SR"]["value"],
                                 per_world_SR=[w["SR"]["value"] for w in m["per_world"]])
                      for name, m in res["methods"].items()})
        with open(os.path.join(log_dir, "summary.json"), "w") as f:
            json.dump(summary, f, indent=1)
    return summary


def parse(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ctsac_jax.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None,
                    help="configs/NAME.py (default: configs/default.py, sized to the backend)")
    ap.add_argument("--resume", metavar="RUN_DIR", default=None,
                    help="continue the run in RUN_DIR from its last checkpoint")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("overrides", nargs="*", help="section.field=value, e.g. train.num_envs=512")
    # intermixed: overrides may come before and after options (`train.seed=2 --quiet x=y`)
    return ap.parse_intermixed_args(argv)


def main(argv=None):
    a = parse(argv)
    xla_cache.enable()  # before the first compile (ctsac_jax/xla_cache.py)
    parallel.initialize()  # several hosts: before anything touches a device
    try:
        if a.resume:
            path = os.path.join(a.resume, "config.json")
            if not os.path.isfile(path):
                raise ConfigError(f"--resume {a.resume}: no config.json (not a run folder)")
            cfg = config_mod.from_dict(json.load(open(path)))
            if not os.path.isdir(os.path.join(a.resume, "checkpoints")):
                raise ConfigError(f"--resume {a.resume}: no checkpoints to resume from")
        else:
            cfg = config_mod.load(a.config or "default")
        cfg = config_mod.validate(config_mod.apply_overrides(cfg, a.overrides))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    run(cfg, run_dir=a.resume, resume=bool(a.resume), quiet=a.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
