"""The validations of a run, one row each (from RUN/metrics.jsonl or .gz): env steps, val SR and
test SR with the six test worlds' SR, for the run's policy and, with agent.actor_avg, for the
live actor beside it (live/...), and how often a test world's outcome flipped between
successive validations (a world "flips" when its SR moves by 0.5 or more), and the mean of
each column over the rows shown. --steps N keeps the validations at or before N env steps, so
that runs of different lengths are compared at equal env steps.

    python scripts/val_table.py RUN [--markdown] [--steps N]
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ctsac_jax.runlog import read_metrics  # noqa: E402

WORLDS = [f"T{i}" for i in range(1, 7)]


def rows(run_dir: str, prefix: str = "", steps: int | None = None):
    out = []
    for r in read_metrics(run_dir):
        if prefix + "val/success" in r and (steps is None or r["env_steps"] <= steps):
            out.append(dict(env_steps=r["env_steps"], val=r[prefix + "val/success"],
                            test=r[prefix + "test/success"],
                            worlds=[r[f"{prefix}test/{w}"] for w in WORLDS]))
    return out


FLIP = 0.5  # a world's SR moving by this much or more between two policies is a flip


def flipped(a, b) -> list:
    """Per world, whether its SR flipped between the two policies (scripts/eval_flips.py too)."""
    return [abs(x - y) >= FLIP for x, y in zip(a, b)]


def flips(rs) -> int:
    return sum(sum(flipped(x["worlds"], y["worlds"])) for x, y in zip(rs, rs[1:]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--steps", type=int, default=None,
                    help="only the validations at or before this many env steps")
    a = ap.parse_args(argv)
    if a.steps is not None and a.steps <= 0:
        ap.error(f"--steps: must be a positive number of env steps, got {a.steps}")
    policies = [("run's policy", "")]
    if rows(a.run_dir, "live/"):
        policies = [("averaged actor", ""), ("live actor", "live/")]
    for name, prefix in policies:
        rs = rows(a.run_dir, prefix, a.steps)
        upto = "" if a.steps is None else f" up to {a.steps:,} env steps"
        print(f"\n{name}: {len(rs)} validations{upto}, {flips(rs)} world flips (|dSR| >= 0.5) "
              f"between successive ones")
        head = ["env steps", "val SR", "test SR", *WORLDS]
        if a.markdown:
            print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        else:
            print("  ".join(f"{h:>9}" for h in head))
        table = [[f"{r['env_steps']:,}", f"{r['val']:.2f}", f"{r['test']:.2f}",
                  *[f"{x:.2f}" for x in r["worlds"]]] for r in rs]
        if rs:
            mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
            table.append(["mean", f"{mean([r['val'] for r in rs]):.2f}",
                          f"{mean([r['test'] for r in rs]):.2f}",
                          *[f"{mean([r['worlds'][i] for r in rs]):.2f}" for i in range(6)]])
        for cells in table:
            print("| " + " | ".join(cells) + " |" if a.markdown
                  else "  ".join(f"{c:>9}" for c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
