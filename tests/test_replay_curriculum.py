"""Replay windows and the periodic-review curriculum."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctsac_jax import curriculum as C
from ctsac_jax import replay as R
from ctsac_jax.config import CurriculumConfig


def _fill(rows=20, robots=3, steps=35, ep_len=7):
    rb = R.init(rows, robots, 2, 2)
    for t in range(steps):
        obs = jnp.stack([jnp.full((robots,), t, jnp.float32), jnp.arange(robots, dtype=jnp.float32)], -1)
        first = jnp.full((robots,), t % ep_len == 0)
        term = jnp.full((robots,), t % ep_len == ep_len - 1)
        rb = R.add(rb, obs, jnp.zeros((robots, 2)), jnp.full((robots,), float(t)), term,
                   jnp.zeros(robots, bool), first)
    return rb


def test_windows_are_contiguous_for_one_robot_and_never_cross_the_pointer():
    rb = _fill()
    s = R.sample(rb, jax.random.PRNGKey(0), 500, 5)
    t = np.asarray(s["obs"][..., 0])
    robot = np.asarray(s["obs"][..., 1])
    assert np.all(np.diff(t, axis=1) == 1), "consecutive time steps"
    assert np.all(robot == robot[:, :1]), "one robot per window"
    assert t.min() >= 35 - 20 and t.max() <= 34, "only rows still in the buffer"
    np.testing.assert_array_equal(np.asarray(s["reward"]), t[:, :5])


def test_episode_boundaries_are_flagged_for_masking():
    from ctsac_jax.networks import segment_ids, visibility

    rb = _fill()
    s = R.sample(rb, jax.random.PRNGKey(1), 200, 5)
    t = np.asarray(s["obs"][..., 0]).astype(int)
    first = np.asarray(s["first"])
    np.testing.assert_array_equal(first, t % 7 == 0)
    vis = np.asarray(visibility(segment_ids(s["first"])))
    ep = t // 7
    for b in range(20):
        for i in range(6):
            for k in range(6):
                assert vis[b, i, k] == (k <= i and ep[b, k] == ep[b, i])
    term = np.asarray(s["term"])
    np.testing.assert_array_equal(term, t[:, :5] % 7 == 6)


def test_sampling_needs_a_full_window():
    rb = R.init(10, 2, 2, 2)
    assert not bool(R.can_sample(rb, 4))
    for _ in range(5):
        rb = R.add(rb, jnp.zeros((2, 2)), jnp.zeros((2, 2)), jnp.zeros(2), jnp.zeros(2, bool),
                   jnp.zeros(2, bool), jnp.zeros(2, bool))
    assert bool(R.can_sample(rb, 4))


@pytest.mark.parametrize("stage", [1, 3, 6])
def test_level_frequencies_match_eq9(stage):
    cfg = CurriculumConfig(mode="review")
    cur = C.init(cfg, 6, 1).replace(stage=jnp.asarray(stage))
    p = np.asarray(C.level_probs(cur, "review", 6))
    i = np.arange(1, 7)
    ref = np.where(i <= stage, i ** 2, 0) / sum(k ** 2 for k in range(1, stage + 1))
    np.testing.assert_allclose(p, ref, rtol=1e-6)
    draws = jax.random.categorical(jax.random.PRNGKey(0), jnp.log(jnp.asarray(p) + 1e-30),
                                   shape=(200_000,))
    freq = np.bincount(np.asarray(draws), minlength=6) / 200_000
    np.testing.assert_allclose(freq, ref, atol=0.005)


def test_switch_and_none_modes():
    cur = C.init(CurriculumConfig(mode="switch"), 6, 1).replace(stage=jnp.asarray(3))
    np.testing.assert_array_equal(np.asarray(C.level_probs(cur, "switch", 6)), np.eye(6)[2])
    none = C.init(CurriculumConfig(mode="none"), 6, 1)
    assert int(none.stage) == 6
    np.testing.assert_array_equal(np.asarray(C.level_probs(none, "none", 6)), np.eye(6)[5])


# The tests below of when a stage changes read the original code's rule (estimate="rate": the
# point estimate over the sliding window, tested after every episode), whose thresholds they
# pin exactly; the default sound decision (estimate="bound") is tested in
# tests/test_curriculum_decision.py. The window's counting is the same under both.
RATE = dict(estimate="rate")


def _one_robot(cur, cfg, outcomes):
    """One robot's episodes, one after another (the paper's setting)."""
    sw_any = False
    for o in outcomes:
        cur, sw = C.update(cur, jnp.ones(1, bool), jnp.asarray([o]), cfg, 6)
        sw_any |= bool(sw)
    return cur, sw_any


def test_stage_advances_exactly_when_rate_passes_beta():
    cfg = CurriculumConfig(window=10, min_episodes=10, beta=0.8, **RATE)
    cur = C.init(cfg, 6, 1)
    cur, sw = _one_robot(cur, cfg, [False] * 2 + [True] * 8)  # rate 0.8: not above beta
    assert not sw and int(cur.stage) == 1 and abs(float(C.success_rate(cur)) - 0.8) < 1e-6
    cur, sw = _one_robot(cur, cfg, [True])  # the oldest failure leaves the window: 0.9
    assert sw and int(cur.stage) == 2
    assert int(cur.count) == 0 and int(cur.n_e) == 0 and int(cur.switches) == 1
    cur, sw = _one_robot(cur, cfg, [True] * 9)  # a new stage starts counting afresh
    assert not sw and int(cur.stage) == 2


def test_minimum_episode_count_and_window_counting():
    cfg = CurriculumConfig(window=100, min_episodes=30, beta=0.8, **RATE)
    cur = C.init(cfg, 6, 1)
    cur, sw = _one_robot(cur, cfg, [True] * 29)
    assert not sw and int(cur.count) == 29
    cur, sw = _one_robot(cur, cfg, [True])
    assert sw
    # more episodes than the window end in one iteration: the `window` latest starts count
    cfg = CurriculumConfig(window=10, min_episodes=10, beta=0.8, **RATE)
    cur = C.init(cfg, 6, 25)
    cur, sw = C.update(cur, jnp.ones(25, bool), jnp.asarray([True] * 15 + [False] * 10), cfg, 6)
    assert not bool(sw) and int(cur.count) == 10 and float(C.success_rate(cur)) == 0.0
    assert int(cur.n_e) == 25


def test_episodes_of_an_earlier_stage_do_not_enter_the_window():
    cfg = CurriculumConfig(window=10, min_episodes=3, beta=0.5, **RATE)
    cur = C.init(cfg, 6, 4)
    cur, sw = C.update(cur, jnp.ones(4, bool), jnp.ones(4, bool), cfg, 6)  # 4 of 4: stage 2
    assert bool(sw) and int(cur.stage) == 2 and int(cur.count) == 0
    # the episodes that began in that iteration were drawn from stage 1; they fail, uncounted
    cur, _ = C.update(cur, jnp.ones(4, bool), jnp.zeros(4, bool), cfg, 6)
    assert int(cur.count) == 0 and int(cur.n_e) == 0
    cur, _ = C.update(cur, jnp.ones(4, bool), jnp.zeros(4, bool), cfg, 6)  # stage 2's own
    assert int(cur.count) == 4 and int(cur.n_e) == 4 and float(C.success_rate(cur)) == 0.0


def test_an_episode_still_running_holds_the_window_back():
    """Later starts that ended already are not counted before an earlier start has ended."""
    cfg = CurriculumConfig(window=10, min_episodes=1, beta=1.0)
    cur = C.init(cfg, 6, 2)
    fast = jnp.asarray([False, True])
    for _ in range(5):  # robot 1 fails five short episodes; robot 0's first is still running
        cur, _ = C.update(cur, fast, jnp.zeros(2, bool), cfg, 6)
    assert int(cur.count) == 0
    cur, _ = C.update(cur, jnp.asarray([True, False]), jnp.ones(2, bool), cfg, 6)
    # tickets 0 (robot 0, success), 1 (robot 1's first, failure) and robot 1's later ones
    # up to robot 0's new episode are in; robot 1's running one is not
    assert int(cur.count) == 6 and abs(float(C.success_rate(cur)) - 1 / 6) < 1e-6


def test_success_estimate_is_unbiased_with_many_robots_and_mixed_lengths():
    """1,024 robots; an episode succeeds with probability 0.3 and then lasts 40-80 steps, or
    fails after 2-6 steps. The first 400 episodes to end are nearly all failures, so a window
    filled in the order episodes end reads about 0; the estimate must read about 0.3."""
    N, W, p = 1024, 400, 0.3
    cfg = CurriculumConfig(window=W, min_episodes=W, beta=1.0)
    rng = np.random.default_rng(0)

    def draw(n):
        ok = rng.uniform(size=n) < p
        return ok, np.where(ok, rng.integers(40, 81, n), rng.integers(2, 7, n))

    ok, left = draw(N)
    cur = C.init(cfg, 6, N)
    update = jax.jit(lambda c, e, s: C.update(c, e, s, cfg, 6)[0])
    end_order, rates = [], []
    for _ in range(250):
        left = left - 1
        ended = left == 0
        end_order += list(ok[ended])
        cur = update(cur, jnp.asarray(ended), jnp.asarray(ok))
        if int(cur.count) >= W:
            rates.append(float(C.success_rate(cur)))
        n = int(ended.sum())
        ok_new, len_new = draw(n)
        ok[ended], left[ended] = ok_new, len_new
    assert np.mean(end_order[:W]) < 0.05  # what a window in end order would have read
    assert rates, "the window never filled"
    assert abs(rates[0] - p) < 0.08, rates[0]  # one window of 400: std about 0.023
    assert abs(np.mean(rates) - p) < 0.03, np.mean(rates)


def test_last_stage_finishes_above_stop_rate():
    cfg = CurriculumConfig(window=10, min_episodes=10, stop_rate=0.95, **RATE)
    cur = C.init(cfg, 6, 1).replace(stage=jnp.asarray(6))
    cur, _ = _one_robot(cur, cfg, [True] * 9 + [False])
    assert not bool(cur.finished)
    cur, _ = _one_robot(cur, cfg, [True] * 10)
    assert bool(cur.finished) and int(cur.stage) == 6


def test_temperature_eq8():
    cfg = CurriculumConfig()
    cur = C.init(cfg, 6, 1).replace(n_e=jnp.asarray(1_000_000))
    assert abs(float(C.temperature(cur, 1.0, 1e-6)) - 0.5) < 1e-6
