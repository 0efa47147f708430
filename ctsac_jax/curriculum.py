"""Periodic-review curriculum (Algorithm 1, eq. 9), as a pytree that lives in the jitted loop.

Stage j holds levels 1..j; a reset draws level i with probability i^2 / sum_{k<=j} k^2
('review', CTSAC), only level j ('switch', C-TSAC), or only the final level ('none', TSAC).
The stage advances when the success over the stage's recent `window` episodes exceeds beta
(Algorithm 1); on the last stage success above `stop_rate` ends training. How "exceeds" is
decided is `estimate` (below).

Which episodes are "the recent ones" matters with many robots. With one robot, episodes end in
the order they start, and the last `window` to end are an unbiased sample. With thousands,
the first episodes to end after a stage switch are the short ones (quick collisions, close
goals), so a window of the last episodes to *end* is biased by episode length. Here every
episode gets a ticket when it starts; a window is a run of consecutive tickets of the stage
below the oldest episode of the stage still running, so it is a run of consecutive starts, all
finished: which episodes it holds does not depend on how they end. With one robot this is
exactly the original window. Episodes that began in an earlier stage are not counted.

When is a stage learned (issue 17)
----------------------------------
estimate="rate" is the original code's reading of Algorithm 1: the point estimate over the
last `window` episodes (from `min_episodes` on), tested after every iteration. With one robot
that is one test per episode; with 1,024 robots about 20 episodes end per iteration and the
window is tested every iteration, so a rate below beta passes by chance: a policy at 0.75 fills
30 episodes with >= 25 successes (rate above 0.8) with probability 0.20 and 100 with >= 81 with
probability 0.10, and it gets a fresh-enough draw every few iterations. Simulated at 1,024
robots (window 100, from 30, as configs/ctsac.py and ctsac_gpu.py had it): true success 0.75
advanced after 1,987 episodes and reached stage 6 within 10^6. It also mixes the
stage's levels: levels 1..j-1 near 1.0 carry a newest level far below beta (GPU run: level 3 at
0.4-0.6 when stage 4 came). Kept for comparison and for tests of the window's mechanics.

estimate="bound" (the default): the same success over the stage's recent episodes above beta,
decided so that a policy at or below beta does not pass by chance, at any number of robots:
- The stage's episodes, in ticket order, are cut into consecutive non-overlapping windows of
  `window` episodes (the first starts at the stage's first ticket). A window is complete when
  all its episodes have ended (if the outcome ring lost some, it holds the rest; fewer than
  `min_episodes` and it is not tested).
- A complete window is tested once, if the window before it read above beta (the original
  rule, on earlier, disjoint episodes; the stage's first window always is). The m-th test of
  the stage (m = 1, 2, ...) passes when the one-sided exact binomial test rejects
  "success <= beta" at level d_m = false_pass / (m (m + 1)):  P(X >= x | n, beta) <= d_m for
  x successes of n. That is the Clopper-Pearson lower confidence bound at confidence 1 - d_m
  lying above beta.
- One test: if every episode of the window succeeds with probability at most beta (given what
  came before it), X is stochastically below Binomial(n, beta) and the tail is increasing in
  p, so P(pass) <= d_m. Whether the window is tested depends only on earlier windows, so this
  holds for the m-th test whichever window it falls on. Repeated tests: by the union bound and
  sum_m d_m = false_pass * sum_m (1/m - 1/(m+1)) = false_pass, a stage whose success stays at
  or below beta passes, ever, however long it trains and however many robots fill the windows,
  with probability at most false_pass (0.01: 1 % per stage, <= 5 % over the five advances).
  The robots change how fast windows fill, never how many tests a policy gets per episode.
- The gate spends the tests where they matter: windows read while the policy is well below
  beta close it, so the margin a policy must clear when it first gets above beta is that of
  the first few tests, not of every window since the stage began.
- The arithmetic at beta = 0.8, false_pass = 0.01. Window 1,024 (configs/ctsac_gpu.py): the
  m-th test passes at a rate of at least 853/1024 = 0.833 (m = 1), 0.847 (10), 0.858 (100),
  0.868 (1,000). A policy at 0.75 (std 0.0135 over 1,024) passes the first test with
  probability 1e-10, and the 977 windows of 10^6 episodes together with less than 2e-10 (it
  rarely opens the gate at all: its window reads above 0.8 with probability 1e-4); a policy at
  0.9 passes the first test with probability 1 - 2e-11, at 0.85 with 0.94. Window 100
  (configs/ctsac.py, the original code's size): 91/100 at m = 1, 94 at 10, 97 at 100, 99 at
  1,000; a policy at 0.75 passes the first test with probability 4e-5; one at 0.9 passes the
  first with 0.45 and one of the first ten with 0.90, and if it fails those the bar keeps
  rising (0.6 % of stationary 0.9 streams fail the first 3,000 tests). A small window makes
  a sound test slow: it needs success well above beta. stop_rate 0.95 is never reached at
  window 100 (even 100/100 has tail 0.006 > d_1 = 0.005); at window 1,024 the first test
  needs 991/1024 = 0.968 (a policy at 0.975 passes it with probability 0.94).
- Simulated at 1,024 robots with random episode lengths (tests/test_curriculum_decision.py):
  true success 0.75 does not advance in 10^6 episodes; 0.9 advances after at most 1,444
  episodes (100 seeds; median 1,397) under configs/ctsac_gpu.py (the GPU default until 2026-12-24): its first window is the robots'
  first episodes, complete by when about 1,400 have ended. Under configs/ctsac.py's window of
  100 (100 seeds): median 1,398 episodes, 90 % within 1,840, 99 % within 20,415; 2 did not
  pass within 280,000 (the rising bar above).
- The price is a margin: a stage passes once its success is clearly above beta; the margin
  shrinks as 1 / sqrt(window) (about 3 standard deviations of the window's rate).

newest_level (ours; on in configs/ctsac_gpu.py, off in configs/ctsac.py): the window's
episodes of the stage's newest level (level j at stage j; its share is j^2 / sum k^2, 0.40 of
the window at stage 6) must pass the same test at the same d_m on their own (and read above the
threshold for the gate). The stage passes only if both pass, so whichever of the two is at or
below beta, P(pass) <= d_m: no extra budget. At window 1,024 the newest level holds 405-819
episodes (stages 6-2) and needs a rate of 0.852-0.836 at m = 1. In "rate" mode it is the newest
level's rate over the same sliding window.

The stop test on the last stage is the same with stop_rate in place of beta.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
from jax.scipy.special import gammaln, xlogy


@flax.struct.dataclass
class Curriculum:
    stage: jax.Array  # int32, 1-based
    ring_ticket: jax.Array  # (R,) int32 ticket whose outcome slot ticket % R holds, -1 = none
    ring_success: jax.Array  # (R,) bool
    ring_level: jax.Array  # (R,) int32 0-based level of that episode
    robot_ticket: jax.Array  # (N,) int32 ticket of each robot's running episode
    next_ticket: jax.Array  # int32 tickets issued so far
    stage_first: jax.Array  # int32 first ticket of the current stage
    count: jax.Array  # int32 episodes in the (sliding) window (<= window)
    rate: jax.Array  # float32 success rate over the sliding window
    n_e: jax.Array  # int32 episodes completed in this stage (eq. 8)
    finished: jax.Array  # bool: last stage passed stop_rate
    switches: jax.Array  # int32 stage changes so far
    # estimate="bound": the window under test and what the last test saw
    block_first: jax.Array  # int32 first ticket of the next window to test
    tests: jax.Array  # int32 windows tested in this stage (k - 1 for the next)
    block_n: jax.Array  # int32 episodes of the last tested window
    block_rate: jax.Array  # float32 its success rate
    block_newest_n: jax.Array  # int32 its episodes of the stage's newest level
    block_newest_rate: jax.Array  # float32 their success rate
    gate: jax.Array  # bool: the last complete window's rate was above the threshold


def ring_size(window: int, robots: int) -> int:
    """Outcomes kept: the window plus room for robots that cycle through many short episodes
    while one long episode holds the window back (16 each); if that is exceeded, the oldest
    outcomes of the window are lost and it holds fewer episodes, still unbiased."""
    return window + 16 * robots


def init(cfg, n_levels: int, robots: int) -> Curriculum:
    stage = n_levels if cfg.mode == "none" else cfg.start_stage
    i0 = jnp.zeros((), jnp.int32)
    f0 = jnp.zeros((), jnp.float32)
    R = ring_size(cfg.window, robots)
    return Curriculum(stage=jnp.asarray(stage, jnp.int32),
                      ring_ticket=jnp.full((R,), -1, jnp.int32), ring_success=jnp.zeros(R, bool),
                      ring_level=jnp.zeros(R, jnp.int32),
                      robot_ticket=jnp.arange(robots, dtype=jnp.int32),
                      next_ticket=jnp.asarray(robots, jnp.int32), stage_first=i0, count=i0,
                      rate=f0, n_e=i0, finished=jnp.zeros((), bool), switches=i0,
                      block_first=i0, tests=i0, block_n=i0, block_rate=f0, block_newest_n=i0,
                      block_newest_rate=f0, gate=jnp.ones((), bool))


def level_probs(cur: Curriculum, mode: str, n_levels: int):
    """p(i, j) of eq. 9 for the current stage j (0-based level index i-1)."""
    i = jnp.arange(1, n_levels + 1, dtype=jnp.float32)
    if mode == "review":
        w = jnp.where(i <= cur.stage, i ** 2, 0.0)
    else:  # switch: the current level; none: the stage is pinned to the final level
        w = (i == cur.stage).astype(jnp.float32)
    return w / w.sum()


def success_rate(cur: Curriculum):
    return cur.rate


def log_tail(x, n, p, n_max: int):
    """log P(X >= x) for X ~ Binomial(n, p), n <= n_max (static; x and n may be arrays of one
    shape): a log-sum-exp over the n_max + 1 possible counts, exact up to float32 rounding
    (about 1e-4 relative at n = 1,024). P = 1 (log 0) for x <= 0, including n = 0."""
    n = jnp.asarray(n, jnp.int32)[..., None]  # broadcasts over windows
    x = jnp.asarray(x, jnp.int32)[..., None]
    i = jnp.arange(n_max + 1, dtype=jnp.int32)
    log_fact = gammaln(jnp.arange(n_max + 1, dtype=jnp.float32) + 1)  # log i!, a table
    p = jnp.asarray(p, jnp.float32)
    m = jnp.clip(n - i, 0, n_max)
    logpmf = (log_fact[n] - log_fact[i] - log_fact[m] + xlogy(i.astype(jnp.float32), p)
              + xlogy(m.astype(jnp.float32), 1.0 - p))
    keep = (i >= x) & (i <= n)
    return jax.nn.logsumexp(jnp.where(keep, logpmf, -jnp.inf), axis=-1)


def passes(x, n, threshold, k, cfg):
    """The exact one-sided test of "success <= threshold" at d_k = false_pass / (k (k + 1)),
    rejected: x successes of n episodes in the k-th window (k >= 1) of the stage."""
    kf = jnp.asarray(k, jnp.float32)
    log_d = jnp.log(jnp.float32(cfg.false_pass)) - jnp.log(kf) - jnp.log1p(kf)
    return (n > 0) & (log_tail(x, n, threshold, cfg.window) <= log_d)


def update(cur: Curriculum, ended, success, cfg, n_levels: int, level=None):
    """Logs this iteration's ended episodes (ended, success: (N,) bool; level: (N,) int, the
    0-based level of each ended episode, needed by cfg.newest_level; every ended robot starts a
    new episode, drawn from the stage before this update); returns (curriculum, switched)."""
    R, W = cur.ring_ticket.shape[0], cfg.window
    if level is None:
        if cfg.newest_level:
            raise ValueError("curriculum.newest_level needs each ended episode's level")
        level = jnp.zeros(ended.shape, jnp.int32)
    in_stage = cur.robot_ticket >= cur.stage_first
    slot = jnp.where(ended, cur.robot_ticket % R, R)
    ring_ticket = cur.ring_ticket.at[slot].set(cur.robot_ticket, mode="drop")
    ring_success = cur.ring_success.at[slot].set(success, mode="drop")
    ring_level = cur.ring_level.at[slot].set(jnp.asarray(level, jnp.int32), mode="drop")
    n_e = cur.n_e + jnp.sum(ended & in_stage).astype(jnp.int32)
    # The new episodes get the next tickets, in robot order.
    rank = jnp.cumsum(ended) - 1
    robot_ticket = jnp.where(ended, cur.next_ticket + rank, cur.robot_ticket).astype(jnp.int32)
    next_ticket = cur.next_ticket + jnp.sum(ended).astype(jnp.int32)
    running = robot_ticket >= cur.stage_first
    oldest = jnp.min(jnp.where(running, robot_ticket, next_ticket))
    newest = ring_level == cur.stage - 1  # the stage's newest level (0-based)
    # The sliding window: the `window` latest consecutive starts of the stage, all ended.
    lo = jnp.maximum(cur.stage_first, oldest - W)
    win = (ring_ticket >= lo) & (ring_ticket < oldest)
    count = jnp.sum(win).astype(jnp.int32)
    rate = jnp.sum(win & ring_success) / jnp.maximum(count, 1)
    last = cur.stage >= n_levels
    threshold = jnp.where(last, cfg.stop_rate, cfg.beta)
    block = dict(block_first=cur.block_first, tests=cur.tests, block_n=cur.block_n,
                 block_rate=cur.block_rate, block_newest_n=cur.block_newest_n,
                 block_newest_rate=cur.block_newest_rate, gate=cur.gate)
    if cfg.estimate == "rate":
        passed = (count >= cfg.min_episodes) & (rate > threshold)
        if cfg.newest_level:
            n_new = jnp.sum(win & newest)
            rate_new = jnp.sum(win & newest & ring_success) / jnp.maximum(n_new, 1)
            passed &= (n_new > 0) & (rate_new > threshold)
    else:  # "bound": every window completed since the last update, each tested once, in order
        B = R // W + 1  # windows the ring can hold (static)
        done_w = jnp.clip((oldest - cur.block_first) // W, 0, B)  # windows all ended
        rel = ring_ticket - cur.block_first
        b = jnp.clip(rel // W, 0, B - 1)
        held = (rel >= 0) & (rel // W < done_w)
        cols = jnp.stack([held, held & ring_success, held & newest,
                          held & newest & ring_success], -1).astype(jnp.int32)
        n, x, n_new, x_new = jax.ops.segment_sum(cols, b, B).T  # per window
        # The gate: window i is tested if window i - 1 read above the threshold (the original
        # rule, on earlier episodes); the stage's first window always is.
        above = x > threshold * n
        if cfg.newest_level:
            above &= x_new > threshold * n_new
        gate = jnp.concatenate([cur.gate[None], above[:-1]])
        test = (jnp.arange(B) < done_w) & (n >= cfg.min_episodes) & gate
        k = cur.tests + jnp.cumsum(test)  # the k-th test of the stage, for each window

        def run_tests(_):
            ok = test & passes(x, n, threshold, k, cfg)
            if cfg.newest_level:
                ok &= passes(x_new, n_new, threshold, k, cfg)
            return ok

        # Most iterations complete no window: skip the B x (window + 1) terms of the tests.
        ok = jax.lax.cond(test.any(), run_tests, lambda _: jnp.zeros_like(test), None)
        passed = ok.any()
        # what the last test of this update saw: the window that passed, else the last tested
        shown = jnp.where(passed, jnp.argmax(ok), B - 1 - jnp.argmax(test[::-1]))
        any_test = test.any()
        f = lambda a, old: jnp.where(any_test, a[shown], old)  # noqa: E731
        block = dict(block_first=cur.block_first + done_w * W,
                     gate=jnp.where(done_w > 0, above[jnp.maximum(done_w - 1, 0)], cur.gate),
                     tests=cur.tests + jnp.sum(test).astype(jnp.int32),
                     block_n=f(n, cur.block_n),
                     block_rate=f(x / jnp.maximum(n, 1), cur.block_rate).astype(jnp.float32),
                     block_newest_n=f(n_new, cur.block_newest_n),
                     block_newest_rate=f(x_new / jnp.maximum(n_new, 1),
                                         cur.block_newest_rate).astype(jnp.float32))
    advance = passed & ~last & (cfg.mode != "none")
    done = passed & last
    z = jnp.zeros((), jnp.int32)
    block["block_first"] = jnp.where(advance, next_ticket, block["block_first"])
    block["tests"] = jnp.where(advance, z, block["tests"])
    block["gate"] = block["gate"] | advance
    cur = cur.replace(stage=cur.stage + advance.astype(jnp.int32), ring_ticket=ring_ticket,
                      ring_success=ring_success, ring_level=ring_level,
                      robot_ticket=robot_ticket, next_ticket=next_ticket,
                      stage_first=jnp.where(advance, next_ticket, cur.stage_first),
                      count=jnp.where(advance, z, count),
                      rate=jnp.where(advance, 0.0, rate).astype(jnp.float32),
                      n_e=jnp.where(advance, z, n_e), finished=cur.finished | done,
                      switches=cur.switches + advance, **block)
    return cur, advance


def temperature(cur: Curriculum, alpha0, decay: float):
    """Eq. 8: alpha = alpha0 / (1 + tau * n_e)."""
    return alpha0 / (1.0 + decay * cur.n_e.astype(jnp.float32))
