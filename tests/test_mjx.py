"""MJX physics check (envs/mjx_env.py, envs/mjx_scene.py, envs/boxes.py): motion, wall collision,
LiDAR against the grid ray caster, box merging, bad input. A 4 m x 4 m arena on the CPU; one
compiled rollout (reset, 30 control steps, both scans) serves the physics tests."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import boxes, mjx_scene
from envs.config import ConfigError, EnvConfig
from envs.worlds import bank_from_occupancy

CFG = EnvConfig(arena_size=4.0, pairs_per_world=8, range_noise_std=(0.0, 0.0),
                beam_dropout=(0.0, 0.0), obs_delay=(0, 0), action_delay=(0, 0), n_dynamic=0)
BORDER = 2  # cells, as envs.worlds.rasterise draws a 0.2 m border at 0.1 m cells
STEPS = 30


def _occupancy():
    g = CFG.grid_size
    occ = np.zeros((g, g), bool)
    occ[:BORDER], occ[-BORDER:], occ[:, :BORDER], occ[:, -BORDER:] = True, True, True, True
    occ[28:31, 12:28] = True  # a wall across the upper half
    occ[14:17, 6:9] = True  # a pillar left of the middle
    occ[23, 30:33] = True  # a thin bar
    return occ


# Robot 0 drives straight at half speed along y = 1; robot 1 drives at full speed into the east
# wall (its inner face at x = 3.8, so the body touches it at x = 3.6); robots 2-5 stand still
# at poses where the LiDAR sees walls, the pillar, the bar and corners at several headings.
PAIRS = [(0.8, 1.0, 3.3, 3.4), (2.8, 2.0, 0.6, 3.4), (1.0, 2.2, 3.3, 3.4), (3.2, 3.4, 0.6, 0.6),
         (2.0, 1.9, 0.6, 0.6), (0.6, 0.6, 3.3, 3.4)]
HEADINGS = [0.0, 0.0, 0.7, -2.4, 1.9, 3.0]
ACTIONS = [[0.0, 0.0], [1.0, 0.0]] + [[-1.0, 0.0]] * 4  # v = 0.5, 1.0, then 0 m/s


@pytest.fixture(scope="module")
def rollout():
    from envs.mjx_env import MjxNavEnv
    from envs.nav_env import NavEnv

    bank = bank_from_occupancy(CFG, _occupancy(), PAIRS, HEADINGS)
    env = MjxNavEnv(CFG, bank, episode_steps=1000)
    kin = NavEnv(CFG, env.bank)
    R = len(PAIRS)
    act = jnp.asarray(ACTIONS, jnp.float32)

    def run(bank, keys):
        st = jax.vmap(lambda k, w: env.reset_with(bank, k, world=w))(keys, jnp.arange(R))
        scan_key = jax.random.PRNGKey(0)
        mjx_r = jax.vmap(lambda s: env._scan(bank, s, scan_key)[0])(st.pipeline_state)
        grid_r = jax.vmap(lambda s: kin._scan(bank, s, scan_key)[0])(st.pipeline_state)

        def body(st, _):
            st = jax.vmap(lambda s, a: env.step_with(bank, s, a, auto_reset=False))(st, act)
            rb = st.pipeline_state.robot
            return st, dict(x=rb.x, y=rb.y, theta=rb.theta, v=rb.v, done=st.done,
                            collision=st.metrics["collision"])

        _, tr = jax.lax.scan(body, st, None, length=STEPS)
        return mjx_r, grid_r, tr

    mjx_r, grid_r, tr = jax.jit(run)(env.bank, jax.random.split(jax.random.PRNGKey(0), R))
    return env, np.asarray(mjx_r), np.asarray(grid_r), {k: np.asarray(v) for k, v in tr.items()}


@pytest.mark.slow
def test_straight_command_drives_straight_at_the_commanded_speed(rollout):
    _, _, _, tr = rollout
    x, y, th, v = tr["x"][:, 0], tr["y"][:, 0], tr["theta"][:, 0], tr["v"][:, 0]
    # Steady state: the last second, after the 2 m/s^2 ramp to 0.5 m/s (0.25 s) has settled.
    # Tolerance 2%: the soft wheel contacts shorten the rolling radius by about 0.4%.
    speed = (x[-1] - x[-11]) / (10 * CFG.dt)
    assert abs(speed - 0.5) < 0.01, speed
    assert np.all(np.abs(v[-10:] - 0.5) < 0.01), v[-10:]  # wheel odometry agrees
    assert np.all(np.abs(y - 1.0) < 0.005) and np.all(np.abs(th) < 0.005), (y, th)
    assert not tr["done"][:, 0].any()


@pytest.mark.slow
def test_robot_driven_into_a_wall_stops_there_and_is_a_collision(rollout):
    _, _, _, tr = rollout
    x, col, done = tr["x"][:, 1], tr["collision"][:, 1] > 0, tr["done"][:, 1] > 0
    contact = 3.8 - CFG.robot_radius  # body centre when the body sphere touches the wall
    assert col.any(), "driving into the wall was not reported as a collision"
    k = int(np.argmax(col))
    assert done[k] and not col[:k].any()
    assert contact - 0.1 <= x[k] <= contact + 0.01, x[k]  # within one step of the contact
    # It keeps pushing for the rest of the rollout: it neither passes into the wall nor moves.
    assert x.max() <= contact + 0.01, x.max()
    assert abs(x[-1] - x[k + 5]) < 0.005 and col[k:].all(), x[k:]


@pytest.mark.slow
def test_mjx_lidar_agrees_with_the_grid_ray_caster(rollout):
    _, mjx_r, grid_r, _ = rollout
    err = np.abs(mjx_r - grid_r)
    assert err.max() <= CFG.cell_size, err.max()  # the bound: within one cell
    # Boxes cover exactly the occupied cells: the ranges agree to float precision almost
    # everywhere (a beam grazing a box corner may differ by less than a cell).
    assert np.mean(err < 1e-3) > 0.99, np.mean(err < 1e-3)
    assert (mjx_r < CFG.max_range).mean() > 0.5  # most beams hit something in a 4 m arena


def test_box_merging_covers_exactly_the_occupied_cells_with_few_boxes():
    rng = np.random.default_rng(0)
    for _ in range(20):  # random grids: exact, disjoint cover
        occ = rng.random((int(rng.integers(1, 30)), int(rng.integers(1, 30)))) < 0.4
        r = boxes.merge_cells(occ)
        np.testing.assert_array_equal(boxes.paint(r, occ.shape), occ.astype(int))
    occ = _occupancy()
    r = boxes.merge_cells(occ)
    np.testing.assert_array_equal(boxes.paint(r, occ.shape), occ.astype(int))
    # Border (4) + wall + pillar + bar: one box each, against 400+ occupied cells.
    assert len(r) == 7, len(r)
    # In metres: a cell centre lies in some box exactly when its cell is occupied.
    b = mjx_scene.world_boxes(occ, CFG.cell_size)
    X, Y = np.meshgrid((np.arange(40) + 0.5) * 0.1, (np.arange(40) + 0.5) * 0.1)
    inside = ((np.abs(X[..., None] - b[:, 0]) < b[:, 2]) &
              (np.abs(Y[..., None] - b[:, 1]) < b[:, 3])).any(-1)
    np.testing.assert_array_equal(inside, occ)
    # Unused slots of the scene template wait below the floor, out of every ray's way.
    pos, size = mjx_scene.slot_arrays(b, 12, mjx_scene.RobotSpec())
    assert np.all(pos[7:, 2] < -1) and np.all(pos[:7, 2] > 0) and np.all(size[:7, 2] > 0.2)


def test_bad_input_gives_a_clear_error():
    from ctsac_jax import evaluate as E

    with pytest.raises(ValueError, match="non-empty 2-D"):
        boxes.merge_cells(np.zeros(5, bool))
    with pytest.raises(ConfigError, match="robot.physics_dt: must divide"):
        mjx_scene.validate_spec(mjx_scene.RobotSpec(physics_dt=0.003), CFG)
    with pytest.raises(ConfigError, match="robot.track"):
        mjx_scene.validate_spec(mjx_scene.RobotSpec(track=0.5), CFG)
    with pytest.raises(ConfigError, match="robot.kv: must be a finite number"):
        mjx_scene.validate_spec(mjx_scene.RobotSpec(kv=math.nan), CFG)
    with pytest.raises(ValueError, match="more than the scene's 2 slots"):
        mjx_scene.slot_arrays(np.zeros((3, 4)), 2, mjx_scene.RobotSpec())
    for argv, msg in ((["r", "--sim", "mjx", "--friction", "a,b"], "--friction: expected"),
                      (["r", "--sim", "mjx", "--motor-limit", "0"], "--motor-limit: every"),
                      (["r", "--sim", "mjx", "--planner", "far"], "checks trained policies"),
                      (["r", "--friction", "0.5"], "need --sim mjx")):
        with pytest.raises(SystemExit) as e:
            E.main(argv)
        assert e.value.code == 2, argv


def test_bad_input_message_reaches_the_user(capsys):
    from ctsac_jax import evaluate as E

    with pytest.raises(SystemExit):
        E.main(["r", "--sim", "mjx", "--friction", "-1"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.endswith("--friction: every value must be a finite number >= 0, got -1"), err


def test_mjx_runs_reuse_the_kinematic_draws_and_settings_tile_the_bank():
    from ctsac_jax import sim2sim
    from envs.mjx_env import make_bank, tile_physics

    W, C, R = 3, 4, 5
    worlds, keys = sim2sim.run_layout(W, C, R, seed=7)
    for w in range(W):  # the keys rollout.evaluate gives world w's runs, at every setting
        kin = np.asarray(jax.random.split(jax.random.fold_in(jax.random.PRNGKey(7), w), R))
        for c in range(C):
            idx = sim2sim.runs_of(C, R, w, c)
            np.testing.assert_array_equal(keys[idx], kin)
            assert np.all(worlds[idx] == w * C + c)
    bank = make_bank(bank_from_occupancy(CFG, _occupancy(), PAIRS[:2], HEADINGS[:2]), CFG,
                     mjx_scene.RobotSpec())
    tiled, combos = tile_physics(bank, [0.3, 1.0], [0.02, 1.5])
    assert combos == [(0.3, 0.02), (0.3, 1.5), (1.0, 0.02), (1.0, 1.5)]
    for w in range(2):
        for c, (mu, tau) in enumerate(combos):
            t = w * len(combos) + c
            assert float(tiled.friction[t]) == pytest.approx(mu)
            assert float(tiled.motor_limit[t]) == pytest.approx(tau)
            np.testing.assert_array_equal(tiled.pairs[t], bank.pairs[w])
            np.testing.assert_array_equal(tiled.box_pos[t], bank.box_pos[w])
    assert list(tiled.level_start) == [0, 4] and list(tiled.level_count) == [4, 4]
    with pytest.raises(ValueError, match="motor limit must be"):
        tile_physics(bank, [1.0], [0.0])


def test_side_by_side_table_and_plot(tmp_path):
    from ctsac_jax import rollout as R, sim2sim

    def entry(success, times):
        n = len(success)
        s = np.asarray(success, float)
        return R.summarize(dict(success=s, collision=1 - s, timeout=np.zeros(n),
                                steps=np.full(n, 10.0), path_length=np.ones(n),
                                time_to_goal=np.asarray(times, float) * s))

    kin = [entry([1, 1], [10, 10]), entry([1, 0], [20, 0])]
    var = [entry([1, 0], [12, 0]), entry([0, 0], [0, 0])]
    name = sim2sim.variant_name("p", 0.3, 0.02)
    res = dict(worlds=["A", "B"], methods={
        "p": dict(per_world=kin, overall=entry([1, 1, 1, 0], [10, 10, 20, 0])),
        name: dict(per_world=var, overall=entry([1, 0, 0, 0], [12, 0, 0, 0]), friction=0.3,
                   motor_limit=0.02)},
        sim2sim=[dict(policy="p", kinematic="p", variants=[name])])
    text = sim2sim.side_by_side(res)
    assert "| world | kinematic | MJX mu=0.3, tau=0.02 N m |" in text
    assert "| A | 1.00 / 10.0 | 0.50 / 24.0 |" in text  # SET = mean time / SR
    assert "| B | 0.50 / 40.0 | 0.00 / - |" in text
    sim2sim.plot(res, str(tmp_path / "s.png"))
    assert (tmp_path / "s.png").stat().st_size > 0
