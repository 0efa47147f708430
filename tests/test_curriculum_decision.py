"""The curriculum's decision (issue 17): a stage passes when it is learned, at any number of
robots (ctsac_jax/curriculum.py, estimate="bound").

Most tests drive `curriculum.update` directly on simulated outcome streams at 1,024 robots,
jitted, with `lax.scan` over iterations: every robot runs an episode of a level drawn by eq. 9
from the stage before the update (as in the trainer), which succeeds with the level's true
probability and then lasts 5-20 iterations, or fails and lasts 1-12, so episodes end out of
order and the short ones are the failures (the bias the tickets guard against). About 93
episodes end per iteration: 10^6 episodes take about 11,000 iterations.

Measured with this simulator (100 seeds): at true success 0.9 the GPU config
(configs/ctsac_gpu.py, windows of 1,024) advances after 1,351-1,444 episodes (median 1,397): its
first window is the robots' first episodes, tested once they have all ended, by when about
1,400 have; every seed passes that first test (test_above_beta_advances asserts <= 1,600).
configs/ctsac.py's window of 100 needs 91/100 at the first test and more later
(curriculum.py): median 1,398, 90 % within 1,840, 99 % within 20,415, 2 of 100 not within
280,000 (test_paper_window_advances_above_beta). The original rule (estimate="rate", window
100 from 30 episodes) advanced a policy at 0.75 after 1,987 episodes.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import binom

from ctsac_jax import config as C
from ctsac_jax import curriculum as cur_mod
from ctsac_jax.config import ConfigError, CurriculumConfig

N, L = 1024, 6
LEN_OK, LEN_FAIL = (5, 21), (1, 13)  # iterations an episode lasts: success, failure
GPU = C.load("ctsac_gpu").curriculum  # windows of 1,024, newest level on its own too
PAPER = C.load("ctsac").curriculum  # Algorithm 1: windows of 100 over the stage's levels
MILLION = 1_000_000


def iterations_for(episodes, p):
    """Iterations that end at least `episodes` episodes at success p (10% to spare)."""
    mean_len = p * sum(LEN_OK) / 2 + (1 - p) * sum(LEN_FAIL) / 2 - 0.5
    return int(1.1 * episodes * mean_len / N) + 50


@functools.lru_cache(maxsize=None)
def simulator(cfg, iters):
    """run(key, p_level (6,), stage) -> the curriculum after `iters` iterations, the episodes
    ended, and the episodes ended when the stage first changed (-1: never)."""

    def draw(key, probs, p_level):
        k1, k2, k3, k4 = jax.random.split(key, 4)
        level = jax.random.categorical(k1, jnp.log(probs + 1e-30), shape=(N,)).astype(jnp.int32)
        ok = jax.random.uniform(k2, (N,)) < p_level[level]
        left = jnp.where(ok, jax.random.randint(k3, (N,), *LEN_OK),
                         jax.random.randint(k4, (N,), *LEN_FAIL))
        return level, ok, left

    def run(key, p_level, stage):
        cur = cur_mod.init(cfg, L, N).replace(stage=jnp.asarray(stage, jnp.int32))
        k0, key = jax.random.split(key)
        level, ok, left = draw(k0, cur_mod.level_probs(cur, cfg.mode, L), p_level)

        def step(carry, k):
            cur, level, ok, left, episodes, at = carry
            left = left - 1
            ended = left == 0
            probs = cur_mod.level_probs(cur, cfg.mode, L)  # the stage before this update
            cur, switched = cur_mod.update(cur, ended, ok, cfg, L, level=level)
            episodes = episodes + ended.sum()
            at = jnp.where(switched & (at < 0), episodes, at)
            lv, o, n = draw(k, probs, p_level)
            return (cur, jnp.where(ended, lv, level), jnp.where(ended, o, ok),
                    jnp.where(ended, n, left), episodes, at), None

        carry = (cur, level, ok, left, jnp.zeros((), jnp.int32), jnp.full((), -1, jnp.int32))
        (cur, *_, episodes, at), _ = jax.lax.scan(step, carry, jax.random.split(key, iters))
        return dict(cur=cur, episodes=episodes, switch_at=at)

    return jax.jit(run)


def simulate(cfg, p_level, stage=1, episodes=MILLION, seed=0):
    p_level = np.broadcast_to(np.asarray(p_level, np.float32), (L,))
    p_mix = float(np.dot(np.asarray(cur_mod.level_probs(
        cur_mod.init(cfg, L, 1).replace(stage=jnp.asarray(stage)), cfg.mode, L)), p_level))
    run = simulator(cfg, iterations_for(episodes, p_mix))
    out = jax.device_get(run(jax.random.PRNGKey(seed), jnp.asarray(p_level), stage))
    assert out["episodes"] >= episodes, out["episodes"]
    return out


def mixed(stage, p_level):
    i = np.arange(1, L + 1)
    w = np.where(i <= stage, i ** 2, 0.0)
    return float(np.dot(w / w.sum(), p_level))


def newest_case(j, p_new=0.6, p_old=0.99):
    return np.where(np.arange(L) < j - 1, p_old, p_new)


# ---- the test itself ------------------------------------------------------------------------
def test_log_tail_is_the_binomial_tail():
    tail = jax.jit(cur_mod.log_tail, static_argnums=3)
    for n in (0, 1, 30, 100, 405, 1024):
        for p in (0.05, 0.8, 0.95, 1.0):
            for x in sorted({0, 1, n // 2, int(0.8 * n), int(0.85 * n), int(0.9 * n), n}):
                ref = binom.logsf(x - 1, n, p) if x > 0 else 0.0
                got = float(tail(x, n, p, 1024))
                if ref > -80:
                    assert got == pytest.approx(ref, rel=1e-3, abs=3e-4), (n, p, x)
                else:
                    assert got < -70, (n, p, x, got, ref)


def _crit(n, beta, k, false_pass=0.01):
    """The fewest successes of n that pass the k-th test (scipy)."""
    d = false_pass / (k * (k + 1))
    return next(x for x in range(n + 2) if x > n or binom.sf(x - 1, n, beta) <= d)


def _one_robot(cur, cfg, outcomes, level=0):
    sw_any = False
    for o in outcomes:
        cur, sw = cur_mod.update(cur, jnp.ones(1, bool), jnp.asarray([o]), cfg, L,
                                 level=jnp.asarray([level]))
        sw_any |= bool(sw)
    return cur, sw_any


def test_each_fresh_window_is_tested_once_at_its_own_level():
    """Windows of 30 in a row, each tested once when complete, the k-th at
    false_pass / (k (k + 1)): 29/30 fails the first test (tail 0.0105 > 0.005), 30/30 passes
    the second (0.8^30 = 0.0012 <= 0.0017); a sliding window would have tested 29 times."""
    cfg = CurriculumConfig(window=30, min_episodes=30, beta=0.8)
    c1, c2 = _crit(30, 0.8, 1), _crit(30, 0.8, 2)
    assert (c1, c2) == (30, 30)
    cur = cur_mod.init(cfg, L, 1)
    cur, sw = _one_robot(cur, cfg, [False] + [True] * 28)
    assert not sw and int(cur.tests) == 0  # 29 ended: no window is complete
    cur, sw = _one_robot(cur, cfg, [True])  # 29 of 30
    assert not sw and int(cur.tests) == 1 and int(cur.block_n) == 30
    assert float(cur.block_rate) == pytest.approx(29 / 30)
    cur, sw = _one_robot(cur, cfg, [True] * 29)
    assert not sw and int(cur.tests) == 1, "a window is tested once, when complete"
    cur, sw = _one_robot(cur, cfg, [True])
    assert sw and int(cur.stage) == 2 and int(cur.tests) == 0 and int(cur.block_first) == 61


def test_thresholds_follow_the_exact_test():
    """At window 100 the k-th window passes from _crit(100, 0.8, k) successes on: 91, 92, ..."""
    cfg = CurriculumConfig(window=100, min_episodes=100, beta=0.8)
    cur = cur_mod.init(cfg, L, 100)
    for k in (1, 2, 3):
        c = _crit(100, 0.8, k)
        ok = jnp.arange(100) < c - 1  # one short
        cur, sw = cur_mod.update(cur, jnp.ones(100, bool), ok, cfg, L)
        assert not bool(sw) and int(cur.tests) == k and int(cur.block_n) == 100
    assert [_crit(100, 0.8, k) for k in (1, 2, 10, 100)] == [91, 92, 94, 97]
    cur, sw = cur_mod.update(cur, jnp.ones(100, bool), jnp.arange(100) < _crit(100, 0.8, 4),
                             cfg, L)
    assert bool(sw) and int(cur.stage) == 2


def test_windows_that_end_in_one_update_are_each_tested():
    """Windows of 40: 36/40 (tail 0.029) fails; 40/40 (0.8^40 = 1.3e-4) passes the k-th test
    while false_pass / (k (k + 1)) >= 1.3e-4, k <= 8."""
    cfg = CurriculumConfig(window=40, min_episodes=40, beta=0.8)
    cur = cur_mod.init(cfg, L, 120)
    cur, sw = cur_mod.update(cur, jnp.ones(120, bool), jnp.arange(120) % 10 != 0, cfg, L)
    assert not bool(sw) and int(cur.tests) == 3 and int(cur.block_first) == 120
    cur, sw = cur_mod.update(cur, jnp.ones(120, bool), jnp.ones(120, bool), cfg, L)
    assert bool(sw) and int(cur.stage) == 2 and float(cur.block_rate) == 1.0


def test_a_window_at_or_below_beta_closes_the_next_test():
    """The gate: a window is tested only if the window before it read above beta (the first of
    a stage always is), so windows tested while the policy is still learning do not raise the
    bar for later ones. 0/40 (tested, k = 1); 40/40 after it is not tested; the next 40/40 is
    the second test and passes (0.8^40 = 1.3e-4 <= 0.01 / 6)."""
    cfg = CurriculumConfig(window=40, min_episodes=40, beta=0.8)
    cur = cur_mod.init(cfg, L, 40)
    cur, sw = cur_mod.update(cur, jnp.ones(40, bool), jnp.zeros(40, bool), cfg, L)
    assert not bool(sw) and int(cur.tests) == 1 and not bool(cur.gate)
    cur, sw = cur_mod.update(cur, jnp.ones(40, bool), jnp.ones(40, bool), cfg, L)
    assert not bool(sw) and int(cur.tests) == 1 and bool(cur.gate)
    cur, sw = cur_mod.update(cur, jnp.ones(40, bool), jnp.ones(40, bool), cfg, L)
    assert bool(sw) and int(cur.stage) == 2 and bool(cur.gate)


def test_old_stage_episodes_stay_out_of_the_windows():
    cfg = CurriculumConfig(window=24, min_episodes=24, beta=0.8)
    cur = cur_mod.init(cfg, L, 24)
    cur, sw = cur_mod.update(cur, jnp.ones(24, bool), jnp.ones(24, bool), cfg, L)
    assert bool(sw), "24 of 24: tail 0.8^24 = 0.0047 <= 0.005"
    # the episodes that began in that update were drawn from stage 1: all fail, uncounted
    cur, _ = cur_mod.update(cur, jnp.ones(24, bool), jnp.zeros(24, bool), cfg, L)
    assert int(cur.tests) == 0 and int(cur.n_e) == 0
    cur, sw = cur_mod.update(cur, jnp.ones(24, bool), jnp.ones(24, bool), cfg, L)
    assert bool(sw) and int(cur.stage) == 3


@pytest.mark.parametrize("newest_level", [False, True])
def test_the_newest_level_passes_on_its_own(newest_level):
    """Stage 2, one window of 60: 30 level-1 successes and 28 of 30 on level 2. The window
    (58/60, tail 1e-4) passes; level 2 alone (28/30, tail 0.044) does not."""
    cfg = CurriculumConfig(window=60, min_episodes=60, beta=0.8, start_stage=2,
                           newest_level=newest_level)
    cur = cur_mod.init(cfg, L, 60)
    level = jnp.where(jnp.arange(60) < 30, 0, 1)
    ok = jnp.arange(60) < 58
    cur, sw = cur_mod.update(cur, jnp.ones(60, bool), ok, cfg, L, level=level)
    assert int(cur.block_n) == 60 and float(cur.block_rate) == pytest.approx(58 / 60)
    assert int(cur.block_newest_n) == 30 and float(cur.block_newest_rate) == pytest.approx(28 / 30)
    assert bool(sw) == (not newest_level) and int(cur.stage) == (2 if newest_level else 3)
    assert int(cur.tests) == (1 if newest_level else 0)  # counted afresh in a new stage


def test_the_last_stage_finishes_on_the_same_test_at_stop_rate():
    """Stage 6, window 200, stop_rate 0.95: 195/200 (tail 0.062) does not finish, 200/200
    (0.95^200 = 3.5e-5 <= 0.01 / 6) does; the stage stays 6."""
    cfg = CurriculumConfig(window=200, min_episodes=200, stop_rate=0.95, start_stage=6)
    cur = cur_mod.init(cfg, L, 200)
    cur, sw = cur_mod.update(cur, jnp.ones(200, bool), jnp.arange(200) >= 5, cfg, L,
                             level=jnp.full(200, 5))
    assert not bool(cur.finished) and int(cur.tests) == 1
    cur, sw = cur_mod.update(cur, jnp.ones(200, bool), jnp.ones(200, bool), cfg, L,
                             level=jnp.full(200, 5))
    assert bool(cur.finished) and int(cur.stage) == 6 and not bool(sw)


def test_the_newest_level_rule_needs_the_levels():
    cfg = CurriculumConfig(newest_level=True)
    with pytest.raises(ValueError, match="level"):
        cur_mod.update(cur_mod.init(cfg, L, 2), jnp.ones(2, bool), jnp.ones(2, bool), cfg, L)


def test_config_fields_are_checked():
    base = C.Config()
    for ov, field in (("curriculum.estimate=mean", "curriculum.estimate"),
                      ("curriculum.false_pass=0", "curriculum.false_pass"),
                      ("curriculum.false_pass=1", "curriculum.false_pass")):
        with pytest.raises(ConfigError, match=field):
            C.validate(C.apply_overrides(base, [ov]))
    # the smallest window whose 24 successes in a row can pass beta = 0.8 at 1%: 0.8^24 < 0.005
    small = ["curriculum.window=23", "curriculum.min_episodes=10"]
    with pytest.raises(ConfigError, match=r"curriculum.window: .*at least 24 episodes"):
        C.validate(C.apply_overrides(base, small))
    C.validate(C.apply_overrides(base, ["curriculum.window=24", "curriculum.min_episodes=10"]))
    C.validate(C.apply_overrides(base, small + ["curriculum.estimate=rate"]))
    with pytest.raises(ConfigError, match="beta must be below 1"):
        C.validate(C.apply_overrides(base, ["curriculum.beta=1"]))


def test_a_stop_test_that_cannot_pass_is_told():
    """At window 100 the sound test cannot show 0.95 (0.95^100 = 0.0059 > 0.005): the run says
    so; 0.948^100 = 0.0048 can pass; estimate="rate" has no such limit. configs/cpu.py can."""
    base = C.Config()
    note = C.stop_note(C.apply_overrides(base, ["curriculum.stop_rate=0.95"]))
    assert note and "window=100" in note and "p = 0.0059" in note and "at least 104" in note
    assert C.stop_note(C.apply_overrides(base, ["curriculum.stop_rate=0.948"])) is None
    assert C.stop_note(C.apply_overrides(base, ["curriculum.stop_rate=0.95",
                                                "curriculum.estimate=rate"])) is None
    assert C.stop_note(C.apply_overrides(base, ["curriculum.stop_rate=0.95",
                                                "curriculum.window=104"])) is None
    assert C.stop_note(C.load("cpu")) is None and C.stop_note(C.load("ctsac_gpu")) is None
    assert C.least_window(0.95, 0.01) == 104 and C.least_window(0.8, 0.01) == 24


def test_configs_choose_the_rules():
    assert (PAPER.estimate, PAPER.newest_level, PAPER.window, PAPER.beta) == (
        "bound", False, 100, 0.8)
    assert (GPU.estimate, GPU.newest_level, GPU.window, GPU.beta) == ("bound", True, 1024, 0.8)
    assert C.load("ctsac_gpu").train.num_envs == GPU.window == N
    assert CurriculumConfig().estimate == "bound" and not CurriculumConfig().newest_level


# ---- simulated outcome streams at 1,024 robots -------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name, cfg", [("gpu", GPU), ("paper", PAPER)])
def test_below_beta_does_not_advance(name, cfg):
    """True success 0.75 at beta 0.8: no advance in 10^6 episodes (curriculum.py: the chance
    of ever passing is below 1% at any length; at window 1,024 below 2e-10 for 10^6)."""
    out = simulate(cfg, 0.75)
    cur = out["cur"]
    assert int(cur.stage) == 1 and int(cur.switches) == 0, out
    windows = int(cur.block_first) // cfg.window
    assert windows >= 0.9 * MILLION / cfg.window, "the windows were complete"
    assert abs(float(cur.block_rate) - 0.75) < 0.15


@pytest.mark.slow
def test_the_original_rule_passes_below_beta_by_chance():
    """Why: the original point estimate (estimate="rate", window 100, from 30 episodes, tested
    every iteration) advances a policy at 0.75 within a few thousand episodes at 1,024 robots."""
    out = simulate(dataclasses.replace(PAPER, estimate="rate"), 0.75, episodes=50_000)
    assert 0 < out["switch_at"] < 50_000 and int(out["cur"].stage) > 1, out["switch_at"]


@pytest.mark.slow
def test_above_beta_advances():
    """True success 0.9: ctsac_gpu advances after at most 1,600 episodes in every seed
    (measured over 100 seeds: 1,351-1,444, median 1,397)."""
    run = jax.jit(jax.vmap(simulator(GPU, 40), in_axes=(0, None, None)))
    out = jax.device_get(run(jax.random.split(jax.random.PRNGKey(7), 16), jnp.full(L, 0.9), 1))
    at = out["switch_at"]
    assert (at > 0).all() and at.max() <= 1600, at


@pytest.mark.slow
def test_paper_window_advances_above_beta():
    """True success 0.9 under configs/ctsac.py's window of 100 (91/100 needed at the first
    test, 94 at the tenth): most streams advance within 2,500 episodes. Measured over 100
    seeds: median 1,398, 90 % within 1,840, 99 % within 20,415, 2 not within 280,000."""
    run = jax.jit(jax.vmap(simulator(PAPER, 60), in_axes=(0, None, None)))
    out = jax.device_get(run(jax.random.split(jax.random.PRNGKey(7), 20), jnp.full(L, 0.9), 1))
    at = out["switch_at"]
    assert ((at > 0) & (at <= 2500)).sum() >= 16, at


@pytest.mark.slow
@pytest.mark.parametrize("j, p_new", [(3, 0.6), (5, 0.6), (5, 0.75)])
def test_a_newest_level_below_beta_holds_the_gpu_default(j, p_new):
    """Levels 1..j-1 at 0.99, level j below beta: ctsac_gpu does not advance in 10^6
    episodes, though the window of all the stage's levels reads 0.739 (j = 3, level 3 at 0.6:
    the GPU run's stage 3), 0.813 or 0.881 (j = 5, level 5 at 0.6 or 0.75)."""
    p = newest_case(j, p_new)
    out = simulate(GPU, p, stage=j)
    cur = out["cur"]
    assert int(cur.stage) == j and int(cur.switches) == 0, out
    assert abs(float(cur.block_newest_rate) - p_new) < 0.08
    assert abs(float(cur.block_rate) - mixed(j, p)) < 0.05


