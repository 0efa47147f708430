"""What the simulator knows of a robot's state and its LiDAR may not show, for an asymmetric
critic (agent.critic_priv, ours): the row the trainer stores beside each transition in the
replay's label field. Columns 0-1 are the demonstrator's action (envs/expert.py, the actor's
regression target); with "state" two more follow: the free path's length from the robot to
the goal (envs/path_field.py, m / PATH_SCALE, capped) and the room around the robot to the
nearest wall cell or active disc (m, capped at ROOM_CAP); with "discs" the state's four and,
for the DISCS nearest active moving discs (nearest first), their centre and their velocity
relative to the robot's in the robot's frame (x ahead, y to the left) and a flag that the disc
is there (all five 0 where fewer are active): half of level 6's collisions are moving discs
(docs/LEVEL3.md section 25), whose speed a 0.3 s LiDAR window shows coarsely at best. The actor
never reads this row."""

from __future__ import annotations

import jax.numpy as jnp

from envs import expert, path_field
from envs.config import EnvConfig

PATH_SCALE = 10.0  # m: the training pairs' free paths are 2-60 m, so the feature is 0.2-6
PATH_CAP = 8.0  # in PATH_SCALE units; beyond it (or UNREACHABLE) the value says "far"
ROOM_CAP = 2.0  # m: beyond 2 m of room the critic need not tell how much
DISCS = 2  # moving discs described ("discs"): levels 5-6 have 2-4, the nearest matter
DISC_CAP = 6.0  # m: centres clipped to +-DISC_CAP a side (the LiDAR's range), then / DISC_CAP


def discs(cfg: EnvConfig, s) -> jnp.ndarray:
    """(5 * DISCS,): per nearest active disc (by gap to its edge) its centre / DISC_CAP and
    velocity relative to the robot's / v_max, both in the robot's frame, and 1; zeros after."""
    rb = s.robot
    c, sn = jnp.cos(rb.theta), jnp.sin(rb.theta)

    def to_robot(v):
        return jnp.stack([c * v[..., 0] + sn * v[..., 1], -sn * v[..., 0] + c * v[..., 1]], -1)

    on = s.dyn_on & (s.t >= s.dyn_appear)
    rel = s.dyn_pos - rb.pos
    gap = jnp.where(on, jnp.linalg.norm(rel, axis=-1) - s.dyn_rad, jnp.inf)
    pos = jnp.clip(to_robot(rel), -DISC_CAP, DISC_CAP) / DISC_CAP
    vel = to_robot(s.dyn_vel - rb.v * jnp.stack([c, sn])) / cfg.v_max
    each = jnp.where(on[:, None], jnp.concatenate([pos, vel, jnp.ones_like(gap)[:, None]], -1), 0.0)
    k = each.shape[0]
    if k < DISCS:  # a config with fewer disc slots than DISCS: empty slots after them
        each, gap = jnp.pad(each, ((0, DISCS - k), (0, 0))), jnp.pad(gap, (0, DISCS - k),
                                                                     constant_values=jnp.inf)
    return each[jnp.argsort(gap)[:DISCS]].reshape(-1)


def row(cfg: EnvConfig, bank, s, mode: str) -> jnp.ndarray:
    """The label row for one robot's NavState `s` (mode: agent.critic_priv): the demonstrator's
    action and ctsac_jax.config.PRIV_EXTRA[mode] values."""
    act = expert.action(cfg, bank, s)
    if mode not in ("state", "discs"):
        return act
    p = s.robot.pos
    dist = path_field.lookup(bank.goal_path[s.world, s.pair], p, cfg)
    room = expert.room_at(bank, s, p[None], cfg)[0] - cfg.robot_radius
    out = jnp.concatenate([act, jnp.stack([jnp.minimum(dist / PATH_SCALE, PATH_CAP),
                                           jnp.clip(room, 0.0, ROOM_CAP)])])
    return out if mode == "state" else jnp.concatenate([out, discs(cfg, s)])
