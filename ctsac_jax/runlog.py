"""What a run leaves for people: a console progress bar, metrics.jsonl, TensorBoard events and
PNG training curves in the run folder."""

from __future__ import annotations

import gzip
import json
import os
import struct
import sys
import time

import numpy as np


def chunk_record(st: dict, env_steps: int, updates: int, elapsed: float, loss_keys) -> dict:
    """Per-chunk means from the chunk's sums (named as the fields they come from)."""
    e = max(float(st["episodes"]), 1.0)
    n = max(float(st["n_updates"]), 1.0)
    s = max(float(st["steps"]), 1.0)
    rec = dict(env_steps=int(env_steps), updates=int(updates), time_s=round(elapsed, 2),
               episodes=int(st["episodes"]), success=float(st["success"]) / e,
               collision=float(st["collision"]) / e, timeout=float(st["timeout"]) / e,
               episode_return=float(st["ep_return"]) / e,
               episode_length=float(st["ep_length"]) / e,
               time_to_goal=float(st["time_to_goal"]) / max(float(st["success"]), 1.0),
               stage=int(st["stage"]), window_success_rate=float(st["success_rate"]),
               window_episodes=int(st["window"]), n_e=int(st["n_e"]),
               alpha_eq8=float(st["alpha_eq8"]), replay_rows=int(st["replay_rows"]))
    if "finished" in st:  # a sweep's agent trains on after its last stage passed: when it did
        rec["curriculum/finished"] = int(float(st["finished"]) > 0)
    if "tests" in st:  # the last window the curriculum tested (curriculum.estimate="bound")
        rec.update({"curriculum/tests": int(st["tests"]),
                    "curriculum/block_episodes": int(st["block_episodes"]),
                    "curriculum/block_success": float(st["block_success"]),
                    "curriculum/block_newest_episodes": int(st["block_newest_episodes"]),
                    "curriculum/block_newest_success": float(st["block_newest_success"])})
    for k in loss_keys:
        rec[k] = float(st[k]) / n if float(st["n_updates"]) else None
    for k, v in st.items():
        if k.startswith("r_"):
            rec["reward/" + k[2:]] = float(v) / s
    if "expert_episodes" in st:  # the demonstrator's robots (train.expert_robots), apart
        rec["expert/episodes"] = int(st["expert_episodes"])
        rec["expert/success"] = (float(st["expert_success"]) / float(st["expert_episodes"])
                                 if float(st["expert_episodes"]) else None)
    le, ls = np.asarray(st["level_episodes"]), np.asarray(st["level_success"])
    for i in range(len(le)):
        if le[i] > 0:
            rec[f"level{i + 1}/success"] = float(ls[i] / le[i])
            rec[f"level{i + 1}/episodes"] = int(le[i])
    return rec


def first_finished(recs):
    """The first chunk record that reports the curriculum's last stage passed
    (`curriculum/finished`, see chunk_record), or None: where a sweep's agent, which trains on
    after it, passed (sweep.json, scripts/run_summary.py)."""
    return next((r for r in recs if r.get("curriculum/finished")), None)


class NonFinite(RuntimeError):
    """A chunk's statistics hold a non-finite value: `what` went non-finite first, at env step
    `at` (the chunk's last where the statistics do not tell)."""

    def __init__(self, what: str, at: int):
        super().__init__(f"non-finite {what} at {at:,} env steps")
        self.what, self.at = what, at


def first_non_finite(st: dict, loss_keys, steps_per_iteration: int):
    """(what, env step) of the first non-finite quantity of a chunk's statistics, or None.
    A NaN spreads within the chunk (a NaN loss makes NaN parameters, then NaN actions and
    observations), so the quantity named is the one that went non-finite first; at the same
    iteration the order is observations, rewards, losses (an update reads that iteration's
    observations and rewards); parameters that went non-finite with every loss finite last."""
    from ctsac_jax.trainer import NEVER

    found = []
    for i, (k, what) in enumerate((("obs", "observations"), ("reward", "rewards"))):
        at = int(st[f"nonfinite_{k}_at"])
        if at != NEVER:
            found.append((at, i, what))
    at = min(int(st[f"nonfinite_{k}_at"]) for k in loss_keys)
    if at != NEVER:
        found.append((at, 2, "loss " + ", ".join(
            k for k in loss_keys if int(st[f"nonfinite_{k}_at"]) == at)))
    if found:
        at, _, what = min(found)
        return what, at * steps_per_iteration
    if float(st["nonfinite_params"]) > 0:
        return "network parameters or optimiser state", None
    return None