@pytest.mark.slow
def test_the_paper_rule_goes_by_the_mixed_rate():
    """Without the newest-level rule (configs/ctsac.py's rule, here also at ctsac_gpu's
    window), a newest level below beta holds the stage only while the mixed rate is not well
    above beta: level 3 at 0.6 under levels 1-2 at 0.99 (mixed 0.739) holds it for 10^6
    episodes; level 5 at 0.75 under levels 1-4 at 0.99 (mixed 0.881, 6 standard deviations of
    a 1,024-episode window above beta) passes on the stage's first window."""
    paper_gpu = dataclasses.replace(GPU, newest_level=False)
    for cfg in (PAPER, paper_gpu):
        out = simulate(cfg, newest_case(3), stage=3)
        assert int(out["cur"].switches) == 0, (cfg, out)
    out = simulate(paper_gpu, newest_case(5, 0.75), stage=5, episodes=5_000)
    assert 0 < out["switch_at"] <= 1600 and int(out["cur"].stage) == 6, out


# ---- through the trainer ------------------------------------------------------------------------
@pytest.mark.slow
def test_the_trainer_logs_each_episode_with_its_level(tmp_path):
    """The trainer hands the curriculum the level of each episode that ended (the env's
    metrics, measured before its reset): the outcomes the curriculum holds, per level, are the
    chunks' level_episodes and level_success. Stage 2 of the review curriculum (levels 1 and
    2 drawn 1:4), ctsac_gpu's newest-level rule, episodes of at most 10 steps, no
    learning. The goal radius of 1.6 m lets some of them succeed; the worlds are the smoke
    config's own (the CLI tests' stored bank), since a bank built at another goal radius is six
    more world-generator programs to compile (docs/BENCHMARKS.md, the suite's time)."""
    from ctsac_jax.bank_store import load_or_build
    from ctsac_jax.trainer import Trainer, bank_key

    smoke = C.load("smoke")
    cfg = C.validate(C.apply_overrides(smoke, [
        f"train.run_dir={tmp_path}", "curriculum.start_stage=2", "curriculum.window=300",
        "curriculum.newest_level=true", "env.max_steps=10,10,10,10,10,10",
        "env.goal_radius=1.6", "agent.network=mlp", "agent.critic_network=mlp",
        "train.grad_steps=0"]))
    tr = Trainer(cfg, bank=load_or_build(bank_key(smoke), smoke.env)[0])
    ts = tr.init(jax.random.PRNGKey(0))
    chunk = tr.jit_chunk()
    eps, ok = np.zeros(L), np.zeros(L)
    for _ in range(10):
        ts, st = chunk(ts, tr.bank)
        st = jax.device_get(st)
        eps += st["level_episodes"]
        ok += st["level_success"]
    cur = jax.device_get(ts.cur)
    held = cur.ring_ticket >= 0
    assert held.sum() == eps.sum() < len(held), "every ended episode is in the ring"
    assert int(cur.stage) == 2 and eps[0] > 0 and eps[1] > eps[0] and eps[2:].sum() == 0, eps
    np.testing.assert_array_equal(np.bincount(cur.ring_level[held], minlength=L), eps)
    np.testing.assert_array_equal(
        np.bincount(cur.ring_level[held & cur.ring_success], minlength=L), ok)
    assert 0 < ok.sum() < eps.sum()
