"""scripts/val_table.py: one row per validation record, the live actor's beside the averaged
one's, and the flips it counts (a test world's SR moving by 0.5 or more between successive
validations)."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rec(steps, worlds, live=None):
    r = {"env_steps": steps, "val/success": 0.5, "test/success": sum(worlds) / 6}
    r.update({f"test/T{i + 1}": x for i, x in enumerate(worlds)})
    if live is not None:
        r.update({"live/val/success": 0.25, "live/test/success": sum(live) / 6})
        r.update({f"live/test/T{i + 1}": x for i, x in enumerate(live)})
    return r


def table(tmp_path, recs):
    with open(tmp_path / "metrics.jsonl", "w") as f:
        for r in recs:
            f.write(json.dumps(r) + "\n")
    return subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "val_table.py"),
                           str(tmp_path)], capture_output=True, text=True, check=True).stdout


def test_rows_and_flips_of_both_actors(tmp_path):
    out = table(tmp_path, [
        {"env_steps": 1600},  # a chunk without validation: no row
        rec(3200, [1, 1, 0.25, 1, 0.5, 1], live=[1, 0, 0, 1, 1, 0]),
        rec(6400, [1, 1, 1, 1, 1, 0], live=[1, 1, 1, 0, 1, 0]),  # T3 T5 T6; live: T2 T3 T4
        rec(9600, [1, 0.75, 1, 1, 0.75, 0], live=[1, 1, 1, 0.75, 1, 0])])  # none; live: T4
    assert "averaged actor: 3 validations, 3 world flips" in out, out
    assert "live actor: 3 validations, 4 world flips" in out, out
    assert out.count("    3,200") == 2 and out.count("    9,600") == 2


def test_a_run_without_the_average_has_one_table(tmp_path):
    out = table(tmp_path, [rec(3200, [0] * 6), rec(6400, [0.5] * 6)])
    assert "run's policy: 2 validations, 6 world flips" in out and "live" not in out, out


def test_steps_limit_and_mean_row(tmp_path):
    """--steps keeps the validations at or before that many env steps (runs of different
    lengths compared at equal env steps); the mean row averages what is shown."""
    recs = [rec(3200, [1, 0, 0, 0, 0, 0]), rec(6400, [0, 0, 0, 0, 0, 0]),
            rec(9600, [1, 1, 1, 1, 1, 1])]
    with open(tmp_path / "metrics.jsonl", "w") as f:
        for r in recs:
            f.write(json.dumps(r) + "\n")
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, os.path.join(ROOT, "scripts", "val_table.py"), str(tmp_path), *a],
        capture_output=True, text=True)
    out = run("--steps", "6400").stdout
    assert "2 validations up to 6,400 env steps, 1 world flips" in out, out
    assert "9,600" not in out
    mean = [ln.split() for ln in out.splitlines() if ln.strip().startswith("mean")]
    assert mean == [["mean", "0.50", "0.08", "0.50", "0.00", "0.00", "0.00", "0.00", "0.00"]], out
    full = [ln.split() for ln in run().stdout.splitlines() if ln.strip().startswith("mean")]
    assert full[0][2] == f"{(1 / 6 + 1) / 3:.2f}" and full[0][3] == "0.67", full
    bad = run("--steps", "0")
    assert bad.returncode == 2 and "--steps: must be a positive" in bad.stderr
