"""MjxNavEnv: the navigation task with the robot simulated in MuJoCo MJX instead of the unicycle.

Everything the policy sees and everything that decides an episode is the kinematic
environment's own code (envs/nav_env.py, which this class extends): episode draws (start, goal,
heading, dynamic discs, sensor noise, delays), the LiDAR's beam layout, clustering (eq. 1),
normalisation and observation, the reward, the goal and time-out rules, auto-reset. Three things
are replaced:
  - motion: the policy's (v, w) command, shaped by the kinematic robot's acceleration limits
    (envs.robot.step with no lag and no slip), becomes wheel speed targets; PI wheel-speed
    loops turn them into torques clipped at the motor limit, and 20 physics steps per
    control step (envs/mjx_scene.py) move the robot on its wheels and caster. Lag and slip are
    whatever the physics produces: the kinematic env's randomised lag and slip are not used.
  - odometry: v and w in the observation come from the wheel encoders, as a real robot
    reports them (a slipping wheel reads speed the body does not have);
  - LiDAR ranges to walls: mjx.ray from the LiDAR site (above the axle's midpoint, which is
    the robot's position) along the body-fixed beams, against the merged wall boxes (dynamic
    discs are added by the same analytic caster as the kinematic env, envs.raycast.cast_discs).
Collision with a wall: the body sphere (radius env.robot_radius) in contact with any wall box
(MuJoCo contact distance < 0) at any of the control step's physics steps (MJX finds contacts at
the start of a step, so a touch is seen at most one 5 ms step late). The boxes cover exactly the
occupied cells (envs/boxes.py), so this is geometrically the kinematic rule (distance to the
nearest occupied cell < robot_radius), tested where the physics put the robot and at every
physics step rather than once per control step; contacts are what the simulator itself
reports, and the same contacts stop the robot.
Dynamic discs are not bodies in the scene: they move by the kinematic rule, rays see them
analytically, and touching one is a collision by the kinematic rule. Since any collision ends
the episode, no contact with them needs a physical response.

Friction and motor limit are per world in the bank (MjxBank), so one compiled program runs any
mix of worlds, floors and motors: `tile_physics` repeats a bank's worlds for each setting.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Optional, Sequence

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from envs import lidar, mjx_scene, raycast, robot as robot_mod
from envs.config import EnvConfig
from envs.nav_env import NavEnv, NavState, _active_discs, drop_warp_notices
from envs.robot import Robot
from envs.worlds import WorldBank

with drop_warp_notices():
    from mujoco import mjx


@flax.struct.dataclass
class MjxBank(WorldBank):
    """A WorldBank with each world's wall boxes (parked slots included) and physics."""

    box_pos: jax.Array  # (W, S, 3)
    box_size: jax.Array  # (W, S, 3) half sizes
    friction: jax.Array  # (W,) sliding friction of the wheels on the floor
    motor_limit: jax.Array  # (W,) torque limit of each wheel motor, N m


@flax.struct.dataclass
class MjxNavState(NavState):
    """NavState (robot = the physical pose and wheel odometry) plus the physics."""

    data: mjx.Data
    ref: jax.Array  # (2,) the acceleration-limited (v, w) the wheel controller tracks
    integ: jax.Array  # (2,) the wheel PI loops' integral terms, as set-point shifts, rad/s


def _fields(x) -> dict:
    return {f.name: getattr(x, f.name) for f in dataclasses.fields(x)}


