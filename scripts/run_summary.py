"""The figures docs/BENCHMARKS.md quotes from a run's metrics.jsonl: stage times, each level's
success in blocks of chunks, the outcome rates over the last chunks of the final stage, and
(--same-as) whether another run logged the same values, (--mean KEY) a logged value's mean by
blocks of chunks, (--between LO HI) a level's success over the chunks that ended at env steps
in (LO, HI], the same span for runs of different lengths, (--seconds LO HI) the same over the
chunks that ended in (LO, HI] seconds of the training loop, (--window STAGE) the curriculum
window's success over that stage's chunks whose window was full, and its sound tests there
(the final stage: where it was passed, if it was).

    python scripts/run_summary.py RUN_DIR [--block 40] [--last 100] [--same-as OTHER_RUN_DIR]
                                  [--steps 100000 --level 3] [--mean loss_bc]
                                  [--between 198400 273600 --level 6] [--seconds 250 367]
                                  [--window 6]

RUN_DIR holds metrics.jsonl or metrics.jsonl.gz (and summary.json, whose stage times are printed
if present)."""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ctsac_jax.runlog import first_finished, read_metrics  # noqa: E402

# Fields that measure the machine, not the run: two runs of the same computation differ there.
CLOCK = ("time_s", "wall_s")


def records(run: str):
    return read_metrics(run)


def level_blocks(recs, level: int, block: int):
    """[(time_s of the block's first chunk, success rate, episodes)] over the chunks that ended
    episodes of `level`, `block` such chunks at a time (episode-weighted)."""
    key_n, key_s = f"level{level}/episodes", f"level{level}/success"
    rows = [r for r in recs if r.get(key_n)]
    out = []
    for i in range(0, len(rows), block):
        b = rows[i:i + block]
        n = sum(r[key_n] for r in b)
        out.append((b[0]["time_s"], sum(r[key_s] * r[key_n] for r in b) / n, n))
    return out


def step_blocks(recs, level: int, steps: int):
    """[(first env step of the block, level success, episodes of the level, collision share,
    time-out share of all episodes in the block)] over blocks of `steps` env steps from the
    first chunk that ended an episode of `level`: a comparison of runs at equal env steps."""
    key_n, key_s = f"level{level}/episodes", f"level{level}/success"
    start = next((r["env_steps"] for r in recs if r.get(key_n)), None)
    if start is None:
        return []
    out, block = [], []
    for r in recs:
        if r["env_steps"] < start:
            continue
        block.append(r)
        if r["env_steps"] - block[0]["env_steps"] + 1 >= steps or r is recs[-1]:
            n = sum(x.get(key_n, 0) for x in block)
            e = max(sum(x["episodes"] for x in block), 1)
            out.append((block[0]["env_steps"], sum(x.get(key_s, 0) * x.get(key_n, 0)
                                                   for x in block) / max(n, 1), n,
                        sum(x["collision"] * x["episodes"] for x in block) / e,
                        sum(x["timeout"] * x["episodes"] for x in block) / e))
            block = []
    return out


def between(recs, level: int, lo, hi, clock: str = "env_steps"):
    """(success rate, episodes) of `level` over the chunks whose `clock` (env_steps, or time_s:
    seconds of the training loop) lies in (lo, hi], episode-weighted; (None, 0) where none
    ended an episode of it."""
    key_n, key_s = f"level{level}/episodes", f"level{level}/success"
    b = [r for r in recs if lo < r[clock] <= hi and r.get(key_n)]
    n = sum(r[key_n] for r in b)
    return (sum(r[key_s] * r[key_n] for r in b) / n if n else None), n


def last_rates(recs, last: int):
    """(stage, {success, collision, timeout}) over the last `last` chunks of the final stage,
    episode-weighted."""
    stage = recs[-1]["stage"]
    b = [r for r in recs if r["stage"] == stage][-last:]
    n = sum(r["episodes"] for r in b)
    return stage, {k: sum(r[k] * r["episodes"] for r in b) / max(n, 1)
                   for k in ("success", "collision", "timeout")}


