"""A world of the kinematic environment as a MuJoCo scene: merged wall boxes, a differential-drive
robot with two driven wheels and a ball caster, and a wheel velocity controller with a torque
limit. envs/mjx_env.py steps many of these robots in MJX.

Where the numbers come from:
  - from envs/config.py (so that a policy trained in the kinematic environment runs unchanged):
    body radius `robot_radius`, speed limits `v_max`, `w_max`, the command's acceleration
    limits `lin_acc_max`, `ang_acc_max`, the control period `dt`, the LiDAR;
  - TurtleBot3 Burger (ROBOTIS e-Manual): total mass about 1 kg, wheel radius 0.033 m, track
    (wheel separation) 0.160 m, one rear ball caster;
  - ours: mass split, centre of mass, caster position, wall height, LiDAR height, controller
    gain, torque limit default, physics step, solver iterations (each commented below).
The Burger's own limits (0.22 m/s, 2.84 rad/s) are not used: the policy commands up to `v_max`.

One scene template serves every world of a bank: it has `n_slots` wall boxes, and a world
fills the first ones with its boxes (envs/boxes.py) and parks the rest far below the floor, so
all worlds, floor frictions and torque limits share one compiled program (geom_pos, geom_size,
geom_friction and actuator_forcerange are data in an mjx.Model, not compile-time constants).

MJX limits this design works within (mujoco-mjx 3.17.0): no cylinder-box collisions (the body
and wheels are spheres), mjx.ray needs a material (walls have one), and the robot's own geoms
are kept out of its rays (only geom group 1, the walls, is cast against).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from envs import boxes as boxes_mod
from envs.config import ConfigError, EnvConfig

WALL_GROUP = 1  # geom group of the wall boxes: the only group the LiDAR casts against
# Contact bits: wheels and caster touch the floor only, the body touches the walls only.
_FLOOR_BITS, _BODY_BITS = 1, 2
PARK_DEPTH = 50.0  # m below the floor where unused wall slots wait (no ray or body reaches)


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """Physical parameters of the simulated robot and scene (SI units)."""

    # TurtleBot3 Burger: about 1 kg in all, 0.033 m wheels, 0.160 m track.
    chassis_mass: float = 0.9
    wheel_mass: float = 0.05
    wheel_radius: float = 0.033
    track: float = 0.16
    # (ours) centre of mass 5 cm behind the axle and 5 cm above the floor: the rear caster
    # carries half the weight, and braking at mu * g with mu <= 1 cannot tip the robot forward
    # (that needs a deceleration above g * 0.05 / 0.05).
    com_x: float = -0.05
    com_height: float = 0.05
    caster_x: float = -0.10  # (ours) Burger-like rear ball caster, frictionless
    # (ours) motor and controller, a PI wheel-speed loop as in a servo's firmware:
    # torque = clip(kv * e + ki * integral(e), +-motor_limit), e = target - wheel speed, the
    # integral clamped so that its torque stays within the limit (anti-windup). The P part is a
    # MuJoCo velocity actuator (integrated implicitly: stiff loops stay stable even when a wheel
    # spins free); the I part shifts its set point once per physics step (envs/mjx_env.py).
    # kv: the wheel's reflected inertia (m/2 * r^2 + wheel ~ 5.7e-4 kg m^2) over a 20 ms time
    # constant; ki: integral time kv / ki = 0.1 s, damping ratio about 1.1 on the ground. A P
    # loop alone left a 15% yaw-rate error in a 1 m/s, 1 rad/s turn (the wheels carry a steady
    # differential torque there). motor_limit: a Dynamixel XL430's stall torque, about 1.5 N m.
    kv: float = 0.03
    ki: float = 0.3
    motor_limit: float = 1.5
    floor_friction: float = 1.0  # sliding friction of wheel on floor (MuJoCo's default 1)
    # (ours) scene. The body is a sphere of radius env.robot_radius centred above the axle at
    # com_height: a vertical wall that spans that height is at the same distance from the
    # sphere as from the kinematic robot's disc, and a wall's push passes at the height of the
    # centre of mass (a sphere centred at the LiDAR's height made the robot climb the wall).
    # The sphere reaches below the floor; contact bits keep it off the floor.
    wall_height: float = 0.5
    lidar_height: float = 0.2  # the LiDAR, above the axle's midpoint, scans horizontally
    # (ours) 5 ms physics step: 20 per 0.1 s control step; MuJoCo's default contact time
    # constant (0.02 s) is then 4 steps, above the 2 it needs to stay stable.
    physics_dt: float = 0.005
    solver_iterations: int = 6  # (ours) Newton converges in a few; MJX pays for every one
    ls_iterations: int = 8

    def replace(self, **kw) -> "RobotSpec":
        return dataclasses.replace(self, **kw)


def substeps(spec: RobotSpec, cfg: EnvConfig) -> int:
    return int(round(cfg.dt / spec.physics_dt))


def validate_spec(spec: RobotSpec, cfg: EnvConfig) -> RobotSpec:
    """Checks the spec against itself and the env config; ConfigError names the field."""

    def need(cond, field, msg):
        if not cond:
            raise ConfigError(f"robot.{field}: {msg}, got {getattr(spec, field)!r}")

    for f in dataclasses.fields(spec):
        v = getattr(spec, f.name)
        need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
             f.name, "must be a finite number")
    for name in ("chassis_mass", "wheel_mass", "wheel_radius", "track", "kv", "ki", "motor_limit",
                 "wall_height", "lidar_height", "physics_dt", "com_height"):
        need(getattr(spec, name) > 0, name, "must be positive")
    need(spec.floor_friction >= 0, "floor_friction", "must be >= 0")
    need(spec.track / 2 + spec.wheel_radius < cfg.robot_radius, "track",
         f"the wheels must lie inside the body (track / 2 + wheel_radius < env.robot_radius = "
         f"{cfg.robot_radius})")
    need(abs(spec.caster_x) + spec.wheel_radius < cfg.robot_radius, "caster_x",
         "the caster must lie inside the body")
    need(spec.caster_x < spec.com_x < 0, "com_x",
         "the centre of mass must lie between the caster and the axle")
    need(max(spec.lidar_height, spec.com_height) < spec.wall_height, "wall_height",
         "walls must rise above the LiDAR and the body sphere's centre")
    n = cfg.dt / spec.physics_dt
    need(abs(n - round(n)) < 1e-6 and round(n) >= 1, "physics_dt",
         f"must divide the control step env.dt = {cfg.dt} s")
    need(spec.solver_iterations >= 1 and spec.ls_iterations >= 1, "solver_iterations",
         "solver_iterations and ls_iterations must be >= 1")
    return spec


def world_boxes(occ, cell: float) -> np.ndarray:
    """The merged boxes of one occupancy grid: (M, 4) centre x, y, half x, y in metres."""
    return boxes_mod.cells_to_metres(boxes_mod.merge_cells(occ), cell)


def slot_arrays(boxes_xy: np.ndarray, n_slots: int, spec: RobotSpec):
    """geom_pos, geom_size (n_slots, 3) of the wall slots for one world's boxes; the unused
    slots are parked below the floor, 1 cm cubes 1 m apart (distinct, never hit)."""
    m = len(boxes_xy)
    if m > n_slots:
        raise ValueError(f"a world has {m} wall boxes, more than the scene's {n_slots} slots")
    h = spec.wall_height / 2
    pos = np.zeros((n_slots, 3))
    size = np.full((n_slots, 3), 0.01)
    pos[:, 0] = np.arange(n_slots, dtype=float) + 1.0
    pos[:, 2] = -PARK_DEPTH
    pos[:m, :2], pos[:m, 2] = boxes_xy[:, :2], h
    size[:m, :2], size[:m, 2] = boxes_xy[:, 2:], h
    return pos.astype(np.float32), size.astype(np.float32)


def _inertia_cylinder(m, r, h):
    side = m * (3 * r * r + h * h) / 12
    return side, side, m * r * r / 2


def scene_xml(cfg: EnvConfig, spec: RobotSpec, n_slots: int, boxes_xy=None) -> str:
    """MJCF of the scene: floor, n_slots wall boxes (boxes_xy fills the first; None parks all),
    robot at the origin (poses are set through qpos)."""
    validate_spec(spec, cfg)
    r, R, L = spec.wheel_radius, cfg.robot_radius, spec.track
    pos, size = slot_arrays(np.zeros((0, 4)) if boxes_xy is None else np.asarray(boxes_xy),
                            n_slots, spec)
    S = cfg.arena_size
    walls = "\n".join(
        f'    <geom name="wall{i}" type="box" pos="{p[0]:.6g} {p[1]:.6g} {p[2]:.6g}" '
        f'size="{s[0]:.6g} {s[1]:.6g} {s[2]:.6g}" class="wall"/>'
        for i, (p, s) in enumerate(zip(pos, size)))
    # Chassis inertia: a solid cylinder of the Burger's body (0.1 m radius, 0.15 m tall).
    ci = _inertia_cylinder(spec.chassis_mass, 0.1, 0.15)
    wi = _inertia_cylinder(spec.wheel_mass, r, 0.018)
    wheel_inertia = f"{wi[0]:.6g} {wi[2]:.6g} {wi[0]:.6g}"  # the axle is the body's y axis
    sides = (("wheel_left", L / 2), ("wheel_right", -L / 2))
    wheels = "\n".join(f"""      <body name="{n}" pos="0 {y} 0">
        <joint name="{n}" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{spec.wheel_mass}" diaginertia="{wheel_inertia}"/>
        <geom name="{n}" type="sphere" size="{r}" material="robot" group="2"
              contype="{_FLOOR_BITS}" conaffinity="0" condim="3" friction="0 0 0"/>
      </body>""" for n, y in sides)
    motors = "\n".join(f"""    <velocity name="{n}" joint="{n}" kv="{spec.kv}" forcelimited="true"
              forcerange="{-spec.motor_limit} {spec.motor_limit}"/>""" for n, _ in sides)
    return f"""<mujoco model="ctsac_mjx_nav">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{spec.physics_dt}" integrator="implicitfast" cone="pyramidal"
          iterations="{spec.solver_iterations}" ls_iterations="{spec.ls_iterations}"/>
  <asset>
    <material name="wall" rgba="0.55 0.55 0.55 1"/>
    <material name="robot" rgba="0.2 0.4 0.8 1"/>
  </asset>
  <default>
    <default class="wall">
      <geom material="wall" group="{WALL_GROUP}" contype="{_BODY_BITS}"
            conaffinity="{_BODY_BITS}" condim="1"/>
    </default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" pos="{S / 2} {S / 2} 0" size="{S / 2} {S / 2} 0.1"
          material="wall" contype="{_FLOOR_BITS}" conaffinity="{_FLOOR_BITS}" condim="3"
          friction="{spec.floor_friction} 0.005 0.0001"/>
{walls}
    <body name="robot" pos="0 0 {r}">
      <freejoint name="root"/>
      <inertial pos="{spec.com_x} 0 {spec.com_height - r}" mass="{spec.chassis_mass}"
                diaginertia="{ci[0]:.6g} {ci[1]:.6g} {ci[2]:.6g}"/>
      <geom name="body" type="sphere" size="{R}" pos="0 0 {spec.com_height - r}"
            material="robot" group="2" contype="{_BODY_BITS}" conaffinity="{_BODY_BITS}"
            condim="1"/>
      <site name="lidar" pos="0 0 {spec.lidar_height - r}"/>
      <geom name="caster" type="sphere" size="{r}" pos="{spec.caster_x} 0 0" material="robot"
            group="2" contype="{_FLOOR_BITS}" conaffinity="0" condim="1" priority="1"
            friction="0 0 0"/>
{wheels}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


