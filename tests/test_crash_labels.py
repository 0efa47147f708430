"""scripts/crash_labels.py's figures on episodes built by hand: the windows before each end,
the opposite-turn share and the near-wall selection."""

import importlib.util
import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _module():
    spec = importlib.util.spec_from_file_location(
        "crash_labels", os.path.join(ROOT, "scripts", "crash_labels.py"))
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def _episodes():
    """Two runs of 30 steps: run 0 collides at step 19, run 1 arrives at step 29. Before its
    collision run 0 drives straight (v 0.5, w 0) while the label stops and turns left; far from
    it (and all of run 1) policy and label agree at (1, 0.2)."""
    S, R = 30, 2
    act = np.tile(np.array([1.0, 0.2]), (S, R, 1))
    lab = act.copy()
    act[14:20, 0] = [0.5, 0.0]
    lab[14:20, 0] = [-1.0, 1.0]
    new = np.zeros((S, R), bool)
    new[19, 0] = new[29, 1] = True
    alive = np.ones((S, R), bool)
    alive[20:, 0] = False
    min_range = np.full((S, R), 2.0)
    min_range[16:20, 0] = 0.3
    return act, lab, alive, new, np.array([True, False]), np.array([False, True]), min_range


def test_the_steps_before_a_collision_show_the_policy_against_its_label():
    m = _module()
    res = m.summarize(*_episodes(), near=0.45)
    c = res["collision_0_5"]  # steps 14-19 of run 0: all six disagree
    assert c["steps"] == 6
    assert np.isclose(c["gap"], 1.5 ** 2 + 1.0)
    assert np.isclose(c["v_policy"], 0.5) and np.isclose(c["v_label"], -1.0)
    assert np.isclose(c["abs_w_policy"], 0.0) and np.isclose(c["abs_w_label"], 1.0)
    assert c["w_opposite"] == 0.0  # going straight is not turning the other way
    far = res["collision_6_20"]  # steps 0-13 of run 0 (fewer than 15 exist): all agree
    assert far["steps"] == 14 and far["gap"] == 0.0
    s = res["success_0_5"]
    assert s["steps"] == 6 and s["gap"] == 0.0
    near = res["near_wall"]  # steps 16-19 of run 0, of 50 live steps
    assert near["steps"] == 4 and np.isclose(near["share_of_steps"], 4 / 50)
    assert np.isclose(res["all_steps"]["gap"], 6 * 3.25 / 50)  # the ended steps left out


def test_opposite_turns_are_counted():
    m = _module()
    a = np.array([[0.0, 0.8], [0.0, -0.3], [0.0, 0.0], [0.0, 0.6]])
    b = np.array([[0.0, -1.0], [0.0, 0.2], [0.0, 1.0], [0.0, 0.7]])
    r = m.compare(a, b)
    assert np.isclose(r["w_opposite"], 0.5)  # rows 0 and 1
    assert np.isclose(r["w_opposite_label_turning"], 0.25)  # row 0 only: label |w| > 0.5
    assert m.compare(np.zeros((0, 2)), np.zeros((0, 2))) == dict(steps=0)
