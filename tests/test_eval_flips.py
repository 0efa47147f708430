"""scripts/eval_flips.py: per-policy rows from an evaluation of several policies, the worlds
that flipped since the previous policy, the flips per world and the means."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def res(policies):
    def method(src, sr):
        return dict(source=src, per_world=[dict(SR=dict(value=x)) for x in sr],
                    overall=dict(SR=dict(value=sum(sr) / len(sr))))
    names = ["ctsac_cpu"] + [f"ctsac_cpu#{i + 2}" for i in range(len(policies) - 1)]
    return dict(worlds=["T1 a", "T2 b", "T3 c"], runs=10,
                methods={n: method(f"/x/snaps/{src}", sr)
                         for n, (src, sr) in zip(names, policies)})


def run(tmp_path, r, *args):
    p = tmp_path / "results.json"
    p.write_text(json.dumps(r))
    return subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "eval_flips.py"),
                           str(p), *args], capture_output=True, text=True)


def test_flips_and_means(tmp_path):
    out = run(tmp_path, res([("p10", [1, 0, 1]), ("p20", [1, 1, 0.6]), ("p30", [0.5, 0, 0.6])]),
              "--markdown")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("3 policies, 10 runs a world; 3 world flips"), lines[0]
    assert "| p20 | 1.00 | 1.00 | 0.60 | 0.87 | T2 |" in lines, lines  # T3 moved by 0.4 only
    assert "| p30 | 0.50 | 0.00 | 0.60 | 0.37 | T1 T2 |" in lines, lines
    assert "| flips | 1 | 2 | 0 | 3 |  |" in lines, lines
    assert "| mean | 0.83 | 0.33 | 0.73 | 0.63 |  |" in lines, lines


def test_one_policy_is_refused(tmp_path):
    out = run(tmp_path, res([("p10", [1, 0, 1])]))
    assert out.returncode == 2 and "flips need two or more" in out.stderr