def slots_for(counts) -> int:
    """Wall slots for worlds with these box counts: the largest, rounded up to 8 (so banks of
    similar worlds share a compiled program)."""
    return max(8, -(-int(max(counts)) // 8) * 8)


def make_bank(bank: WorldBank, cfg: EnvConfig, spec: mjx_scene.RobotSpec,
              n_slots: Optional[int] = None) -> MjxBank:
    """The bank's worlds as wall boxes, every world at the spec's friction and motor limit."""
    if isinstance(bank, MjxBank):
        return bank
    occ = np.asarray(bank.occ) > 0
    if occ.ndim != 3 or occ.shape[1:] != (cfg.grid_size, cfg.grid_size):
        raise ValueError(f"make_bank: the bank's grids are {occ.shape[1:]}, the config's "
                         f"{cfg.grid_size} x {cfg.grid_size}")
    per_world = [mjx_scene.world_boxes(o, cfg.cell_size) for o in occ]
    n_slots = n_slots or slots_for([len(b) for b in per_world])
    pos, size = zip(*(mjx_scene.slot_arrays(b, n_slots, spec) for b in per_world))
    W = len(per_world)
    return MjxBank(**_fields(bank), box_pos=jnp.asarray(np.stack(pos)),
                   box_size=jnp.asarray(np.stack(size)),
                   friction=jnp.full((W,), spec.floor_friction, jnp.float32),
                   motor_limit=jnp.full((W,), spec.motor_limit, jnp.float32))


def tile_physics(bank: MjxBank, frictions: Sequence[float], motor_limits: Sequence[float]):
    """(bank with every world repeated for each (friction, motor limit), the settings in order).
    World w at setting c is world w * C + c; a level's worlds stay contiguous."""
    combos = list(itertools.product([float(f) for f in frictions],
                                    [float(m) for m in motor_limits]))
    if not combos:
        raise ValueError("tile_physics: give at least one friction and one motor limit")
    for f, m in combos:
        if not (np.isfinite(f) and f >= 0):
            raise ValueError(f"floor friction must be a finite number >= 0, got {f}")
        if not (np.isfinite(m) and m > 0):
            raise ValueError(f"motor limit must be a finite number > 0 (N m), got {m}")
    C = len(combos)
    W = bank.n_worlds
    tiled = {k: None if v is None else jnp.repeat(v, C, axis=0) for k, v in _fields(bank).items()
             if k not in ("level_start", "level_count", "friction", "motor_limit")}
    fr, ml = (jnp.asarray(np.tile(np.asarray(c, np.float32), W)) for c in zip(*combos))
    return MjxBank(level_start=bank.level_start * C, level_count=bank.level_count * C,
                   friction=fr, motor_limit=ml, **tiled), combos


class MjxNavEnv(NavEnv):
    """NavEnv with MJX physics (module docstring); brax Env interface, reset/step of one robot,
    jax.vmap for many. `bank` may be a WorldBank (converted at the spec's friction and motor
    limit) or an MjxBank; reset_with/step_with take any MjxBank with the same slot count."""

    def __init__(self, cfg: EnvConfig = EnvConfig(), bank: Optional[WorldBank] = None,
                 spec: mjx_scene.RobotSpec = mjx_scene.RobotSpec(),
                 n_slots: Optional[int] = None, **kw):
        super().__init__(cfg, bank, **kw)
        self.spec = mjx_scene.validate_spec(spec, self.cfg)
        self.bank = make_bank(self.bank, self.cfg, spec, n_slots)
        self.n_slots = int(self.bank.box_pos.shape[1])
        self.n_sub = mjx_scene.substeps(spec, self.cfg)
        model, self.ids = mjx_scene.compile_scene(self.cfg, spec, self.n_slots)
        # MJX's JAX backend on every device (its GPU default could become warp, which the
        # rays, contacts and vmapped model fields here are not written for).
        self.mx = mjx.put_model(model, impl="jax")
        self.d0 = mjx.make_data(self.mx, impl="jax")
        c, s = np.cos(lidar.beam_angles(cfg.n_beams)), np.sin(lidar.beam_angles(cfg.n_beams))
        self._beam_dirs = jnp.asarray(np.stack([c, s, np.zeros_like(c)], -1), jnp.float32)
        self._groups = tuple(int(g == mjx_scene.WALL_GROUP) for g in range(6))

    @property
    def backend(self) -> str:
        return "mjx"

    # ---- the scene of one world -------------------------------------------------------------
    def model_for(self, bank: MjxBank, world):
        """The template model with world `world`'s boxes, floor friction and motor limit."""
        mx, ids = self.mx, self.ids
        size = bank.box_size[world]
        lim = bank.motor_limit[world]
        return mx.replace(
            geom_pos=mx.geom_pos.at[ids.walls].set(bank.box_pos[world]),
            geom_size=mx.geom_size.at[ids.walls].set(size),
            geom_rbound=mx.geom_rbound.at[ids.walls].set(jnp.linalg.norm(size, axis=-1)),
            geom_friction=mx.geom_friction.at[ids.floor, 0].set(bank.friction[world]),
            actuator_forcerange=jnp.broadcast_to(jnp.stack([-lim, lim]),
                                                 mx.actuator_forcerange.shape))

    def _place(self, bank: MjxBank, s: NavState):
        """Physics data with the robot at rest at the episode's start pose."""
        ids = self.ids
        th = s.robot.theta
        turn = jnp.stack([jnp.cos(th / 2), 0.0 * th, 0.0 * th, jnp.sin(th / 2)])
        quat = mjx_scene.quat_mul(turn, jnp.asarray(ids.rest_quat, jnp.float32), jnp)
        qpos = jnp.concatenate([jnp.stack([s.robot.x, s.robot.y, jnp.float32(ids.rest_z)]),
                                quat, jnp.zeros(self.mx.nq - 7)])
        d = self.d0.replace(qpos=qpos.astype(self.d0.qpos.dtype))
        return mjx.kinematics(self.model_for(bank, s.world), d)

    # ---- NavEnv hooks -------------------------------------------------------------------------
    def _draw_episode(self, bank, key, level_probs, world=None) -> MjxNavState:
        s = super()._draw_episode(bank, key, level_probs, world)
        return MjxNavState(**_fields(s), data=self._place(bank, s), ref=jnp.zeros(2),
                           integ=jnp.zeros(2))

    def wheel_targets(self, v, w):
        """Wheel speeds (left, right), rad/s, of a differential drive at (v, w)."""
        sp = self.spec
        half = w * sp.track / 2
        return jnp.stack([v - half, v + half]) / sp.wheel_radius

    def odometry(self, d) -> Robot:
        """Pose (true, from the free joint) and wheel-encoder velocities of the robot."""
        sp = self.spec
        wl, wr = d.qvel[self.ids.wheel_dofs[0]], d.qvel[self.ids.wheel_dofs[1]]
        return Robot(x=d.qpos[0], y=d.qpos[1], theta=mjx_scene.yaw(d.qpos[3:7], jnp),
                     v=sp.wheel_radius * (wl + wr) / 2, w=sp.wheel_radius * (wr - wl) / sp.track)

    def physics(self, m, d, target, integ, limit):
        """n_sub physics steps with the wheel PI loops (RobotSpec) tracking `target` (rad/s);
        (data, new integral terms, least contact distance of the body to a wall, m)."""
        body, sp = self.ids.body_geom, self.spec
        dofs = jnp.asarray(self.ids.wheel_dofs)
        gain, cap = sp.ki / sp.kv * sp.physics_dt, limit / sp.kv

        def sub(carry, _):
            d, integ = carry
            d = mjx.step(m, d.replace(ctrl=(target + integ).astype(d.ctrl.dtype)))
            integ = jnp.clip(integ + gain * (target - d.qvel[dofs]), -cap, cap)
            c = d._impl.contact
            mine = (c.geom1 == body) | (c.geom2 == body)
            return (d, integ), jnp.min(jnp.where(mine, c.dist, jnp.inf), initial=jnp.inf)

        (d, integ), gaps = jax.lax.scan(sub, (d, integ), None, length=self.n_sub)
        return d, integ, gaps.min()

    def _drive(self, bank, s: MjxNavState, v_cmd, w_cmd):
        prof = robot_mod.step(Robot(x=0.0, y=0.0, theta=0.0, v=s.ref[0], w=s.ref[1]), v_cmd,
                              w_cmd, 0.0, 0.0, self.cfg)
        ref = jnp.stack([prof.v, prof.w])
        d, integ, gap = self.physics(self.model_for(bank, s.world), s.data,
                                     self.wheel_targets(ref[0], ref[1]), s.integ,
                                     bank.motor_limit[s.world])
        return s.replace(robot=self.odometry(d), data=d, ref=ref, integ=integ), gap < 0.0

    def _scan(self, bank, s: MjxNavState, key):
        cfg = self.cfg
        d = s.data
        m = self.model_for(bank, s.world)
        site = self.ids.lidar_site
        origin, rot = d.site_xpos[site], d.site_xmat[site]
        dirs = self._beam_dirs @ rot.T  # body-fixed beams: a pitching robot tilts its scan
        dist, _ = jax.vmap(lambda v: mjx.ray(m, d, origin, v, geomgroup=self._groups))(dirs)
        r = jnp.where(dist < 0, cfg.max_range, jnp.minimum(dist, cfg.max_range))
        if cfg.n_dynamic:
            r = jnp.minimum(r, raycast.cast_discs(origin[:2], s.robot.theta + self._angles,
                                                  s.dyn_pos, s.dyn_rad, _active_discs(s),
                                                  cfg.max_range))
        return r, lidar.corrupt(key, r, s.noise_std, s.dropout, cfg.max_range)
