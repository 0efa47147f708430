"""Whether two runs trained alike, chunk by chunk: the first chunk of RUN_A's metrics.jsonl
where a field of RUN_B differs (every field of A's records but the clock's: time_s and
val/seconds, a validation's duration), or how many chunks agree (issue 24, docs/LEVEL3.md
sections 16-18: the same seed and code on two hosts; runs paired up to a change).

    python scripts/same_metrics.py RUN_A RUN_B"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ctsac_jax.runlog import read_metrics  # noqa: E402


def records(run: str) -> list[dict]:
    return read_metrics(run)


CLOCK = ("time_s", "val/seconds")


def first_difference(a: list[dict], b: list[dict]):
    """(chunk index, env steps, differing fields) of the first record that differs, else None
    when the shorter run's every record agrees."""
    for i, (x, y) in enumerate(zip(a, b)):
        diff = [k for k in x if k not in CLOCK and x[k] != y.get(k)]
        if diff:
            return i, x.get("env_steps"), diff
    return None


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        sys.exit(__doc__.split("\n\n")[1].strip())
    a, b = (records(r) for r in argv)
    d = first_difference(a, b)
    n = min(len(a), len(b))
    if d is None:
        print(f"identical over {n} chunks ({a[n - 1].get('env_steps'):,} env steps)")
    else:
        print(f"first difference at chunk {d[0] + 1} ({d[1]:,} env steps): {', '.join(d[2][:8])}")


if __name__ == "__main__":
    main()
