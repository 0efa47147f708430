"""scripts/same_metrics.py: the first chunk where two runs' metrics differ, the clock's fields
(time_s, a validation's val/seconds) left out, or how many chunks agree."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(tmp_path, a, b):
    for name, recs in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        with open(tmp_path / name / "metrics.jsonl", "w") as f:
            for r in recs:
                f.write(json.dumps(r) + "\n")
    return subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "same_metrics.py"),
                           str(tmp_path / "a"), str(tmp_path / "b")], capture_output=True,
                          text=True, check=True).stdout


def chunk(i, loss, t, val_s=None):
    r = {"env_steps": 1600 * i, "loss_q": loss, "time_s": t}
    if val_s is not None:
        r.update({"val/success": 0.5, "val/seconds": val_s})
    return r


def test_the_clock_is_left_out(tmp_path):
    a = [chunk(1, 1.0, 2.0), chunk(2, 0.5, 4.0, val_s=7.0), chunk(3, 0.25, 6.0)]
    b = [chunk(1, 1.0, 2.5), chunk(2, 0.5, 4.9, val_s=9.1), chunk(3, 0.25, 7.0), chunk(4, 0.1, 9.0)]
    assert "identical over 3 chunks (4,800 env steps)" in run(tmp_path, a, b)


def test_the_first_differing_chunk_and_field(tmp_path):
    a = [chunk(1, 1.0, 2.0), chunk(2, 0.5, 4.0), chunk(3, 0.25, 6.0)]
    b = [chunk(1, 1.0, 2.0), chunk(2, 0.5000001, 4.0), chunk(3, 0.3, 6.0)]
    assert "first difference at chunk 2 (3,200 env steps): loss_q" in run(tmp_path, a, b)
