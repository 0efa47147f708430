"""What both classical baselines share: the observed map, DWA, and following a replanned path.

A planner subclass supplies `plan(pos) -> waypoints (P, 2) or None` on the current map, keeping
`self.r_plan` clearance (the full margin first, a tight one if that fails); this class decides
when to call it (no path yet, the path became blocked by newly observed obstacles,
no progress for a while, or periodically), picks the carrot on the path for DWA, and turns a
scan into a command. It sees only the pose, the goal and the scans it is given.
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np

from ctsac_jax.planners.dwa import DWA, DWAParams
from ctsac_jax.planners.observed_map import MapParams, ObservedMap


@dataclasses.dataclass(frozen=True)
class FollowParams:
    inflate: float = 0.1  # planning margin beyond the body radius, m
    # Fallback margin when no path keeps the full one: a narrow gap whose edges range noise has
    # thickened by a cell is still worth trying, DWA keeps its own margin on the way through.
    tight_inflate: float = 0.03
    lookahead: float = 1.0  # carrot distance along the path, m
    min_carrot: float = 0.3  # a visible carrot closer than this is no guidance, m
    replan_every: int = 50  # steps between periodic replans
    retry_every: int = 5  # steps between attempts while there is no path, doubling per failure
    stall_steps: int = 40  # no progress over this many steps triggers a replan
    stall_dist: float = 0.3  # m the robot must move within stall_steps to count as progress
    check_horizon: float = 6.0  # only this much of the path ahead is checked for blockage, m
    relax_within: float = 0.4  # around the robot the plan needs only the body radius
    # A path counts as blocked only once an obstacle comes this much closer than the planning
    # margin: otherwise a few cm of range noise on a wall the path runs along forces replans.
    block_tolerance: float = 0.05


def densify(path, spacing: float):
    """Waypoints resampled so that consecutive points are at most `spacing` apart."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        t = np.arange(1, k + 1)[:, None] / k
        out.append(a + t * (b - a))
    return np.concatenate(out)


