"""scripts/world_runs.py: per x band, when a run entered it and how far up and down it went."""

import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))

import world_runs  # noqa: E402


def test_bands_first_step_and_y_range():
    # down the first band, across into the third at step 3, up it; the second crossed once
    traj = np.array([[2.0, 18.0], [2.0, 10.0], [7.0, 4.0], [12.0, 3.0], [12.0, 14.0],
                     [13.0, 9.0]])
    b = world_runs.bands(traj, 5.0, 20.0)
    assert b[0] == (0, 10.0, 18.0)
    assert b[1] == (2, 4.0, 4.0)
    assert b[2] == (3, 3.0, 14.0)
    assert b[3] is None
    # the arena's far edge belongs to no band past the last
    assert len(world_runs.bands(traj, 6.0, 20.0)) == 4


def test_bad_arguments_are_refused():
    for args, msg in ((["--world", "7"], "--world must be 1-6"), (["--runs", "0"], "--runs")):
        r = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "world_runs.py"),
                            "policies/ctsac_cpu_9min", *args], capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
        assert r.returncode != 0 and msg in r.stderr, r.stderr