class ChunkBook:
    """The host's bookkeeping of one agent between chunks, the same for train.run and
    sweep.run: each chunk's record (chunk_record), the check that its statistics are finite,
    and the stage changes with their times.

    stage_times: [{stage, env_steps, CLOCK}] (CLOCK: "time_s" in train.run, seconds of the
    training loop; "wall_s" in sweep.run, seconds from the command's start), extended in place;
    an empty list starts with the agent's stage and env steps now, at 0 s."""

    def __init__(self, loss_keys, steps_per_iteration: int, stage_times: list, stage: int,
                 env_steps: int, clock: str = "time_s"):
        self.loss_keys, self.per_iteration = tuple(loss_keys), int(steps_per_iteration)
        self.stage_times, self.clock = stage_times, clock
        if not stage_times:
            stage_times.append({"stage": int(stage), "env_steps": int(env_steps), clock: 0.0})

    @property
    def stage(self) -> int:
        return self.stage_times[-1]["stage"]

    def record(self, st: dict, env_steps: int, updates: int, elapsed: float) -> dict:
        """The chunk's record; raises NonFinite where its statistics hold a non-finite value."""
        rec = chunk_record(st, env_steps, updates, elapsed, self.loss_keys)
        bad = first_non_finite(st, self.loss_keys, self.per_iteration)
        if bad:
            what, at = bad
            raise NonFinite(what, rec["env_steps"] if at is None else at)
        return rec

    def stage_change(self, rec: dict, t: float):
        """The stage before this chunk's where the chunk changed it (noted at time t), else
        None."""
        prev = self.stage
        if rec["stage"] == prev:
            return None
        self.stage_times.append({"stage": rec["stage"], "env_steps": rec["env_steps"],
                                 self.clock: round(t, 1)})
        return prev


