"""Unicycle robot: velocity limits, acceleration limits, first-order tracking lag and slip."""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from envs.config import EnvConfig


@flax.struct.dataclass
class Robot:
    x: jax.Array
    y: jax.Array
    theta: jax.Array
    v: jax.Array  # linear velocity the wheels track (what odometry reports), m/s
    w: jax.Array  # angular velocity, rad/s

    @property
    def pos(self):
        return jnp.stack([self.x, self.y])


def wrap_angle(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def command(action, cfg: EnvConfig):
    """Maps the tanh-squashed action in [-1, 1]^2 affinely to v_c in [0, v_max], w_c in +-w_max."""
    a = jnp.clip(action, -1.0, 1.0)
    return (a[0] + 1.0) * 0.5 * cfg.v_max, a[1] * cfg.w_max


def step(r: Robot, v_cmd, w_cmd, lag_tau, slip, cfg: EnvConfig) -> Robot:
    """One dt: lag towards the command, clip the change by the acceleration limits and the
    velocities by their ranges, lose a `slip` fraction to the ground, integrate at mid-heading."""
    dt = cfg.dt
    gain = jnp.where(lag_tau > 1e-6, -jnp.expm1(-dt / jnp.maximum(lag_tau, 1e-6)), 1.0)
    dv = jnp.clip(gain * (v_cmd - r.v), -cfg.lin_acc_max * dt, cfg.lin_acc_max * dt)
    dw = jnp.clip(gain * (w_cmd - r.w), -cfg.ang_acc_max * dt, cfg.ang_acc_max * dt)
    v = jnp.clip(r.v + dv, 0.0, cfg.v_max)
    w = jnp.clip(r.w + dw, -cfg.w_max, cfg.w_max)
    ve, we = v * (1.0 - slip), w * (1.0 - slip)
    mid = r.theta + 0.5 * we * dt
    return Robot(x=r.x + ve * dt * jnp.cos(mid), y=r.y + ve * dt * jnp.sin(mid),
                 theta=wrap_angle(r.theta + we * dt), v=v, w=w)