@dataclasses.dataclass(frozen=True)
class SceneIds:
    """Indices into the compiled model that the environment reads and writes."""

    floor: int
    walls: np.ndarray  # (n_slots,) geom ids of the wall slots
    body_geom: int
    lidar_site: int
    wheel_dofs: tuple  # qvel indices of the left and right wheel
    rest_z: float  # free-joint height of the robot at rest (settled on its contacts)
    rest_quat: np.ndarray  # its orientation at rest, heading 0


def compile_scene(cfg: EnvConfig, spec: RobotSpec, n_slots: int):
    """(mujoco.MjModel, SceneIds) of the template scene."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(scene_xml(cfg, spec, n_slots))
    gid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    rest_z, rest_quat = _settle(model)
    ids = SceneIds(floor=gid("floor"), walls=np.array([gid(f"wall{i}") for i in range(n_slots)]),
                   body_geom=gid("body"),
                   lidar_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "lidar"),
                   wheel_dofs=(int(model.jnt_dofadr[jid("wheel_left")]),
                               int(model.jnt_dofadr[jid("wheel_right")])),
                   rest_z=rest_z, rest_quat=rest_quat)
    return model, ids


def _settle(model):
    """The robot's rest height and attitude on its soft contacts: 1 s of MuJoCo (C) at rest,
    so that a reset starts at equilibrium instead of dropping onto the floor."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:3] = [1.0, 1.0, model.body("robot").pos[2]]
    for _ in range(int(round(1.0 / model.opt.timestep))):
        mujoco.mj_step(model, data)
    q = data.qpos[3:7].copy()
    # Keep the pitch and roll it settled to, drop any yaw it picked up.
    y = yaw(q)
    q = quat_mul(np.array([math.cos(-y / 2), 0, 0, math.sin(-y / 2)]), q)
    return float(data.qpos[2]), q / np.linalg.norm(q)


def yaw(q, xp=np):
    """Heading of a (w, x, y, z) quaternion; xp: numpy or jax.numpy."""
    return xp.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))


def quat_mul(a, b, xp=np):
    """Hamilton product of (w, x, y, z) quaternions; xp: numpy or jax.numpy."""
    w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
    w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
    return xp.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