def differing(a, b):
    """(chunks compared, values that differ) over the chunks both runs logged, clocks aside."""
    n = min(len(a), len(b))
    bad = sum(1 for x, y in zip(a[:n], b[:n]) for k in set(x) | set(y)
              if k not in CLOCK and "per_s" not in k and x.get(k) != y.get(k))
    return n, bad


def key_blocks(recs, key: str, block: int):
    """Means of `key` over the chunks that logged it (a number), `block` such chunks at a time."""
    vals = [r[key] for r in recs if isinstance(r.get(key), (int, float))]
    return [sum(vals[i:i + block]) / len(vals[i:i + block]) for i in range(0, len(vals), block)]


def window_stats(recs, stage: int):
    """Over the chunks of `stage` whose window held as many episodes as it ever did (full):
    (chunks, median, 90th percentile, highest, env steps at the first highest, sound tests run
    in the stage), or None where the stage has no such chunk."""
    import numpy as np

    inside = [r for r in recs if r.get("stage") == stage and "window_success_rate" in r]
    if not inside:
        return None
    full = max(r.get("window_episodes", 0) for r in inside)
    rows = [r for r in inside if r.get("window_episodes", 0) == full]
    sr = np.array([r["window_success_rate"] for r in rows])
    best = rows[int(np.argmax(sr))]
    tests = inside[-1].get("curriculum/tests", 0)  # the curriculum counts them stage by stage
    return (len(rows), float(np.median(sr)), float(np.quantile(sr, 0.9)), float(sr.max()),
            int(best["env_steps"]), int(tests))


def n_levels(cfg: dict) -> int:
    """The run's last stage (config.json's env.n_levels; 6, the default, where not stored)."""
    return cfg.get("env", {}).get("n_levels", 6)


