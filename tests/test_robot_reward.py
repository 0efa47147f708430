"""Unicycle dynamics and the reward terms against NumPy and hand-computed cases."""

import math

import jax.numpy as jnp
import numpy as np

from envs import numpy_ref, reward, robot
from envs.config import EnvConfig


def test_unicycle_matches_reference():
    cfg = EnvConfig()
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, y, th = rng.uniform(0, 10), rng.uniform(0, 10), rng.uniform(-3, 3)
        v, w = rng.uniform(0, 1), rng.uniform(-1, 1)
        vc, wc = rng.uniform(-0.5, 1.5), rng.uniform(-1.5, 1.5)
        lag, slip = rng.choice([0.0, 0.05, 0.3]), rng.choice([0.0, 0.1])
        r = robot.step(robot.Robot(*map(jnp.float32, (x, y, th, v, w))), vc, wc, lag, slip, cfg)
        ref = numpy_ref.unicycle(x, y, th, v, w, vc, wc, cfg, lag, slip)
        np.testing.assert_allclose([float(r.x), float(r.y), float(r.theta), float(r.v),
                                    float(r.w)], ref, atol=1e-5)
        assert 0 <= float(r.v) <= cfg.v_max and abs(float(r.w)) <= cfg.w_max


def test_action_mapping_is_affine():
    cfg = EnvConfig()
    assert robot.command(jnp.array([-1.0, -1.0]), cfg) == (0.0, -1.0)
    v, w = robot.command(jnp.array([1.0, 0.5]), cfg)
    assert float(v) == 1.0 and float(w) == 0.5
    v, _ = robot.command(jnp.array([0.0, 0.0]), cfg)
    assert float(v) == 0.5


def _r(cfg, reached=False, collided=False, w=0.0, d=5.0, min_l=3.0, rp=0.0):
    total, terms = reward.reward(cfg, jnp.array(reached), jnp.array(collided), jnp.float32(w),
                                 jnp.float32(d), jnp.float32(min_l), jnp.float32(rp))
    return float(total), {k: float(v) for k, v in terms.items()}


def test_reward_terms_hand_computed():
    cfg = EnvConfig()
    total, t = _r(cfg, reached=True)
    assert total == 120.0 and t["goal"] == 120.0 and t["step"] == 0.0
    total, t = _r(cfg, collided=True)
    assert total == -100.0 and t["collision"] == -100.0
    # Otherwise: d = 5 -> r2 = 0.5; min l = 0.4 -> r3 = 0.6; |w| = 0.7 -> r1 = 1; rp = 3.
    total, t = _r(cfg, w=0.7, d=5.0, min_l=0.4, rp=3.0)
    assert math.isclose(t["turn"], -0.125)
    assert math.isclose(t["goal_proximity"], -0.2 * 0.5, rel_tol=1e-6)
    assert math.isclose(t["obstacle"], -cfg.lambda5 * 0.6, rel_tol=1e-5)
    assert math.isclose(t["wander"], -0.2 * 3, rel_tol=1e-6)
    assert math.isclose(t["step"], -0.2, rel_tol=1e-6)
    assert math.isclose(total, sum(t.values()), rel_tol=1e-6)
    ref = _paper_reward(cfg, False, False, 0.7, 5.0, 0.4, (0.1, 0.1), [(0.0, 0.0)] * 3)
    assert math.isclose(total, ref, rel_tol=1e-5)
    # Far from the goal r2 saturates at 1; far from obstacles r3 = 0; |w| = 0.5 is no turn.
    _, t = _r(cfg, w=0.5, d=25.0, min_l=1.0)
    assert t["turn"] == 0.0 and math.isclose(t["goal_proximity"], -0.2, rel_tol=1e-6) and t["obstacle"] == 0.0


