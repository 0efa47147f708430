"""NavEnv: brax interface, purity, auto-reset, collisions, metrics, realism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import numpy_ref
from envs.nav_env import EPISODE_METRICS, NavEnv
from envs.reward import TERMS, term_key

N = 32


@pytest.fixture(scope="module")
def env(cfg, bank):
    return NavEnv(cfg, bank)


@pytest.fixture(scope="module")
def fns(env):
    return jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


def test_brax_interface(env):
    from brax.envs.base import Env

    assert isinstance(env, Env)
    assert env.observation_size == env.cfg.n_segments + 4
    assert env.action_size == 2
    st = jax.jit(env.reset)(jax.random.PRNGKey(0))
    assert st.obs.shape == (env.observation_size,)
    st2 = jax.jit(env.step)(st, jnp.zeros(2))
    assert st2.obs.shape == st.obs.shape and st2.reward.shape == ()


def test_pure_and_deterministic(fns):
    reset, step = fns
    keys = jax.random.split(jax.random.PRNGKey(1), N)
    a = jnp.tile(jnp.array([0.3, 0.2]), (N, 1))
    s1 = step(reset(keys), a)
    s2 = step(reset(keys), a)
    assert jax.tree.all(jax.tree.map(lambda x, y: bool(jnp.all(x == y)), s1, s2))


def test_observation_normalised(fns, env):
    reset, step = fns
    st = reset(jax.random.split(jax.random.PRNGKey(2), N))
    d = env.cfg.n_segments
    for _ in range(20):
        st = step(st, jax.random.uniform(jax.random.PRNGKey(3), (N, 2), minval=-1, maxval=1))
        o = np.asarray(st.obs)
        assert np.all((o[:, :d] >= 0) & (o[:, :d] <= 1))
        assert np.all((o[:, d] >= 0) & (o[:, d] <= 1)) and np.all(np.abs(o[:, d + 1]) <= 1)
        assert np.all((o[:, d + 2] >= 0) & (o[:, d + 2] <= 1)) and np.all(np.abs(o[:, d + 3]) <= 1)


def test_never_inside_an_obstacle_without_the_episode_ending(cfg, bank, fns):
    reset, step = fns
    st = reset(jax.random.split(jax.random.PRNGKey(4), N))
    key = jax.random.PRNGKey(5)
    collisions = 0
    for _ in range(60):
        key, k = jax.random.split(key)
        prev = st
        act = jax.random.uniform(k, (N, 2), minval=-1, maxval=1).at[:, 0].set(1.0)
        st = step(st, act)
        done = np.asarray(st.done) > 0
        collisions += int(np.asarray(st.metrics["collision"]).sum())
        ps = st.pipeline_state
        for i in np.nonzero(~done)[0]:
            occ = np.asarray(bank.occ[int(ps.world[i])])
            dist = numpy_ref.body_distance(occ, cfg.cell_size, np.asarray(ps.robot.pos[:, i]))
            assert dist >= cfg.robot_radius - 1e-5
            on = np.asarray(ps.dyn_on[i]) & (int(ps.t[i]) >= np.asarray(ps.dyn_appear[i]))
            gaps = np.linalg.norm(np.asarray(ps.dyn_pos[i]) - np.asarray(ps.robot.pos[:, i]),
                                  axis=-1) - np.asarray(ps.dyn_rad[i])
            assert np.all(gaps[on] >= cfg.robot_radius - 1e-5)
        del prev
    assert collisions > 0, "full speed with random turns must hit something"


def test_auto_reset_draws_new_worlds_and_respects_level_probs(env, fns):
    reset, step = fns
    probs = jnp.zeros(6).at[3].set(1.0)
    st = reset(jax.random.split(jax.random.PRNGKey(6), N))
    st = st.replace(info=dict(st.info, level_probs=jnp.tile(probs, (N, 1))))
    starts = set()
    for _ in range(120):
        st = step(st, jnp.tile(jnp.array([1.0, 0.0]), (N, 1)))
        d = np.asarray(st.done) > 0
        ps = st.pipeline_state
        for i in np.nonzero(d)[0]:
            assert int(ps.level[i]) == 3
            assert int(ps.t[i]) == 0
            starts.add((int(ps.world[i]), float(ps.robot.x[i])))
    assert len(starts) > 3, "each reset draws a new world/start, not a replay of the first"


def test_metrics_contain_terms_and_sum_to_reward(fns):
    reset, step = fns
    st = step(reset(jax.random.split(jax.random.PRNGKey(7), N)), jnp.zeros((N, 2)))
    for k in EPISODE_METRICS + tuple(term_key(t) for t in TERMS):
        assert k in st.metrics
    total = sum(st.metrics[term_key(k)] for k in TERMS)
    np.testing.assert_allclose(np.asarray(total), np.asarray(st.reward), rtol=1e-5, atol=1e-5)


def test_episode_ends_with_exactly_one_outcome(fns):
    reset, step = fns
    st = reset(jax.random.split(jax.random.PRNGKey(8), N))
    seen = 0
    for _ in range(80):
        st = step(st, jnp.tile(jnp.array([1.0, 0.3]), (N, 1)))
        d = np.asarray(st.done) > 0
        m = {k: np.asarray(v) for k, v in st.metrics.items()}
        outcome = m["success"] + m["collision"] + m["timeout"]
        assert np.all(outcome[d] == 1) and np.all(outcome[~d] == 0)
        assert np.all(np.asarray(st.info["first"])[d] == 1)
        seen += d.sum()
    assert seen > 0


def test_timeout_and_truncation(cfg, bank):
    env = NavEnv(cfg, bank, episode_steps=5)
    st = env.reset(jax.random.PRNGKey(9))
    step = jax.jit(env.step)
    for i in range(5):
        st = step(st, jnp.array([-1.0, 0.0]))  # stand still
    assert float(st.done) == 1 and float(st.metrics["timeout"]) == 1
    assert float(st.info["truncation"]) == 1 and float(st.metrics["episode_length"]) == 5


def test_goal_reached_gives_lambda1(cfg, bank):
    """Nothing to collide with (no walls, no discs) and the goal just ahead: the step reaches
    it, ends the episode and pays exactly lambda1, no shaping terms."""
    empty = bank.replace(occ=jnp.zeros_like(bank.occ))
    env = NavEnv(cfg, empty)
    st = env.reset(jax.random.PRNGKey(10))
    s = st.pipeline_state
    s = s.replace(robot=s.robot.replace(x=jnp.float32(10.0), y=jnp.float32(10.0)),
                  dyn_on=jnp.zeros_like(s.dyn_on))
    ahead = s.robot.pos + 0.3 * jnp.array([jnp.cos(s.robot.theta), jnp.sin(s.robot.theta)])
    st = st.replace(pipeline_state=s.replace(goal=ahead))
    st = env.step(st, jnp.array([1.0, 0.0]))
    m = st.metrics
    assert float(m["collision"]) == 0 and float(m["success"]) == 1 and float(st.done) == 1
    assert float(st.reward) == cfg.lambda1 == float(m[term_key("goal")])
    assert all(float(m[term_key(k)]) == 0 for k in TERMS if k != "goal")


def test_a_collision_step_reports_the_term_and_the_outcome_apart(cfg, bank):
    """metrics["reward/collision"] is the term (-lambda2), metrics["collision"] the outcome (1),
    and the terms still sum to the reward on the collision step (the outcome once overwrote
    the term's key, so the logged reward/collision was the collision rate)."""
    c = cfg.replace(action_delay=(0, 0), velocity_lag=(0.0, 0.0), slip=(0.0, 0.0))
    env = NavEnv(c, bank)
    st = env.reset(jax.random.PRNGKey(12))
    s = st.pipeline_state
    # at full speed towards the border wall (0.2 m thick), 0.05 m from it: the step hits it
    s = s.replace(robot=s.robot.replace(x=jnp.float32(0.45), y=jnp.float32(10.0),
                                        theta=jnp.float32(np.pi), v=jnp.float32(1.0)),
                  dyn_on=jnp.zeros_like(s.dyn_on))
    st = env.step(st.replace(pipeline_state=s), jnp.array([1.0, 0.0]))
    m = st.metrics
    assert float(m["collision"]) == 1 and float(st.done) == 1
    assert float(m[term_key("collision")]) == -cfg.lambda2 == float(st.reward)
    total = sum(float(m[term_key(k)]) for k in TERMS)
    assert total == float(st.reward)


def test_observation_and_action_delay(cfg, bank):
    c = cfg.replace(obs_delay=(2, 2), action_delay=(0, 0), range_noise_std=(0.0, 0.0),
                    beam_dropout=(0.0, 0.0))
    env = NavEnv(c, bank, episode_steps=1000)
    step = jax.jit(lambda s, a: env.step_with(bank, s, a, auto_reset=False))
    st = env.reset(jax.random.PRNGKey(11))
    newest = []
    for _ in range(4):
        st = step(st, jnp.array([0.0, 0.5]))
        newest.append(np.asarray(st.pipeline_state.obs_buf[0]))
    np.testing.assert_allclose(np.asarray(st.obs), newest[-3])
    c2 = cfg.replace(action_delay=(1, 1), obs_delay=(0, 0))
    env2 = NavEnv(c2, bank, episode_steps=1000)
    st = env2.reset(jax.random.PRNGKey(11))
    st = env2.step_with(bank, st, jnp.array([1.0, 1.0]), auto_reset=False)
    assert float(st.pipeline_state.robot.v) == 0.0  # the first command is still in flight
    st = env2.step_with(bank, st, jnp.array([1.0, 1.0]), auto_reset=False)
    assert float(st.pipeline_state.robot.v) > 0.0


def test_last_action_in_the_observation_is_not_delayed(cfg, bank):
    """env.obs_last_action: the observation ends with the action the policy output last (the
    stopped command (-1, 0) at a start), undelayed while the features lag two steps."""
    c = cfg.replace(obs_delay=(2, 2), action_delay=(1, 1), obs_last_action=True,
                    range_noise_std=(0.0, 0.0), beam_dropout=(0.0, 0.0))
    env = NavEnv(c, bank, episode_steps=1000)
    assert env.observation_size == c.n_segments + 6
    step = jax.jit(lambda s, a: env.step_with(bank, s, a, auto_reset=False))
    st = env.reset(jax.random.PRNGKey(11))
    np.testing.assert_array_equal(np.asarray(st.obs[-2:]), [-1.0, 0.0])
    newest = []
    acts = [jnp.array([0.2, 0.5]), jnp.array([-0.3, 0.1]), jnp.array([0.9, -0.7]),
            jnp.array([0.4, 0.4])]
    for a in acts:
        st = step(st, a)
        newest.append(np.asarray(st.pipeline_state.obs_buf[0]))
        np.testing.assert_array_equal(np.asarray(st.obs[-2:]), np.asarray(a))
    np.testing.assert_allclose(np.asarray(st.obs[:-2]), newest[-3])
    # a new episode after an auto-reset starts from the stopped command again
    ended = st.replace(pipeline_state=st.pipeline_state.replace(t=jnp.int32(999)))
    st = jax.jit(lambda s, a: env.step_with(bank, s, a))(ended, jnp.array([0.5, 0.5]))
    assert float(st.done) == 1
    np.testing.assert_array_equal(np.asarray(st.obs[-2:]), [-1.0, 0.0])


def test_progress_memory_against_numpy(cfg, bank):
    """env.obs_progress_memory: after the goal angle, the retreat from the episode's closest
    approach to the goal and the steps since it fell, recomputed in NumPy from the robot's
    positions; driving away from the goal raises both, a new episode starts at (0, 0)."""
    c = cfg.replace(obs_progress_memory=True, progress_memory_steps=7, obs_delay=(0, 0),
                    action_delay=(0, 0), range_noise_std=(0.0, 0.0), beam_dropout=(0.0, 0.0))
    env = NavEnv(c, bank, episode_steps=1000)
    assert env.observation_size == c.n_segments + 6
    step = jax.jit(lambda s, a: env.step_with(bank, s, a, auto_reset=False))
    st = env.reset(jax.random.PRNGKey(5))
    np.testing.assert_array_equal(np.asarray(st.obs[-2:]), [0.0, 0.0])
    goal = np.asarray(st.pipeline_state.goal, np.float64)
    pos = lambda st: np.array([float(st.pipeline_state.robot.x),  # noqa: E731
                               float(st.pipeline_state.robot.y)])
    best, since = np.linalg.norm(goal - pos(st)), 0
    rng = np.random.default_rng(0)
    seen_back, seen_since = 0.0, 0.0
    for i in range(40):
        st = step(st, jnp.asarray(rng.uniform(-1, 1, 2), jnp.float32))
        if float(st.done):
            break
        d = np.linalg.norm(goal - pos(st))
        since = 0 if d < best else since + 1
        best = min(best, d)
        want = [min(d - best, c.goal_dist_clip) / c.goal_dist_scale,
                min(since, c.progress_memory_steps) / c.progress_memory_steps]
        np.testing.assert_allclose(np.asarray(st.obs[-2:]), want, atol=2e-6)
        seen_back, seen_since = max(seen_back, want[0]), max(seen_since, want[1])
    assert i >= 20 and seen_back > 0.005 and seen_since == 1.0  # both moved, the clip reached
    ended = st.replace(pipeline_state=st.pipeline_state.replace(t=jnp.int32(999)))
    st = jax.jit(lambda s, a: env.step_with(bank, s, a))(ended, jnp.array([0.5, 0.5]))
    assert float(st.done) == 1
    np.testing.assert_array_equal(np.asarray(st.obs[-2:]), [0.0, 0.0])
    # held back with the rest of the features under an observation delay
    cd = c.replace(obs_delay=(2, 2))
    envd = NavEnv(cd, bank, episode_steps=1000)
    std = envd.reset(jax.random.PRNGKey(5))
    stepd = jax.jit(lambda s, a: envd.step_with(bank, s, a, auto_reset=False))
    newest = []
    for a in ([-1.0, 1.0], [0.5, -1.0], [1.0, 0.3]):
        std = stepd(std, jnp.asarray(a))
        newest.append(np.asarray(std.pipeline_state.obs_buf[0]))
    np.testing.assert_array_equal(np.asarray(std.obs), newest[0])


def _visit_shares_numpy(c, pos, theta, stored):
    """env.obs_visit_memory recomputed in float64 from the positions stored so far."""
    kept = np.asarray(stored[-c.visit_slots:], np.float64).reshape(-1, 2)
    rel = kept - pos
    r = np.hypot(rel[:, 0], rel[:, 1])
    S = c.visit_sectors
    bearing = np.arctan2(rel[:, 1], rel[:, 0]) - theta
    sector = np.floor(np.mod(bearing + np.pi / S, 2 * np.pi) / (2 * np.pi / S)).astype(int)
    ring = (r >= c.visit_near) & (r < c.visit_radius)
    out = [np.sum(r < c.visit_near)] + [np.sum(ring & (sector == j)) for j in range(S)]
    return np.asarray(out, np.float64) / c.visit_slots


def test_visit_memory_against_numpy(cfg, bank):
    """env.obs_visit_memory: after the goal tail, the shares of the positions stored every
    visit_stride steps (the last visit_slots) near the robot and per sector of its frame,
    recomputed in NumPy over a random drive that wraps the ring; a new episode starts empty."""
    c = cfg.replace(obs_visit_memory=True, visit_stride=3, visit_slots=5, visit_sectors=8,
                    visit_near=0.3, visit_radius=3.0, obs_delay=(0, 0), action_delay=(0, 0),
                    range_noise_std=(0.0, 0.0), beam_dropout=(0.0, 0.0))
    env = NavEnv(c, bank, episode_steps=1000)
    assert env.observation_size == c.n_segments + 4 + 9
    step = jax.jit(lambda s, a: env.step_with(bank, s, a, auto_reset=False))
    st = env.reset(jax.random.PRNGKey(3))
    np.testing.assert_array_equal(np.asarray(st.obs[-9:]), np.zeros(9))
    rng = np.random.default_rng(1)
    stored, seen = [], np.zeros(9)
    for t in range(1, 46):
        st = step(st, jnp.asarray([rng.uniform(0.3, 1), rng.uniform(0.5, 1)], jnp.float32))
        if float(st.done):
            break
        rb = st.pipeline_state.robot
        pos, theta = np.array([float(rb.x), float(rb.y)]), float(rb.theta)
        if t % c.visit_stride == 0:
            stored.append(pos)
        want = _visit_shares_numpy(c, pos, theta, stored)
        np.testing.assert_allclose(np.asarray(st.obs[-9:]), want, atol=1e-6)
        seen = np.maximum(seen, want)
    assert t > 3 * c.visit_slots and len(stored) > c.visit_slots  # the ring wrapped
    assert seen[0] > 0 and np.count_nonzero(seen[1:]) >= 2  # near and several sectors
    ended = st.replace(pipeline_state=st.pipeline_state.replace(t=jnp.int32(999)))
    st = jax.jit(lambda s, a: env.step_with(bank, s, a))(ended, jnp.array([0.5, 0.5]))
    assert float(st.done) == 1
    np.testing.assert_array_equal(np.asarray(st.obs[-9:]), np.zeros(9))


def test_min_and_mean_features(cfg, bank):
    """env.lidar_features="min+mean": the d segment minima, then the d segment means of the
    same scan (normalised by max_range), then the usual tail."""
    c = cfg.replace(lidar_features="min+mean", range_noise_std=(0.0, 0.0),
                    beam_dropout=(0.0, 0.0), obs_delay=(0, 0))
    env = NavEnv(c, bank)
    assert env.observation_size == 2 * c.n_segments + 4
    st = jax.jit(env.reset)(jax.random.PRNGKey(13))
    clean, _ = env.scan(bank, st, jax.random.PRNGKey(0))
    r, ang, d = np.asarray(clean), lidar_angles(c), c.n_segments
    obs = np.asarray(st.obs)
    np.testing.assert_allclose(obs[:d] * c.max_range, numpy_ref.cluster(r, ang, d), rtol=1e-5)
    np.testing.assert_allclose(obs[d:2 * d] * c.max_range, numpy_ref.cluster_mean(r, ang, d),
                               rtol=1e-5)
    plain = NavEnv(c.replace(lidar_features="min"), bank)
    np.testing.assert_allclose(obs[2 * d:], np.asarray(jax.jit(plain.reset)(
        jax.random.PRNGKey(13)).obs[d:]), rtol=1e-6)


def lidar_angles(c):
    from envs.lidar import beam_angles

    return beam_angles(c.n_beams)


def test_realism_is_drawn_per_episode(cfg, fns):
    st = fns[0](jax.random.split(jax.random.PRNGKey(12), N))
    ps = st.pipeline_state
    for name, (lo, hi) in [("noise_std", cfg.range_noise_std), ("dropout", cfg.beam_dropout),
                           ("lag_tau", cfg.velocity_lag), ("slip", cfg.slip)]:
        v = np.asarray(getattr(ps, name))
        assert v.min() >= lo and v.max() <= hi and v.std() > 0
    assert set(np.asarray(ps.obs_delay).tolist()) <= set(range(cfg.obs_delay[0], cfg.obs_delay[1] + 1))


def test_bad_config_names_the_field(cfg):
    from envs.config import ConfigError

    with pytest.raises(ConfigError, match="n_segments"):
        cfg.replace(n_segments=30)
    with pytest.raises(ConfigError, match="n_beams"):
        cfg.replace(n_beams=16)
    with pytest.raises(ConfigError, match="obs_delay"):
        cfg.replace(obs_delay=(3, 1))


def _wander_reference(positions, cfg):
    """r_p at every step of one episode, from the positions after each step (t = 1, 2, ...):
    stored every wander_stride steps, the last wander_window kept, those stored fewer than
    wander_min_age steps before not counted (eq. 6-7 with the config's memory)."""
    stored, out = [], []
    for t, p in enumerate(positions, start=1):
        kept = stored[-cfg.wander_window:]
        out.append(sum(1 for ts, q in kept if t - ts >= cfg.wander_min_age
                       and abs(p[0] - q[0]) + abs(p[1] - q[1]) < cfg.wander_delta))
        if t % cfg.wander_stride == 0:
            stored.append((t, p))
    return np.array(out, np.float32)


@pytest.mark.parametrize("window", [64, 200])
def test_wandering_penalty_matches_numpy_over_a_900_step_episode(cfg, bank, window):
    """Circles, a stall and straight runs in an empty arena for 900 steps: the environment's
    r_p equals the reference at every step (with 64 slots the ring wraps at step 320)."""
    c = cfg.replace(wander_window=window)
    empty = bank.replace(occ=jnp.zeros_like(bank.occ))  # nothing to collide with
    env = NavEnv(c, empty, episode_steps=2000)
    st = env.reset(jax.random.PRNGKey(13))
    ps = st.pipeline_state
    st = st.replace(pipeline_state=ps.replace(
        robot=ps.robot.replace(x=jnp.float32(10.0), y=jnp.float32(10.0)),
        goal=jnp.array([100.0, 100.0]), dyn_on=jnp.zeros_like(ps.dyn_on)))
    plan = ([[-0.4, 0.5]] * 300 + [[-1.0, 0.0]] * 60 + [[0.0, 0.0]] * 60 + [[-0.4, -0.6]] * 300
            + [[-0.2, 0.0]] * 180)
    step = jax.jit(lambda s, a: env.step_with(empty, s, a, auto_reset=False))

    def body(s, a):
        s = step(s, a)
        return s, (s.pipeline_state.robot.pos, s.metrics["reward/wander"], s.done)

    _, (pos, wander, done) = jax.lax.scan(body, st, jnp.asarray(plan, jnp.float32))
    assert not np.any(np.asarray(done))
    got = -np.asarray(wander) / c.lambda6
    ref = _wander_reference([tuple(p) for p in np.asarray(pos, np.float64)], c)
    np.testing.assert_allclose(got, ref, atol=1e-4)
    assert ref[330:360].max() > 0, "the stall is counted"
    assert ref[:20].max() == 0 and ref.max() >= 5, "loops revisit, the first steps do not"


def _xy(robot):
    return np.stack([np.asarray(robot.x, float), np.asarray(robot.y, float)], -1)


def test_progress_term_and_goal_observation_match_numpy(cfg, bank):
    """60 auto-resetting steps of 32 robots over all six levels, with the progress term on and
    a goal-distance clip (4 m) and scale (3 m) that goals of every level cross: each step's
    progress term is lambda_progress x (distance before - distance after) of the episode that
    stepped (0 on its terminal step), and the observation's goal distance and angle are
    envs.numpy_ref.goal_features of the new state."""
    c = cfg.replace(lambda_progress=5.0, goal_dist_clip=4.0, goal_dist_scale=3.0,
                    obs_delay=(0, 0), action_delay=(0, 0))
    env = NavEnv(c, bank)
    reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    st = reset(jax.random.split(jax.random.PRNGKey(21), N))
    d = c.n_segments
    seen_far = seen_terminal = 0
    for t in range(60):
        ps = st.pipeline_state
        before = np.hypot(*(np.asarray(ps.goal, float) - _xy(ps.robot)).T)
        act = jax.random.uniform(jax.random.PRNGKey(100 + t), (N, 2), minval=-1, maxval=1)
        nxt = step(st, act.at[:, 0].set(0.8))
        done = np.asarray(nxt.done) > 0
        ended = done & (np.asarray(nxt.metrics["timeout"]) == 0)  # goal or collision
        # Where the episode went on, the new pose is the stepped one; at an end, the end pose
        # is gone (auto-reset), so only the term's zero is checked there.
        after = np.hypot(*(np.asarray(nxt.pipeline_state.goal, float)
                           - _xy(nxt.pipeline_state.robot)).T)
        prog = np.asarray(nxt.metrics["reward/progress"])
        np.testing.assert_allclose(prog[~done], 5.0 * (before - after)[~done], atol=2e-5)
        assert np.all(prog[ended] == 0.0)
        seen_terminal += ended.sum()
        nps = nxt.pipeline_state
        ref = np.array([numpy_ref.goal_features(c, _xy(nps.robot)[i],
                                                float(nps.robot.theta[i]),
                                                np.asarray(nps.goal[i], float))
                        for i in range(N)])
        got = np.asarray(nxt.obs)[:, d + 2:d + 4]
        np.testing.assert_allclose(got[:, 0], ref[:, 0], atol=2e-6)
        ang_err = np.abs(got[:, 1] - ref[:, 1])
        assert np.all(np.minimum(ang_err, 2 - ang_err) < 2e-6)  # [-1, 1) wraps at -1
        seen_far += (got[:, 0] == np.float32(4.0 / 3.0)).sum()
        st = nxt
    assert seen_far > 0 and (np.asarray(st.obs)[:, d + 2] < 4.0 / 3.0).any()
    assert seen_terminal > 0