def finish(recs, cfg: dict):
    """Where the curriculum's last stage was passed: (env steps, time_s, how it is known) of the
    first chunk that logged curriculum/finished, or, in logs without that key (before
    2026-12-24), of the first chunk whose logged sound test passes, the test redone from the
    logged window (ctsac_jax.curriculum.passes, the run's curriculum settings). A chunk logs
    its last test only, so the second is the first pass the log shows, at or after the real
    one. None: not passed (or not a final-stage run with sound tests)."""
    first = first_finished(recs)
    if first is not None:
        return first["env_steps"], first.get("time_s"), "logged"
    if any("curriculum/finished" in r for r in recs):
        return None
    cur = cfg.get("curriculum", {})
    last = n_levels(cfg)
    if cur.get("estimate") != "bound":
        return None
    from types import SimpleNamespace

    import numpy as np

    from ctsac_jax.curriculum import passes

    rows = [r for r in recs if r.get("stage") == last and r.get("curriculum/tests", 0) > 0
            and r.get("curriculum/block_episodes", 0) > 0]
    if not rows:
        return None
    n = np.array([r["curriculum/block_episodes"] for r in rows])
    x = np.rint(np.array([r["curriculum/block_success"] for r in rows]) * n).astype(int)
    k = np.array([r["curriculum/tests"] for r in rows])
    ok = np.asarray(passes(x, n, cur["stop_rate"], k, SimpleNamespace(
        false_pass=cur["false_pass"], window=cur["window"])))
    if not ok.any():
        return None
    r = rows[int(np.argmax(ok))]
    return r["env_steps"], r.get("time_s"), "the logged test redone"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--block", type=int, default=40, help="chunks with a level's episodes a block")
    ap.add_argument("--last", type=int, default=100, help="final-stage chunks for the rates")
    ap.add_argument("--same-as", default=None, help="another run to compare value for value")
    ap.add_argument("--steps", type=int, default=0,
                    help="also: blocks of this many env steps from the first episode of --level")
    ap.add_argument("--level", type=int, default=3,
                    help="the level of --steps' blocks and of --between")
    ap.add_argument("--between", type=int, nargs=2, default=None, metavar=("LO", "HI"),
                    help="also: --level's success over the chunks ending at env steps in (LO, HI]")
    ap.add_argument("--seconds", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="also: --level's success over the chunks ending in (LO, HI] seconds of "
                         "the training loop (runs of different speeds at equal wall clock)")
    ap.add_argument("--mean", action="append", default=[], metavar="KEY",
                    help="also: KEY's mean by --block chunks (e.g. loss_bc; repeatable)")
    ap.add_argument("--window", type=int, default=0, metavar="STAGE",
                    help="also: the window's success over STAGE's chunks with a full window")
    a = ap.parse_args(argv)
    if a.block < 1 or a.last < 1:
        sys.exit("error: --block and --last must be >= 1")
    try:
        recs = records(a.run)
    except OSError as e:
        sys.exit(f"error: {a.run}: {e.strerror or e}")
    if not recs:
        sys.exit(f"error: {a.run}: metrics.jsonl holds no chunk")
    summary = os.path.join(a.run, "summary.json")
    if os.path.exists(summary):
        s = json.load(open(summary))
        print(f"env steps {s['env_steps']:,} ({s['env_steps_per_s']:,}/s), training loop "
              f"{s['train_loop_s']} s, final stage {s['final_stage']}, window "
              f"{s['window_success_rate']:.2f}")
        for t in s["stage_times"][1:]:
            print(f"  stage {t['stage']}: {t['time_s']} s into training, {t['env_steps']:,} env "
                  f"steps")
    levels = sorted({int(k[5:].split("/")[0]) for r in recs for k in r
                     if k.startswith("level") and k.endswith("/episodes")})
    for lv in levels:
        print(f"level {lv} success by {a.block} chunks: " + " ".join(
            f"{t:.0f}s:{sr:.2f}({n})" for t, sr, n in level_blocks(recs, lv, a.block)))
    for key in a.mean:
        means = key_blocks(recs, key, a.block)
        if not means:
            sys.exit(f"error: {a.run}: no chunk logged {key!r} as a number")
        print(f"{key} by {a.block} chunks: " + " ".join(f"{m:.4g}" for m in means))
    if a.steps > 0:
        print(f"level {a.level} by {a.steps:,} env steps (success, episodes; collision, "
              f"time-out shares of all episodes):")
        for at, sr, n, col, to in step_blocks(recs, a.level, a.steps):
            print(f"  from {at:>9,}: success {sr:.2f} ({n})  collision {col:.2f}  "
                  f"time-out {to:.2f}")
    # --between and --seconds: one level's success over a span of env steps or of seconds
    for span, opt, owner, clock, ended, num, unit in (
            (a.between, "--between", "--between's", "env_steps", "the run ended at {:,} env steps",
             "{:,}", "env steps"),
            (a.seconds, "--seconds", "--seconds'", "time_s", "the training loop ended at {:.1f} s",
             "{:g}", "s of the training loop")):
        if not span:
            continue
        lo, hi = span
        if not 0 <= lo < hi:
            sys.exit(f"error: {opt} takes LO < HI, both >= 0")
        if recs[-1][clock] < hi:
            sys.exit(f"error: {a.run}: {ended.format(recs[-1][clock])}, before {owner} "
                     f"{num.format(hi)}")
        sr, n = between(recs, a.level, lo, hi, clock)
        print(f"level {a.level} between {num.format(lo)} and {num.format(hi)} {unit}: " + (
            f"success {sr:.3f} ({n})" if n else "no episode"))
    if a.window:
        w = window_stats(recs, a.window)
        print(f"stage {a.window}'s window: " + ("no chunk" if w is None else
              f"{w[0]} chunks with a full window, success median {w[1]:.3f}, 90th percentile "
              f"{w[2]:.3f}, highest {w[3]:.3f} (first at {w[4]:,} env steps); {w[5]} sound "
              f"tests in the stage"))
        cfg_path = os.path.join(a.run, "config.json")
        cfg = json.load(open(cfg_path)) if os.path.exists(cfg_path) else {}
        if a.window == n_levels(cfg):
            f = finish(recs, cfg)
            print("last stage passed: " + ("no" if f is None else
                  f"at {f[0]:,} env steps, {f[1]} s ({f[2]})"))
    stage, rates = last_rates(recs, a.last)
    print(f"last {a.last} chunks of stage {stage}: " + ", ".join(
        f"{k} {v:.2f}" for k, v in rates.items()))
    if a.same_as:
        n, bad = differing(recs, records(a.same_as))
        print(f"same as {a.same_as}: {n} chunks compared, {bad} values differ (clocks aside)")


if __name__ == "__main__":
    main()
