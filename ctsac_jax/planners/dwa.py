"""Dynamic Window Approach (Fox, Burgard, Thrun 1997) as the local controller of both planners.

Every candidate command is simulated with the env's own unicycle model (acceleration-limited
tracking, mid-heading integration): held for `hold_steps`, then braked to a stop. A command is
admissible when the whole rollout, braking included, keeps `safety` (plus a margin growing with
speed) beyond the body radius from the current scan's obstacle points, so the robot can always
still stop. Among admissible commands the cost weighs the distance and bearing to the carrot (a
point on the global path), clearance, and speed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree


@dataclasses.dataclass(frozen=True)
class DWAParams:
    n_v: int = 6
    n_w: int = 11
    hold_steps: int = 10
    brake_steps: int = 6  # v_max / (lin_acc_max * dt) = 5 steps stop the robot from full speed
    safety: float = 0.06  # m beyond the body radius
    # and this many seconds of the commanded speed on top: the scan cannot tell a moving disc
    # from a wall, so faster rollouts keep more room for what may come towards them.
    speed_margin: float = 0.2
    pref_clear: float = 0.5  # clearance below which the cost starts to rise, m
    obstacle_window: float = 3.5  # scan points farther than this cannot be reached in a rollout
    w_goal: float = 1.0
    w_head: float = 0.4
    w_clear: float = 0.6
    w_vel: float = 0.15
    w_smooth: float = 0.05


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class DWA:
    def __init__(self, cfg, params: DWAParams = DWAParams()):
        self.p = params
        self.dt = float(cfg.dt)
        self.v_max, self.w_max = float(cfg.v_max), float(cfg.w_max)
        self.dv, self.dw = cfg.lin_acc_max * cfg.dt, cfg.ang_acc_max * cfg.dt
        self.radius = float(cfg.robot_radius)
        vs = np.linspace(0.0, self.v_max, params.n_v)
        ws = np.linspace(-self.w_max, self.w_max, params.n_w)
        V, W = np.meshgrid(vs, ws, indexing="ij")
        self.cmd = np.stack([V.ravel(), W.ravel()], -1)  # (S, 2)

    def rollout(self, pose, vel):
        """Positions (S, T, 2) and headings (S, T) of every candidate, T = hold + brake steps."""
        S = self.cmd.shape[0]
        T = self.p.hold_steps + self.p.brake_steps
        x = np.full(S, float(pose[0]))
        y = np.full(S, float(pose[1]))
        th = np.full(S, float(pose[2]))
        v = np.full(S, float(vel[0]))
        w = np.full(S, float(vel[1]))
        xs, ys, ths = np.empty((S, T)), np.empty((S, T)), np.empty((S, T))
        for k in range(T):
            vc = self.cmd[:, 0] if k < self.p.hold_steps else 0.0
            v = np.clip(v + np.clip(vc - v, -self.dv, self.dv), 0.0, self.v_max)
            w = np.clip(w + np.clip(self.cmd[:, 1] - w, -self.dw, self.dw), -self.w_max, self.w_max)
            mid = th + 0.5 * w * self.dt
            x = x + v * self.dt * np.cos(mid)
            y = y + v * self.dt * np.sin(mid)
            th = th + w * self.dt
            xs[:, k], ys[:, k], ths[:, k] = x, y, th
        return np.stack([xs, ys], -1), ths

    def min_clearance(self, pts, obstacles):
        """Per candidate, the smallest distance of its rollout to any obstacle point."""
        S, T = pts.shape[:2]
        if len(obstacles) == 0:
            return np.full(S, np.inf)
        d, _ = cKDTree(obstacles).query(pts.reshape(-1, 2), k=1)
        return d.reshape(S, T).min(axis=1)

    def act(self, pose, vel, carrot, obstacles, last_w: float = 0.0):
        """(v, w) command within [0, v_max] x [-w_max, w_max]."""
        obstacles = np.asarray(obstacles, float).reshape(-1, 2)
        if len(obstacles):
            near = np.linalg.norm(obstacles - np.asarray(pose[:2], float), axis=-1)
            obstacles = obstacles[near < self.p.obstacle_window]
        pts, ths = self.rollout(pose, vel)
        clear = self.min_clearance(pts, obstacles) - self.radius
        end = pts[:, self.p.hold_steps - 1]
        th_end = ths[:, self.p.hold_steps - 1]
        rel = np.asarray(carrot, float)[:2] - end
        dist = np.linalg.norm(rel, axis=-1)
        head = np.abs(wrap(np.arctan2(rel[:, 1], rel[:, 0]) - th_end)) / np.pi
        # Close to the carrot its bearing swings wildly; distance alone then decides.
        head = head * np.clip(dist / 0.5, 0.0, 1.0)
        p = self.p
        cost = (p.w_goal * dist + p.w_head * head
                + p.w_clear * np.clip(p.pref_clear - clear, 0.0, None) / p.pref_clear
                + p.w_vel * (1.0 - self.cmd[:, 0] / self.v_max)
                + p.w_smooth * np.abs(self.cmd[:, 1] - last_w) / self.w_max)
        ok = clear >= p.safety + p.speed_margin * self.cmd[:, 0]
        if ok.any():
            best = int(np.argmin(np.where(ok, cost, np.inf)))
        else:  # nothing is safe: brake and turn towards the most open side
            stop = self.cmd[:, 0] == 0.0
            best = int(np.flatnonzero(stop)[np.argmax(clear[stop])])
        v, w = self.cmd[best]
        return float(np.clip(v, 0.0, self.v_max)), float(np.clip(w, -self.w_max, self.w_max))
