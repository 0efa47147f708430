"""What the simulator knows of a robot's state and its LiDAR may not show, for an asymmetric
critic (agent.critic_priv, ours): the row the trainer stores beside each transition in the
replay's label field. Columns 0-1 are the demonstrator's action (envs/expert.py, the actor's
regression target); with "state" two more follow: the free path's length from the robot to
the goal (envs/path_field.py, m / PATH_SCALE, capped) and the room around the robot to the
nearest wall cell or active disc (m, capped at ROOM_CAP). The actor never reads this row."""

from __future__ import annotations

import jax.numpy as jnp

from envs import expert, path_field
from envs.config import EnvConfig

PATH_SCALE = 10.0  # m: the training pairs' free paths are 2-60 m, so the feature is 0.2-6
PATH_CAP = 8.0  # in PATH_SCALE units; beyond it (or UNREACHABLE) the value says "far"
ROOM_CAP = 2.0  # m: beyond 2 m of room the critic need not tell how much


def row(cfg: EnvConfig, bank, s, mode: str) -> jnp.ndarray:
    """The label row (2,) or (4,) for one robot's NavState `s` (mode: agent.critic_priv)."""
    act = expert.action(cfg, bank, s)
    if mode != "state":
        return act
    p = s.robot.pos
    dist = path_field.lookup(bank.goal_path[s.world, s.pair], p, cfg)
    room = expert.room_at(bank, s, p[None], cfg)[0] - cfg.robot_radius
    return jnp.concatenate([act, jnp.stack([jnp.minimum(dist / PATH_SCALE, PATH_CAP),
                                            jnp.clip(room, 0.0, ROOM_CAP)])])
