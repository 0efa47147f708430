"""How often the test worlds' outcomes flip between successive policies of one run (issue 24,
docs/LEVEL3.md section 19), from an evaluation of several policies in training order
(`python -m ctsac_jax.evaluate P1 P2 ... --out DIR`, the policies given oldest first): one row a
policy with its SR on each test world and overall, the worlds that flipped since the row above
(a world flips when its SR moves by 0.5 or more), and each world's mean SR over the policies.

    python scripts/eval_flips.py DIR/results.json [--markdown]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from val_table import FLIP, flipped  # scripts/ is on the path when run as a script


def table(res: dict):
    """[(policy folder name, [SR per world], overall SR)], in the evaluation's order."""
    out = []
    for name, m in res["methods"].items():
        src = m.get("source") or name
        out.append((os.path.basename(os.path.normpath(src)),
                    [w["SR"]["value"] for w in m["per_world"]], m["overall"]["SR"]["value"]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results")
    ap.add_argument("--markdown", action="store_true")
    a = ap.parse_args(argv)
    res = json.load(open(a.results))
    rows = table(res)
    worlds = [w.split()[0] for w in res["worlds"]]
    if len(rows) < 2:
        ap.error(f"{a.results}: {len(rows)} policy; flips need two or more, oldest first")
    n_flips = [0] * len(worlds)
    lines = []
    for i, (name, sr, overall) in enumerate(rows):
        f = flipped(sr, rows[i - 1][1]) if i else [False] * len(worlds)
        n_flips = [n + x for n, x in zip(n_flips, f)]
        lines.append([name, *[f"{x:.2f}" for x in sr], f"{overall:.2f}",
                      " ".join(w for w, x in zip(worlds, f) if x) or "-"])
    k = len(rows)
    lines.append(["mean", *[f"{sum(r[1][j] for r in rows) / k:.2f}" for j in range(len(worlds))],
                  f"{sum(r[2] for r in rows) / k:.2f}", ""])
    lines.append(["flips", *[str(n) for n in n_flips], str(sum(n_flips)), ""])
    head = ["policy", *worlds, "overall", "flipped since the row above"]
    print(f"{k} policies, {res['runs']} runs a world; {sum(n_flips)} world flips (|dSR| >= {FLIP}) "
          f"in {k - 1} steps between successive policies")
    if a.markdown:
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for ln in lines:
            print("| " + " | ".join(ln) + " |")
    else:
        for ln in [head] + lines:
            print("  ".join(f"{c:>8}" for c in ln))
    return 0


if __name__ == "__main__":
    sys.exit(main())
