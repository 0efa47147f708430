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
    ref = numpy_ref.reward(cfg, False, False, 0.7, 5.0, 0.4,
                           [(0.0, 0.0)] * 3, (0.1, 0.1))
    assert math.isclose(total, ref, rel_tol=1e-5)
    # Far from the goal r2 saturates at 1; far from obstacles r3 = 0; |w| = 0.5 is no turn.
    _, t = _r(cfg, w=0.5, d=25.0, min_l=1.0)
    assert t["turn"] == 0.0 and math.isclose(t["goal_proximity"], -0.2, rel_tol=1e-6) and t["obstacle"] == 0.0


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