class RunLog:
    """metrics.jsonl, TensorBoard and the console bar of a run. With a wall-clock budget
    (max_minutes > 0, measured from t0, the run's start, as train.run stops on it) the bar
    follows whichever limit ends first at the current rate: the budget's minutes or the
    env steps (both are shown)."""

    BAR = 1000  # bar units of a budget run (fraction of the binding limit, in per mille)

    def __init__(self, run_dir: str, total_steps: int, start_steps: int = 0, quiet=False,
                 max_minutes: float = 0.0, t0: float | None = None):
        self.dir = run_dir
        self.jsonl = open(os.path.join(run_dir, "metrics.jsonl"), "a")
        try:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(os.path.join(run_dir, "tb"))
        except ImportError:  # pragma: no cover - a declared dependency
            self.tb = None
        from tqdm import tqdm

        self.total_steps, self.max_minutes = int(total_steps), float(max_minutes)
        self.t0 = time.time() if t0 is None else float(t0)
        common = dict(dynamic_ncols=True, file=sys.stdout, disable=quiet, smoothing=0.1)
        if self.max_minutes > 0:
            st = self.standing(start_steps, 0.0)

            class BudgetBar(tqdm):  # tqdm prefixes {postfix} with ", "; {status} is ours
                status = st["text"]

                @property
                def format_dict(self):
                    return dict(super().format_dict, status=self.status)

            self.bar = BudgetBar(total=self.BAR, initial=int(round(self.BAR * st["fraction"])),
                                 desc="time budget",
                                 bar_format="{desc}: {percentage:3.0f}%|{bar}| {status}",
                                 **common)
        else:
            self.bar = tqdm(total=total_steps, initial=start_steps, unit="step", unit_scale=True,
                            desc="env steps", **common)

    def standing(self, env_steps: int, steps_per_s: float) -> dict:
        """Where a budget run stands: the limit that ends first ('time' or 'steps'), the
        fraction of it done, seconds left, and the text the bar shows."""
        from tqdm import tqdm

        elapsed = time.time() - self.t0
        budget = 60.0 * self.max_minutes
        left_t = max(budget - elapsed, 0.0)
        left_s = (max(self.total_steps - env_steps, 0) / steps_per_s if steps_per_s > 0
                  else float("inf"))
        limit = "steps" if left_s < left_t else "time"
        frac = (min(env_steps / max(self.total_steps, 1), 1.0) if limit == "steps"
                else min(elapsed / budget, 1.0))
        size = lambda n: tqdm.format_sizeof(n, divisor=1000)  # noqa: E731
        text = (f"{elapsed / 60:.1f}/{self.max_minutes:g} min, {size(env_steps)}/"
                f"{size(self.total_steps)} env steps, {tqdm.format_interval(min(left_t, left_s))}"
                f" left ({'env steps' if limit == 'steps' else 'time budget'} ends first)")
        return dict(limit=limit, fraction=frac, left_s=min(left_t, left_s), text=text)

    def progress(self, env_steps: int, steps_per_s: float) -> dict:
        """standing(...), shown on the bar."""
        st = self.standing(env_steps, steps_per_s)
        self.bar.n = int(round(self.BAR * st["fraction"]))
        self.bar.set_description_str("env steps" if st["limit"] == "steps" else "time budget",
                                     refresh=False)
        return st

    def write(self, rec: dict, steps_per_s: float):
        self.jsonl.write(json.dumps(rec) + "\n")
        self.jsonl.flush()
        if self.tb is not None:
            for k, v in rec.items():
                if isinstance(v, (int, float)) and k != "env_steps":
                    self.tb.add_scalar(k, v, rec["env_steps"])
            self.tb.flush()  # on disk before the chunk's checkpoint, as metrics.jsonl
        status = (f"{steps_per_s:,.0f} st/s  stage {rec['stage']}  SR "
                  f"{rec['window_success_rate']:.2f} ({rec['window_episodes']} ep)  ret "
                  f"{rec['episode_return']:.1f}")
        if self.max_minutes > 0:
            self.bar.status = self.progress(rec["env_steps"], steps_per_s)["text"] + " | " + status
        else:
            self.bar.n = min(rec["env_steps"], self.bar.total)
            self.bar.set_postfix_str(status, refresh=False)
        self.bar.refresh()

    def message(self, text: str):
        self.bar.write(text)

    def close(self):
        self.bar.close()
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()


# ---- TensorBoard event files, read and cut back without TensorBoard ------------------------
def _event_records(path: str):
    """(the record's bytes, its Event) for each complete record of one event file (a TFRecord
    file: length, its CRC, the serialized Event, its CRC); a record cut short by a kill ends
    the file."""
    from tensorboardX.proto.event_pb2 import Event

    with open(path, "rb") as f:
        data = f.read()
    i = 0
    while i + 12 <= len(data):
        (n,) = struct.unpack("<Q", data[i:i + 8])
        end = i + 12 + n + 4
        if end > len(data):
            break
        ev = Event()
        ev.ParseFromString(data[i + 12:i + 12 + n])
        yield data[i:end], ev
        i = end


def _event_files(tb_dir: str):
    if not os.path.isdir(tb_dir):
        return []
    return [os.path.join(tb_dir, n) for n in sorted(os.listdir(tb_dir)) if "tfevents" in n]


def read_scalars(tb_dir: str) -> list:
    """[(tag, step, value)] of every scalar in a run's TensorBoard folder, file by file."""
    out = []
    for path in _event_files(tb_dir):
        for _, ev in _event_records(path):
            for v in ev.summary.value:
                out.append((v.tag, int(ev.step), float(v.simple_value)))
    return out