def _paper_reward(cfg, goal, collision, w_r, d_t, min_l, pos, stored):
    """The reward as the paper writes it (eq. 2-7), case by case, for one step; stored are
    the positions of the episode that r_p counts. One departure, the paper's own text's and
    the original code's: -lambda4 * r2, not +, so that the term pulls towards the goal."""
    if goal:  # eq. 2, first case
        return cfg.lambda1
    if collision:  # eq. 2, second case
        return -cfg.lambda2
    r1 = 1.0 if abs(w_r) > 0.5 else 0.0  # eq. 3
    r2 = d_t / 10.0 if d_t < 10.0 else 1.0  # eq. 4
    r3 = 1.0 - min_l if min_l < 1.0 else 0.0  # eq. 5
    # eq. 6-7 in float32, as the environment stores positions: at exactly delta the two agree
    # on which side of the strict < a distance falls.
    f = np.float32
    r_p = 0
    for x_i, y_i in stored:
        d_m = abs(f(pos[0]) - f(x_i)) + abs(f(pos[1]) - f(y_i))  # eq. 6
        r_p += 1 if d_m < f(cfg.wander_delta) else 0  # eq. 7
    return -cfg.lambda3 * r1 - cfg.lambda4 * r2 - cfg.lambda5 * r3 - cfg.lambda6 * r_p - cfg.lambda7


def test_reward_equals_the_papers_equations():
    """envs.reward (the terms, and r_p counted from the stored positions by wander_count)
    against eq. 2-7 written out above, on random steps and on every threshold: |w| = 0.5,
    d = 10 m, min l = 1 m, a stored position at exactly delta; goal and collision together
    pay lambda1 (eq. 2 lists the goal first)."""
    import jax

    cfg = EnvConfig()
    assert cfg.turn_threshold == 0.5  # the paper's 0.5 rad/s, which the reference writes out
    rng = np.random.default_rng(0)
    n, W = 600, 12
    goal, coll = rng.random(n) < 0.1, rng.random(n) < 0.1
    w = np.where(rng.random(n) < 0.2, rng.choice([-0.5, 0.5], n), rng.uniform(-1, 1, n))
    d = np.where(rng.random(n) < 0.2, 10.0, rng.uniform(0, 20, n))
    min_l = np.where(rng.random(n) < 0.2, 1.0, rng.uniform(0, 3, n))
    pos = rng.uniform(0, 2, (n, 2))
    # Stored positions near the robot, some within delta; robots at the origin have two at
    # exactly delta (not counted: eq. 7's < is strict) and one just inside.
    hist = pos[:, None] + rng.uniform(-0.6, 0.6, (n, W, 2))
    hist, pos, w, d, min_l = (np.asarray(a, np.float32) for a in (hist, pos, w, d, min_l))
    pos[:60] = 0.0
    hist[:60, :3] = [[0.4, 0.0], [0.2, 0.2], [np.nextafter(np.float32(0.4), 0), 0.0]]
    n_stored = np.where(np.arange(n) < 60, W, rng.integers(0, W + 1, n))
    # The distance before the step: the paper's reward ignores it (lambda_progress = 0).
    d_prev = (d + rng.uniform(-0.1, 0.1, n)).astype(np.float32)
    assert cfg.lambda_progress == 0.0

    def ours(g, c, w_, d_, m, p, h, k, dp):
        r_p = reward.wander_count(p, h, jnp.zeros(W, jnp.int32), k, 0, cfg.wander_delta, 0)
        return reward.reward(cfg, g, c, w_, d_, m, r_p, d_prev=dp)[0]

    got = np.asarray(jax.jit(jax.vmap(ours))(goal, coll, w, d, min_l, pos, hist, n_stored,
                                             d_prev))
    ref = [_paper_reward(cfg, goal[i], coll[i], float(w[i]), float(d[i]), float(min_l[i]),
                         pos[i].astype(float), hist[i, :n_stored[i]].astype(float))
           for i in range(n)]
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    assert len({round(r, 3) for r in ref}) > 100, "the draws reach many distinct rewards"


def test_reward_pulls_towards_goal():
    cfg = EnvConfig()
    near, _ = _r(cfg, d=1.0)
    far, _ = _r(cfg, d=8.0)
    assert near > far


def test_wander_count_uses_manhattan_valid_and_old_enough_entries():
    hist = jnp.array([[0.0, 0.0], [0.2, 0.1], [0.3, 0.3], [5.0, 5.0]])
    stored_at = jnp.array([5, 10, 15, 20])
    pos = jnp.array([0.0, 0.0])
    count = lambda n, t, age: float(reward.wander_count(pos, hist, stored_at, n, t, 0.4, age))  # noqa
    assert count(4, 100, 20) == 2.0  # 0 and 0.3; 0.6 is not < 0.4
    assert count(1, 100, 20) == 1.0
    assert count(4, 30, 20) == 2.0 and count(4, 29, 20) == 1.0  # stored at 10: 20 steps ago
    assert count(9, 100, 0) == 2.0  # a full ring: every slot is valid


