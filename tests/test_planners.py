"""Classical baselines: their pieces on known inputs, and whole episodes in the env where the
answer is known (a straight corridor, a U-shaped dead end facing the start)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctsac_jax.planners import (DWA, PLANNERS, FARPlanner, ObservedMap, RRTParams, grid_path,
                                rrt_star, run_episode)
from envs import lidar, numpy_ref
from envs.config import EnvConfig
from envs.nav_env import NavEnv
from envs.worlds import finish_world, rasterise, stack_bank

CLEAN = EnvConfig(range_noise_std=(0, 0), beam_dropout=(0, 0), obs_delay=(0, 0),
                  action_delay=(0, 0), velocity_lag=(0, 0), slip=(0, 0), n_dynamic=0,
                  pairs_per_world=8)


def _box(x0, y0, x1, y1):
    return [(x0 + x1) / 2, (y0 + y1) / 2, abs(x1 - x0) / 2, abs(y1 - y0) / 2, 0.0, 1.0]


# name, walls, start (x, y, heading), goal
CORRIDOR = ("corridor", [_box(3, 9.1, 17, 9.3), _box(3, 10.7, 17, 10.9)],
            (3.5, 10.0, 0.0), (16.5, 10.0))
# Arms 7 m long: from the start the LiDAR (6 m) cannot see the base, so the straight line
# through the opening looks free and the robot drives in before it learns the trap is closed.
U_TRAP = ("u-trap", [_box(8.3, 5, 8.5, 12), _box(11.5, 5, 11.7, 12), _box(8.3, 12, 11.7, 12.2)],
          (10.0, 3.5, math.pi / 2), (10.0, 15.0))


def _bank(cfg, layouts):
    """One world per layout with its single fixed start/goal pair (as build_test_bank)."""
    parts, headings = [], []
    for _, solid, start, goal in layouts:
        occ = rasterise(cfg, jnp.asarray(solid, jnp.float32), jnp.zeros((0, 4)),
                        jnp.zeros((0, 6)), jnp.zeros((0, 6)))
        pair = jnp.asarray([[start[0], start[1], goal[0], goal[1]]], jnp.float32)
        w = finish_world(jax.random.PRNGKey(0), cfg, occ, pair, (0.0, 1e9))
        assert bool(jnp.all(w["pairs"][0] == pair[0])), "start or goal not in reachable space"
        w["pairs"] = jnp.broadcast_to(pair, w["pairs"].shape)
        w["n_pairs"] = jnp.asarray(1, jnp.int32)
        w["n_dynamic"] = jnp.asarray(0, jnp.int32)
        parts.append({k: v[None] for k, v in w.items()})
        headings.append(start[2])
    return stack_bank(parts, headings=np.asarray(headings))


@pytest.fixture(scope="module")
def world_env():
    bank = _bank(CLEAN, [CORRIDOR, U_TRAP])
    return NavEnv(CLEAN, bank, episode_steps=600), bank


def _episode(world_env, name, world, steps=600):
    env, bank = world_env
    return run_episode(name, env, bank, world, jax.random.PRNGKey(3), steps, seed=0)


# ---- whole episodes ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_corridor_reaches_goal(world_env, name):
    r = _episode(world_env, name, 0)
    assert r["success"] and not r["collision"], r
    traj = r["trajectory"]
    assert np.linalg.norm(traj[-1] - np.array(CORRIDOR[3])) < CLEAN.goal_radius
    assert np.all(np.abs(traj[:, 1] - 10.0) < 0.5)  # stayed inside the corridor
    assert r["time_to_goal"] == pytest.approx(r["steps"] * CLEAN.dt)
    assert r["path_length"] == pytest.approx(np.linalg.norm(np.diff(traj, axis=0), axis=1).sum(),
                                             rel=1e-3)



@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_backs_out_of_u_trap(world_env, name):
    r = _episode(world_env, name, 1)
    traj = r["trajectory"]
    inside = (np.abs(traj[:, 0] - 10.0) < 1.5) & (traj[:, 1] > 6.0) & (traj[:, 1] < 12.0)
    assert inside.any(), "the robot never entered the trap: the test would not test backing out"
    assert r["success"] and not r["collision"], {k: r[k] for k in ("success", "collision",
                                                                   "timeout", "steps")}


def test_episode_stops_at_max_steps(world_env):
    r = _episode(world_env, "far", 0, steps=5)
    assert r["timeout"] and not r["success"] and r["steps"] == 5
    assert r["trajectory"].shape == (6, 2) and math.isnan(r["time_to_goal"])


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_planner_api_closed_loop_without_env(name):
    """cls(cfg, seed) / reset(goal) / act(pose, ranges, angles), driven by the NumPy reference
    ray caster and unicycle: through the only gap of a wall to a goal behind it, untouched."""
    c, n = CLEAN.cell_size, CLEAN.grid_size
    occ = np.zeros((n, n), bool)
    occ[:2], occ[-2:], occ[:, :2], occ[:, -2:] = True, True, True, True
    occ[:, 99:101] = True
    occ[150:162, 99:101] = False  # a 1.2 m gap, 10 m off the straight line
    angles = lidar.beam_angles(CLEAN.n_beams)
    planner = PLANNERS[name](CLEAN, 0)
    goal = np.array([15.0, 5.0])
    planner.reset(goal)
    x, y, th, v, w = 5.0, 5.0, 0.0, 0.0, 0.0
    for step in range(700):
        ranges = numpy_ref.raycast_aw(occ, c, (x, y), th + angles, CLEAN.max_range)
        vc, wc = planner.act((x, y, th, v, w), ranges, angles)
        x, y, th, v, w = numpy_ref.unicycle(x, y, th, v, w, vc, wc, CLEAN)
        assert numpy_ref.body_distance(occ, c, (x, y)) > CLEAN.robot_radius, (step, x, y)
        if math.hypot(x - goal[0], y - goal[1]) < CLEAN.goal_radius:
            break
    else:
        pytest.fail(f"no goal after 700 steps, at {(x, y)}")


# ---- pieces -----------------------------------------------------------------------------------
def test_dwa_respects_velocity_limits():
    rng = np.random.default_rng(0)
    for cfg in (CLEAN, CLEAN.replace(v_max=0.4, w_max=2.0)):
        dwa = DWA(cfg)
        for _ in range(100):
            pose = np.r_[rng.uniform(2, 18, 2), rng.uniform(-np.pi, np.pi)]
            vel = [rng.uniform(0, cfg.v_max), rng.uniform(-cfg.w_max, cfg.w_max)]
            obstacles = pose[:2] + rng.uniform(-2, 2, (rng.integers(0, 50), 2))
            v, w = dwa.act(pose, vel, rng.uniform(0, 20, 2), obstacles)
            assert 0.0 <= v <= cfg.v_max and -cfg.w_max <= w <= cfg.w_max


def test_dwa_stops_before_a_wall():
    """Driving at full speed at a wall across a carrot behind it, closed loop with the env's
    unicycle model: the robot must never come closer than its radius."""
    dwa = DWA(CLEAN)
    wall = np.stack([np.full(81, 12.0), np.linspace(6, 14, 81)], -1)
    x, y, th, v, w = 10.0, 10.0, 0.0, 1.0, 0.0
    closest = np.inf
    for _ in range(60):
        vc, wc = dwa.act((x, y, th), (v, w), (14.0, 10.0), wall, last_w=w)
        x, y, th, v, w = numpy_ref.unicycle(x, y, th, v, w, vc, wc, CLEAN)
        closest = min(closest, np.linalg.norm(wall - [x, y], axis=1).min())
    assert closest > CLEAN.robot_radius


def test_map_marks_beam_endpoints_only():
    m = ObservedMap(CLEAN)
    rng = np.random.default_rng(1)
    angles = lidar.beam_angles(CLEAN.n_beams)
    ranges = rng.uniform(0.3, CLEAN.max_range, angles.size)
    ranges[::3] = CLEAN.max_range  # no return
    pose = np.array([10.0, 10.0, 0.7])
    m.update(pose, ranges, angles)
    hit = ranges < CLEAN.max_range - 0.1
    a = pose[2] + angles[hit]
    ends = pose[:2] + (ranges[hit] + m.p.nudge)[:, None] * np.stack([np.cos(a), np.sin(a)], -1)
    expect = np.zeros_like(m.occupied)
    cells = np.floor(ends / CLEAN.cell_size).astype(int)
    expect[cells[:, 1], cells[:, 0]] = True
    assert np.array_equal(m.occupied, expect)


def test_map_of_true_scans_is_true_and_clears_moved_obstacles():
    c, n = CLEAN.cell_size, CLEAN.grid_size
    occ = np.zeros((n, n), bool)
    occ[:2], occ[-2:], occ[:, :2], occ[:, -2:] = True, True, True, True
    occ[60:140, 110:112] = True  # a wall 5 m ahead, within range
    blob = np.zeros_like(occ)
    blob[98:102, 88:92] = True  # a disc that will move away
    angles = lidar.beam_angles(CLEAN.n_beams)
    m = ObservedMap(CLEAN)
    pose = np.array([6.0, 10.0, 0.0])
    r = numpy_ref.raycast_aw(occ | blob, c, pose[:2], angles, CLEAN.max_range)
    m.update(pose, r, angles)
    assert m.occupied.any() and np.all((occ | blob)[m.occupied])
    assert m.occupied[blob].any()
    r = numpy_ref.raycast_aw(occ, c, pose[:2], angles, CLEAN.max_range)
    for _ in range(4):
        m.update(pose, r, angles)
    assert not m.occupied[blob].any()  # beams now pass where the disc was
    assert m.occupied[occ].sum() > 40 and np.all(occ[m.occupied])  # the wall stays


def _walled_grid(n=60, enclose_goal=False):
    occ = np.zeros((n, n), bool)
    occ[:, 30] = True
    occ[43:52, 30] = False  # a 0.9 m gap
    if enclose_goal:
        occ[10:21, 40] = occ[10:21, 50] = occ[10, 40:51] = occ[20, 40:51] = True
    return occ


def _inflated(occ, cells):
    from scipy import ndimage

    return ndimage.distance_transform_edt(~occ) <= cells


def test_grid_path_is_collision_free_and_fails_when_enclosed():
    occ = _walled_grid()
    blocked = _inflated(occ, 1)
    path = grid_path(blocked, (15, 10), (15, 45))
    assert path is not None and tuple(path[0]) == (15, 10) and tuple(path[-1]) == (15, 45)
    assert not blocked[path[:, 0], path[:, 1]].any()
    assert np.abs(np.diff(path, axis=0)).max() == 1  # 8-connected steps
    crossing = path[path[:, 1] == 30, 0]
    assert crossing.size and np.all((crossing >= 44) & (crossing <= 50))  # through the gap
    assert grid_path(_inflated(_walled_grid(enclose_goal=True), 1), (15, 10), (15, 45)) is None


def test_rrt_star_path_is_collision_free_and_fails_when_enclosed():
    cfg = CLEAN.replace(arena_size=6.0)
    for enclose in (False, True):
        m = ObservedMap(cfg)
        m.mark(_walled_grid(enclose_goal=enclose))
        free = lambda p, q: m.segments_free(p, q, 0.3)  # noqa: E731
        path = rrt_star(free, (1.0, 1.5), (4.5, 1.5), (0.2, 0.2), (5.8, 5.8),
                        np.random.default_rng(0), RRTParams(max_iter=800, refine_iter=200))
        if enclose:
            assert path is None
            continue
        assert path is not None
        assert np.allclose(path[0], (1.0, 1.5)) and np.allclose(path[-1], (4.5, 1.5))
        # check every segment densely against the true grid, not through segments_free
        t = np.linspace(0, 1, 200)[:, None]
        pts = np.concatenate([a + t * (b - a) for a, b in zip(path[:-1], path[1:])])
        truth = np.array([numpy_ref.body_distance(m.occupied, cfg.cell_size, p) for p in pts[::5]])
        assert truth.min() > cfg.robot_radius


def test_far_plan_none_when_goal_enclosed():
    far = FARPlanner(CLEAN)
    far.reset((15.0, 15.0))
    occ = np.zeros((CLEAN.grid_size,) * 2, bool)
    occ[130:171, 130] = occ[130:171, 170] = occ[130, 130:171] = occ[170, 130:171] = True
    far.map.mark(occ)
    assert far.plan(np.array([5.0, 5.0])) is None
    occ[149:152, 130] = False  # a 0.3 m hole: narrower than the robot
    far.map.mark(occ)
    for margin in (far.fp.inflate, far.fp.tight_inflate):
        far.r_plan = CLEAN.robot_radius + margin
        assert far.plan(np.array([5.0, 5.0])) is None
    occ[140:161, 130] = False  # a 2 m door
    far.map.mark(occ)
    path = far.plan(np.array([5.0, 5.0]))
    assert path is not None and np.allclose(path[-1], (15.0, 15.0))
    assert np.all(far.map.clearance_at(path[1:]) >= far.r_plan)