def truncate_events(tb_dir: str, last_step: int):
    """Drops the TensorBoard events after env step `last_step` (as truncate_metrics does for
    metrics.jsonl: a run killed after the checkpoint it resumes from wrote the events of
    chunks that the resumed run writes again). Each event file is replaced whole, so a kill
    here loses nothing; a file that keeps every event is left as it is."""
    try:
        import tensorboardX  # noqa: F401
    except ImportError:  # pragma: no cover - a declared dependency; RunLog writes none then
        return
    for path in _event_files(tb_dir):
        records = list(_event_records(path))
        keep = [raw for raw, ev in records if ev.step <= last_step]
        if len(keep) == len(records) and sum(map(len, keep)) == os.path.getsize(path):
            continue
        tmp = os.path.join(tb_dir, ".truncate.tmp")  # no "tfevents": TensorBoard skips it
        with open(tmp, "wb") as f:
            f.writelines(keep)
        os.replace(tmp, path)


def read_jsonl(path: str):
    with (gzip.open(path, "rt") if path.endswith(".gz") else open(path)) as f:
        return [json.loads(line) for line in f if line.strip()]


def metrics_path(run: str) -> str:
    """RUN/metrics.jsonl, else RUN/metrics.jsonl.gz: the committed runs under docs/runs keep
    theirs compressed (a seventh of the size; the device tool sends at most 64 MiB of working
    tree). A path to a .jsonl or .jsonl.gz file is returned as it is."""
    if run.endswith((".jsonl", ".jsonl.gz")):
        return run
    plain = os.path.join(run, "metrics.jsonl")
    return plain + ".gz" if not os.path.exists(plain) and os.path.exists(plain + ".gz") else plain


def read_metrics(run: str) -> list[dict]:
    """A run's chunk records (metrics.jsonl or metrics.jsonl.gz, see metrics_path)."""
    return read_jsonl(metrics_path(run))


def plot_curves(run_dir: str, out: str | None = None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = read_metrics(run_dir)
    out = out or os.path.join(run_dir, "curves.png")
    x = np.array([r["env_steps"] for r in recs], float)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    a = ax[0, 0]
    a.plot(x, [r["window_success_rate"] for r in recs], label="stage window (curriculum)")
    a.plot(x, [r["success"] for r in recs], alpha=0.5, label="episodes ending in chunk")
    val = [r for r in recs if "val/success" in r]  # train.val_every (ctsac_jax/validation.py)
    if val:
        xv = [r["env_steps"] for r in val]
        sv = [r["val/success"] for r in val]
        a.plot(xv, sv, "o-", ms=3, label="validation worlds (select the best)")
        a.plot(xv, [r["test/success"] for r in val], "s--", ms=3,
               label="test worlds (record only)")
        i = int(np.argmax(sv))  # the first of the highest: the policy kept in best/
        a.plot(xv[i], sv[i], "*", ms=12, color="gold", markeredgecolor="k", label="best")
    a.set_ylim(-0.02, 1.02), a.set_ylabel("success rate"), a.legend(fontsize=8)
    a = ax[0, 1]
    a.step(x, [r["stage"] for r in recs], where="post")
    a.set_ylabel("curriculum stage"), a.set_yticks(range(1, 7))
    a = ax[1, 0]
    a.plot(x, [r["episode_return"] for r in recs], label="return")
    a.set_ylabel("mean episode return")
    a = ax[1, 1]
    for k in ("loss_q", "loss_v", "loss_pi"):
        vals = [r.get(k) for r in recs]
        if any(v is not None for v in vals):
            a.plot(x, [np.nan if v is None else v for v in vals], label=k)
    a.set_yscale("symlog"), a.set_ylabel("loss"), a.legend(fontsize=8)
    for a in ax.flat:
        a.set_xlabel("environment steps (all robots)")
        a.grid(alpha=0.3)
    fig.suptitle(os.path.basename(os.path.normpath(run_dir)))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
