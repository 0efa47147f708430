"""A privileged demonstrator (ours): follows the shortest free path to the goal using the
path-distance field of the episode's pair (envs/path_field.py, built with the bank where
env.progress_path is on), which a real robot does not have. It exists to put episodes that
pass narrow gaps and reach far goals into the replay (train.expert_robots; the paper's
configs have none); the policy never reads the map.

Each step it looks at K points on a circle of radius LOOKAHEAD around the robot, keeps those
whose clearance (envs/raycast.clearance of the fine grid) leaves the body a margin, and steers
towards the one with the smallest path distance to the goal: w from the heading error, v
slowed by the error and near walls. Dynamic discs count as obstacles where they are now."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs import path_field, raycast
from envs.config import EnvConfig
from envs.robot import wrap_angle

K = 24  # directions looked at
LOOKAHEAD = 0.4  # m
MARGIN = 0.06  # m of clearance beyond the body radius a looked-at point must keep
# Points with less room than ROOM cost CENTRE_COST m of path per m missing: through a gap the
# demonstrator keeps to its middle and gives wall ends a berth (a policy that imitates it
# sees the gap's edges coarsely and acts on a delayed observation).
ROOM, CENTRE_COST = 0.5, 3.0
TURN_GAIN = 2.0  # w = gain * heading error, clipped to w_max
SLOW_ROOM = 0.5  # m of room beyond the body below which v falls (to a quarter at contact)


def room_at(bank, s, pts, cfg: EnvConfig):
    """Room at each point (..., 2): to the nearest wall cell and to the active dynamic discs."""
    G = cfg.grid_size
    cell = jnp.clip((pts / cfg.cell_size).astype(jnp.int32), 0, G - 1)
    wall = raycast.clearance(bank.field[s.world, cell[..., 1], cell[..., 0]], cfg.cell_size)
    on = s.dyn_on & (s.t >= s.dyn_appear)
    gap = jnp.linalg.norm(pts[..., None, :] - s.dyn_pos, axis=-1) - s.dyn_rad
    return jnp.minimum(wall, jnp.min(jnp.where(on, gap, jnp.inf), -1))


def action(cfg: EnvConfig, bank, s) -> jax.Array:
    """The demonstrator's action (2,) in [-1, 1]^2 for one robot's NavState `s`."""
    if bank.goal_path is None:
        raise ValueError("the demonstrator needs the bank's path fields (env.progress_path=true)")
    dist = bank.goal_path[s.world, s.pair]
    p = s.robot.pos
    ang = s.robot.theta + jnp.asarray(np.linspace(-np.pi, np.pi, K, endpoint=False), jnp.float32)
    ring = p + LOOKAHEAD * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
    half = p + 0.5 * LOOKAHEAD * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
    need = cfg.robot_radius + MARGIN
    ok = (room_at(bank, s, ring, cfg) >= need) & (
        room_at(bank, s, half, cfg) >= need)
    pd = jax.vmap(lambda q: path_field.lookup(dist, q, cfg))(ring)
    room = room_at(bank, s, ring, cfg)
    pd = pd + CENTRE_COST * jnp.maximum(ROOM - room, 0.0)
    # no clear point: take the one with the most room (backing off a wall)
    score = jnp.where(ok.any(), jnp.where(ok, pd, jnp.inf), -room)
    best = jnp.argmin(score)
    to_goal = jnp.linalg.norm(s.goal - p)
    goal_dir = jnp.arctan2(s.goal[1] - p[1], s.goal[0] - p[0])
    want = jnp.where(to_goal < LOOKAHEAD, goal_dir, ang[best])
    err = wrap_angle(want - s.robot.theta)
    w = jnp.clip(TURN_GAIN * err, -cfg.w_max, cfg.w_max)
    here = room_at(bank, s, p[None], cfg)[0]
    slow = jnp.clip((here - cfg.robot_radius) / SLOW_ROOM, 0.25, 1.0)
    v = cfg.v_max * jnp.clip(jnp.cos(err), 0.0, 1.0) ** 2 * slow
    return jnp.stack([2.0 * v / cfg.v_max - 1.0, w / cfg.w_max])