def test_progress_term_against_numpy():
    """Our progress term (lambda_progress x metres gained, non-terminal steps only) and the
    paper's terms beside it, against envs.numpy_ref.reward, on random steps whose distance
    before the step lies up to 0.12 m either side of the distance after, at distances across
    the arena (0-28 m: r2 is flat beyond 10 m, the progress term is not)."""
    import jax

    cfg = EnvConfig(lambda_progress=5.0, lambda4=2.0)
    rng = np.random.default_rng(1)
    n, W = 500, 8
    goal, coll = rng.random(n) < 0.1, rng.random(n) < 0.1
    w = rng.uniform(-1, 1, n)
    d = rng.uniform(0, 28, n)
    d_prev = np.maximum(d + rng.uniform(-0.12, 0.12, n), 0)
    min_l = rng.uniform(0, 3, n)
    pos = rng.uniform(0, 2, (n, 2))
    hist = pos[:, None] + rng.uniform(-0.6, 0.6, (n, W, 2))
    hist, pos, w, d, d_prev, min_l = (np.asarray(a, np.float32)
                                      for a in (hist, pos, w, d, d_prev, min_l))

    def ours(g, c, w_, d_, m, p, h, dp):
        r_p = reward.wander_count(p, h, jnp.zeros(W, jnp.int32), W, 0, cfg.wander_delta, 0)
        return reward.reward(cfg, g, c, w_, d_, m, r_p, d_prev=dp)

    total, terms = jax.jit(jax.vmap(ours))(goal, coll, w, d, min_l, pos, hist, d_prev)
    ref = [numpy_ref.reward(cfg, goal[i], coll[i], float(w[i]), float(d[i]), float(min_l[i]),
                            hist[i].astype(float), pos[i].astype(float), float(d_prev[i]))
           for i in range(n)]
    np.testing.assert_allclose(np.asarray(total), ref, rtol=1e-5, atol=1e-5)
    gained = np.where(goal | coll, 0.0, 5.0 * (d_prev.astype(float) - d))
    np.testing.assert_allclose(np.asarray(terms["progress"]), gained, atol=1e-5)
    far = (d > 10) & ~goal & ~coll
    assert np.abs(np.asarray(terms["progress"])[far]).max() > 0.3  # a signal beyond 10 m
    np.testing.assert_allclose(np.asarray(terms["goal_proximity"])[far], -cfg.lambda4)


def test_progress_term_off_in_the_papers_config_on_in_the_gpu_default():
    from ctsac_jax import config as C

    assert C.load("ctsac").env.lambda_progress == 0.0
    assert C.load("ctsac_gpu").env.lambda_progress == 5.0
    _, t = _r(EnvConfig(), d=5.0)
    assert t["progress"] == 0.0


def test_progress_over_an_episode_telescopes():
    """Summed over an episode's non-terminal steps the term is lambda_progress x (d_start -
    d_end), whatever the path: potential-based at gamma = 1."""
    cfg = EnvConfig(lambda_progress=5.0)
    path = np.random.default_rng(2).uniform(0, 25, 40).astype(np.float32)
    got = sum(float(reward.reward(cfg, jnp.array(False), jnp.array(False), jnp.float32(0.0),
                                  jnp.float32(b), jnp.float32(3.0), jnp.float32(0.0),
                                  d_prev=jnp.float32(a))[1]["progress"])
              for a, b in zip(path[:-1], path[1:]))
    assert math.isclose(got, 5.0 * (float(path[0]) - float(path[-1])), rel_tol=1e-4, abs_tol=1e-3)
    # The weight is data (a sweep's traced value), not the config's constant.
    lam = dict(reward.weights(cfg), lambda_progress=jnp.float32(2.0))
    _, t = reward.reward(cfg, jnp.array(False), jnp.array(False), jnp.float32(0.0),
                         jnp.float32(4.0), jnp.float32(3.0), jnp.float32(0.0), lam,
                         d_prev=jnp.float32(4.5))
    assert math.isclose(float(t["progress"]), 1.0, rel_tol=1e-6)