class PathFollower:
    """Base class of the classical planners: `reset(goal)`, then `act(pose, ranges, angles)`."""

    name = "base"

    def __init__(self, cfg, seed: int = 0, follow: FollowParams | None = None,
                 dwa: DWAParams = DWAParams(), map_params: MapParams = MapParams()):
        self.cfg = cfg
        self.fp = follow or FollowParams()
        self.map = ObservedMap(cfg, map_params)
        self.dwa = DWA(cfg, dwa)
        self.rng = np.random.default_rng(seed)
        self.r_plan = cfg.robot_radius + self.fp.inflate
        self.goal = None

    def reset(self, goal):
        self.goal = np.asarray(goal, float)[:2].copy()
        self.map.reset()
        self.r_plan = self.cfg.robot_radius + self.fp.inflate
        self.path = None
        self.idx = 0
        self.t = 0
        self.last_plan = -10 ** 9
        self.last_stall = -10 ** 9
        self.history = collections.deque(maxlen=self.fp.stall_steps)
        self.last_cmd = (0.0, 0.0)
        self.n_plans = 0
        self.n_fail = 0  # consecutive planning failures

    # ---- the subclass's part ----------------------------------------------------------------
    def plan(self, pos):
        """Waypoints (P, 2) from pos to the goal keeping `self.r_plan` from observed obstacles
        (only the body radius near pos), or None."""
        raise NotImplementedError

    def _no_path(self):
        """Called when no margin gave a path."""

    # ---- helpers ----------------------------------------------------------------------------
    def free_cells(self, pos=None, radius=None):
        return self.map.free_cells(self.r_plan if radius is None else radius, relax_at=pos,
                                   relax_radius=self.cfg.robot_radius,
                                   relax_within=self.fp.relax_within)

    def segments_free(self, p, q, pos=None):
        return self.map.segments_in(self.free_cells(pos), p, q)

    def _closest(self, pos):
        """Index of the path point nearest the robot, searched a little behind and ahead of the
        last one so that a path that doubles back does not make the carrot jump."""
        lo = max(0, self.idx - 10)
        hi = min(len(self.path), self.idx + 60)
        d = np.linalg.norm(self.path[lo:hi] - pos, axis=-1)
        k = lo + int(np.argmin(d))
        if d.min() > 1.5:  # far off the path (pushed away by DWA): search all of it
            k = int(np.argmin(np.linalg.norm(self.path - pos, axis=-1)))
        return k

    def _blocked(self, pos):
        ahead = self.path[self.idx:]
        seg = np.cumsum(np.r_[0.0, np.linalg.norm(np.diff(ahead, axis=0), axis=-1)])
        ahead = ahead[seg <= self.fp.check_horizon]
        if len(ahead) < 2:
            return False
        radius = max(self.r_plan - self.fp.block_tolerance, self.cfg.robot_radius)
        mask = self.free_cells(pos, radius)
        return not bool(np.all(self.map.segments_in(mask, ahead[:-1], ahead[1:])))

    def _stalled(self):
        k = self.fp.stall_steps
        if len(self.history) < k or self.t - self.last_stall < k:
            return False
        recent = np.asarray(self.history)
        if float(np.linalg.norm(recent - recent[-1], axis=-1).max()) >= self.fp.stall_dist:
            return False
        self.last_stall = self.t
        return True

    def _carrot(self, pos):
        if self.path is None:
            return self.goal
        self.idx = self._closest(pos)
        ahead = self.path[self.idx:]
        arc = np.cumsum(np.r_[0.0, np.linalg.norm(np.diff(ahead, axis=0), axis=-1)])
        last = int(np.searchsorted(arc, self.fp.lookahead))
        cand = ahead[: min(last, len(ahead) - 1) + 1]
        # The farthest candidate the robot can see along a clear straight line; if that is
        # where it stands (a corner hides the path), the lookahead point anyway: standing
        # still would never uncover it, and DWA keeps the motion safe.
        ok = self.segments_free(np.broadcast_to(pos, cand.shape), cand, pos)
        best = cand[np.flatnonzero(ok)[-1]] if ok.any() else cand[-1]
        return best if np.linalg.norm(best - pos) >= self.fp.min_carrot else cand[-1]

    def replan_reason(self, pos):
        if self.path is None:
            wait = self.fp.retry_every * 2 ** min(self.n_fail, 3)
            return "none" if self.t - self.last_plan >= wait else None
        if self.t - self.last_plan >= self.fp.replan_every:
            return "periodic"
        if self._blocked(pos):
            return "blocked"
        if self._stalled():
            return "stalled"
        return None

    # ---- the control step -------------------------------------------------------------------
    def act(self, pose, ranges, angles):
        """(v, w) for pose (x, y, theta[, v, w]) and a scan (ranges at robot-frame angles)."""
        if self.goal is None:
            raise RuntimeError("call reset(goal) before act")
        pose = np.asarray(pose, float)
        vel = pose[3:5] if pose.size >= 5 else np.asarray(self.last_cmd)
        pos = pose[:2]
        hits = self.map.update(pose, ranges, angles)
        self.history.append(pos.copy())
        reason = self.replan_reason(pos)
        if reason is not None:
            for margin in (self.fp.inflate, self.fp.tight_inflate):
                self.r_plan = self.cfg.robot_radius + margin
                path = self.plan(pos)
                if path is not None:
                    break
            else:
                self.r_plan = self.cfg.robot_radius + self.fp.inflate
                self._no_path()
            self.n_fail = 0 if path is not None else self.n_fail + 1
            self.last_plan = self.t
            self.n_plans += 1
            if path is not None:
                self.path, self.idx = densify(np.asarray(path, float), self.map.c), 0
            elif reason in ("none", "blocked") or self._blocked(pos):
                self.path = None  # else a routine replan failed: keep the path while it is clear
        carrot = self._carrot(pos)
        v, w = self.dwa.act(pose[:3], vel, carrot, hits, last_w=self.last_cmd[1])
        self.last_cmd = (v, w)
        self.t += 1
        return v, w
