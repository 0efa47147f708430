"""What a run leaves for people: a console progress bar, metrics.jsonl, TensorBoard events and
PNG training curves in the run folder."""

from __future__ import annotations

import json
import os
import sys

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
    for k in loss_keys:
        rec[k] = float(st[k]) / n if float(st["n_updates"]) else None
    for k, v in st.items():
        if k.startswith("r_"):
            rec["reward/" + k[2:]] = float(v) / s
    le, ls = np.asarray(st["level_episodes"]), np.asarray(st["level_success"])
    for i in range(len(le)):
        if le[i] > 0:
            rec[f"level{i + 1}/success"] = float(ls[i] / le[i])
            rec[f"level{i + 1}/episodes"] = int(le[i])
    return rec


class RunLog:
    def __init__(self, run_dir: str, total_steps: int, start_steps: int = 0, quiet=False):
        self.dir = run_dir
        self.jsonl = open(os.path.join(run_dir, "metrics.jsonl"), "a")
        try:
            from tensorboardX import SummaryWriter

            self.tb = SummaryWriter(os.path.join(run_dir, "tb"))
        except ImportError:  # pragma: no cover - a declared dependency
            self.tb = None
        from tqdm import tqdm

        self.bar = tqdm(total=total_steps, initial=start_steps, unit="step", unit_scale=True,
                        dynamic_ncols=True, file=sys.stdout, disable=quiet, smoothing=0.1,
                        desc="env steps")

    def write(self, rec: dict, steps_per_s: float):
        self.jsonl.write(json.dumps(rec) + "\n")
        self.jsonl.flush()
        if self.tb is not None:
            for k, v in rec.items():
                if isinstance(v, (int, float)) and k != "env_steps":
                    self.tb.add_scalar(k, v, rec["env_steps"])
        self.bar.n = min(rec["env_steps"], self.bar.total)
        self.bar.set_postfix_str(
            f"{steps_per_s:,.0f} st/s  stage {rec['stage']}  SR {rec['window_success_rate']:.2f}"
            f" ({rec['window_episodes']} ep)  ret {rec['episode_return']:.1f}", refresh=False)
        self.bar.refresh()

    def message(self, text: str):
        self.bar.write(text)

    def close(self):
        self.bar.close()
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()


def read_jsonl(path: str):
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def plot_curves(run_dir: str, out: str | None = None) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = read_jsonl(os.path.join(run_dir, "metrics.jsonl"))
    out = out or os.path.join(run_dir, "curves.png")
    x = np.array([r["env_steps"] for r in recs], float)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    a = ax[0, 0]
    a.plot(x, [r["window_success_rate"] for r in recs], label="stage window (curriculum)")
    a.plot(x, [r["success"] for r in recs], alpha=0.5, label="episodes ending in chunk")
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
