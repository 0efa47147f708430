"""Environment configuration: plain values, validated once with messages that name the field.

Numbers from the paper carry their equation or section; numbers marked (ours) are our choice.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Tuple


class ConfigError(ValueError):
    """A configuration value is out of range; the message names the field."""


# Grid cells per side: a world's distance field costs O(side^3) to build (envs/grid.py).
MAX_GRID = 8192
PATH_FACTOR = 2  # fine cells per side of a path-field cell: 0.2 m at cell_size 0.1


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    # World (SPEC 1): 20 m x 20 m walled arena as an occupancy grid.
    arena_size: float = 20.0
    cell_size: float = 0.1  # (ours) 0.05-0.1 m per SPEC
    worlds_per_level: int = 32  # (ours) size of the on-device world bank per training level
    pairs_per_world: int = 32  # (ours) start/goal pairs stored per bank world
    clearance: float = 0.35  # (ours) free margin around start and goal beyond the body radius
    goal_distance: Tuple[float, float] = (0.0, 0.0)  # start-goal distance range; (0, 0) = levels'

    # Robot (paper IV-A): TurtleBot3-like unicycle.
    dt: float = 0.1
    v_max: float = 1.0
    w_max: float = 1.0
    robot_radius: float = 0.2
    lin_acc_max: float = 2.0  # m/s^2 (ours)
    ang_acc_max: float = 4.0  # rad/s^2 (ours)

    # LiDAR (paper IV-A: VLP16, 360 degrees, 6 m).
    n_beams: int = 360
    max_range: float = 6.0
    raycast_iters: int = 32  # (ours) sphere-trace + cell-walk iterations; see envs/raycast.py
    raycast_unroll: int = 0  # (ours) loop unroll factor; 0 = by backend (8 on CPU, 1 on GPU)
    n_segments: int = 32  # eq. 1, d (divisible by 4); the paper's Fig. 3 uses 32
    segmentation: str = "direction"  # "direction" (eq. 1) or "uniform"
    # (ours) "min": each segment's minimum range (eq. 1); "min+mean": its minimum and its mean,
    # 2d values: a gap narrower than a segment leaves the minimum at the wall and lifts the
    # mean (envs/gap_view.py measures what each shows, `python -m ctsac_jax.bench gaps`).
    lidar_features: str = "min"
    # (ours) the last commanded action, as the policy output it, at the end of the observation:
    # under an action delay the command the robot is about to execute is not yet in v and w.
    obs_last_action: bool = False
    # (ours) Memory of progress, two values after the goal angle: how far the robot now is
    # beyond the closest it has come to the goal in this episode, min(d - d_best,
    # goal_dist_clip) / goal_dist_scale, and the steps since that closest approach last
    # improved, / progress_memory_steps, clipped at 1 (what a Bug algorithm keeps). Without
    # it a policy on a long detour (T4: a wall whose gap is beyond the LiDAR's range) cannot
    # tell following the wall away from the goal from turning back and forth (LEVEL3 19-20).
    obs_progress_memory: bool = False
    progress_memory_steps: int = 500
    # (ours) Memory of where the robot has been, visit_sectors + 1 values after the progress
    # memory: its position stored every visit_stride steps in a ring of visit_slots, and of
    # those stored, the share within visit_near m of it now, then per sector of the robot frame
    # (sector 0 centred ahead, counter-clockwise) the share between visit_near and
    # visit_radius m in that direction. The progress memory says that a detour is failing, not
    # where the robot already looked: the loops on T2, T4 and T6 (LEVEL3 20) drive the same
    # corridor up and down. Needs odometry on a robot; not exported (ctsac-export refuses it).
    obs_visit_memory: bool = False
    visit_stride: int = 10
    visit_slots: int = 60
    visit_sectors: int = 8
    visit_near: float = 1.0  # m
    visit_radius: float = 5.0  # m

    # Goal and episode.
    goal_radius: float = 0.4  # SPEC: 0.35-0.45 m
    max_steps: Tuple[int, ...] = (300, 450, 500, 600, 700, 900)  # per level, original code
    eval_max_steps: int = 1000  # paper IV-A
    # (ours) Observation of the goal distance: min(d_t, goal_dist_clip) / goal_dist_scale, in
    # [0, 1]. Levels 4-6 draw start-goal pairs up to 22 m and about 26 m apart (envs/worlds.py),
    # 14% of levels 5-6's beyond the clip, so every value the observation can take, for any goal
    # in a 20 x 20 m world (28.3 m diagonal) or a farther one elsewhere, is one that training
    # shows. Until ccf13c3: d_t / 10, clipped at 3, of which training saw at most 1.8.
    goal_dist_scale: float = 23.0
    goal_dist_clip: float = 23.0  # m

    # Reward, eq. 2-7. The paper writes +lambda4*r2; we subtract it (SPEC 1).
    lambda1: float = 120.0  # goal
    lambda2: float = 100.0  # collision
    lambda3: float = 0.125  # turning, |w| > 0.5
    lambda4: float = 0.2  # goal proximity r2 = min(d/10, 1)
    lambda5: float = 0.5  # (ours; the original code's value is not given) obstacle proximity
    lambda6: float = 0.2  # wandering r_p
    lambda7: float = 0.2  # step
    # (ours) progress: lambda_progress * (metres of goal distance gained in the step), on
    # non-terminal steps (envs/reward.py). 0 = the paper's reward.
    lambda_progress: float = 0.0
    # (ours) measure that progress along the shortest free path to the goal instead of the
    # straight line (envs/path_field.py: a path-distance field per stored pair, 0.2 m cells,
    # built with the bank), so the term pulls through a wall's gap instead of into the wall.
    progress_path: bool = False
    # (ours, issue 24) Detour pairs (envs/detour.py): in the levels listed (1-based) this share
    # of each world's pairs gets a start whose free path to the goal is at least detour_ratio
    # times the straight line (the test worlds failed ask for 1.9-2.6, training almost never
    # did); 0 = off, the pairs as drawn. Needs progress_path (the pairs' path fields).
    detour_share: float = 0.0
    detour_levels: Tuple[int, ...] = (4, 5, 6)
    detour_ratio: float = 1.5
    # (ours, issue 24) Serpentine worlds (envs/worlds.py): in the levels listed (1-based) this
    # share of the worlds replaces the level's walls by two parallel walls across the arena,
    # each with one gap, the gaps at opposite ends, so that the way from the first corridor to
    # the third runs the whole length of the middle one (T4's narrow passages, 51 m of path
    # for 20 m of straight line). The levels' walls have two gaps at most a half-arena apart,
    # which asks for no such detour. 0 = off, the levels as drawn.
    serpentine_share: float = 0.0
    serpentine_levels: Tuple[int, ...] = (6,)
    # (ours, issue 24) Dead-end starts (envs/worlds.py _pocket): in the levels listed this share
    # of the worlds holds a pocket 9-13 m deep (deeper than the LiDAR's 6 m), open at one end,
    # in place of the level's walls, and its last DEADEND_PAIRS pairs start inside the pocket
    # near its opening with the goal behind its closed end: the free path leads back out first.
    # T6 starts so (a corridor closed 15 m down); the training levels never did. 0 = off.
    deadend_share: float = 0.0
    deadend_levels: Tuple[int, ...] = (6,)
    turn_threshold: float = 0.5  # eq. 3
    wander_delta: float = 0.4  # eq. 6-7, Manhattan threshold
    # (ours) The paper stores every position; consecutive ones are 0.1 m apart at full speed,
    # so r_p would mostly count the positions just left behind and act as a speed-dependent step
    # penalty. We store every 5th position, keep the last 200 (1000 steps: any episode), and do
    # not count those stored less than 20 steps (2 s) ago: a robot that is still within 0.4 m
    # (Manhattan) of where it was 2 s or more before has stalled (< 0.2 m/s) or come back, which
    # is what the term is meant to punish; driving on at any usable speed counts nothing.
    wander_stride: int = 5
    wander_window: int = 200
    wander_min_age: int = 20

    # Dynamic obstacles: moving discs that appear after a random delay.
    n_dynamic: int = 4  # static maximum; the level decides how many are active
    dynamic_radius: Tuple[float, float] = (0.2, 0.35)
    dynamic_speed: Tuple[float, float] = (0.2, 0.6)
    dynamic_appear_steps: int = 100  # appear uniformly within this many steps

    # Sim-to-real realism, each drawn per episode uniformly within the range.
    range_noise_std: Tuple[float, float] = (0.0, 0.02)  # metres
    beam_dropout: Tuple[float, float] = (0.0, 0.02)  # probability a beam returns max range
    obs_delay: Tuple[int, int] = (0, 1)  # steps, inclusive
    action_delay: Tuple[int, int] = (0, 1)  # steps, inclusive
    velocity_lag: Tuple[float, float] = (0.0, 0.1)  # first-order tracking time constant, s
    slip: Tuple[float, float] = (0.0, 0.05)  # fraction of the commanded velocity lost

    @property
    def grid_size(self) -> int:
        return int(round(self.arena_size / self.cell_size))

    @property
    def path_grid_size(self) -> int:
        """Cells per side of the path-distance fields (envs/path_field.py, env.progress_path):
        PATH_FACTOR x PATH_FACTOR fine cells each."""
        return -(-self.grid_size // PATH_FACTOR)

    @property
    def unroll(self) -> int:
        if self.raycast_unroll:
            return self.raycast_unroll
        import jax

        # Measured (docs/BENCHMARKS.md): on an H100 the rolled loop beats every unroll factor.
        return 8 if jax.default_backend() == "cpu" else 1

    @property
    def n_levels(self) -> int:
        return len(self.max_steps)

    @property
    def lidar_size(self) -> int:
        """LiDAR values of the observation: d (eq. 1) or 2d (env.lidar_features="min+mean")."""
        return self.n_segments * (2 if self.lidar_features == "min+mean" else 1)

    @property
    def feature_size(self) -> int:
        """The observation computed from a scan and the pose: LiDAR, v, w, goal distance and
        angle, the progress and visit memories if asked (what an observation delay holds back)."""
        return (self.lidar_size + 4 + (2 if self.obs_progress_memory else 0)
                + (self.visit_sectors + 1 if self.obs_visit_memory else 0))

    @property
    def obs_size(self) -> int:
        return self.feature_size + (2 if self.obs_last_action else 0)

    @property
    def max_obs_delay(self) -> int:
        return int(self.obs_delay[1])

    @property
    def max_action_delay(self) -> int:
        return int(self.action_delay[1])

    def replace(self, **kw) -> "EnvConfig":
        return validate(dataclasses.replace(self, **kw))


def _range(cfg, name, lo=0.0, hi=math.inf):
    a, b = getattr(cfg, name)
    if not (lo <= a <= b <= hi):
        raise ConfigError(f"env.{name}: expected a range lo <= hi within [{lo}, {hi}], got {(a, b)}")


def validate(cfg: EnvConfig) -> EnvConfig:
    """Checks every field; raises ConfigError naming the first bad one."""

    def need(cond, field, msg):
        if not cond:
            raise ConfigError(f"env.{field}: {msg}, got {getattr(cfg, field)!r}")

    # Shapes and finiteness first, so that no check below fails on them (an IndexError on a
    # one-value range, an OverflowError on an infinite arena).
    for name, typ in typing.get_type_hints(EnvConfig).items():
        v, args = getattr(cfg, name), typing.get_args(typ)
        if args and Ellipsis not in args:
            need(isinstance(v, tuple) and len(v) == len(args), name,
                 f"expected {len(args)} values (lo, hi)")
        if any(isinstance(x, float) and not math.isfinite(x)
               for x in (v if isinstance(v, tuple) else (v,))):
            need(False, name, "must be finite")
    need(cfg.arena_size > 2.0, "arena_size", "must exceed 2 m")
    need(0.01 <= cfg.cell_size <= 0.5, "cell_size", "must lie in [0.01, 0.5] m")
    need(abs(cfg.grid_size * cfg.cell_size - cfg.arena_size) < 1e-6, "cell_size",
         "must divide arena_size")
    need(cfg.grid_size <= MAX_GRID, "arena_size",
         f"arena_size / cell_size must be at most {MAX_GRID} cells per side")
    need(cfg.worlds_per_level >= 1, "worlds_per_level", "must be >= 1")
    need(cfg.pairs_per_world >= 1, "pairs_per_world", "must be >= 1")
    need(4 * cfg.pairs_per_world <= cfg.grid_size ** 2, "pairs_per_world",
         f"must be at most grid cells / 4 = {cfg.grid_size ** 2 // 4} (the generator draws 4 "
         f"candidate cells per pair)")
    need(cfg.clearance >= 0, "clearance", "must be >= 0")
    need(cfg.goal_distance == (0.0, 0.0) or 0 < cfg.goal_distance[0] <= cfg.goal_distance[1],
         "goal_distance", "must be (0, 0) (the levels' ranges) or 0 < lo <= hi")
    need(cfg.dt > 0, "dt", "must be positive")
    need(cfg.v_max > 0, "v_max", "must be positive")
    need(cfg.w_max > 0, "w_max", "must be positive")
    need(0 < cfg.robot_radius < 1.0, "robot_radius", "must lie in (0, 1) m")
    need(cfg.lin_acc_max > 0, "lin_acc_max", "must be positive")
    need(cfg.ang_acc_max > 0, "ang_acc_max", "must be positive")
    need(cfg.n_beams >= 4, "n_beams", "must be >= 4")
    need(cfg.max_range > cfg.cell_size, "max_range", "must exceed one cell")
    need(1 <= cfg.raycast_iters <= 4096, "raycast_iters", "must lie in [1, 4096]")
    need(cfg.raycast_unroll >= 0, "raycast_unroll", "must be >= 0 (0 = by backend)")
    need(cfg.n_segments >= 8 and cfg.n_segments % 4 == 0, "n_segments",
         "eq. 1 needs d divisible by 4 and at least 8")
    need(cfg.segmentation in ("direction", "uniform"), "segmentation",
         "must be 'direction' or 'uniform'")
    need(cfg.lidar_features in ("min", "min+mean"), "lidar_features",
         "must be 'min' (eq. 1) or 'min+mean'")
    need(cfg.goal_radius > 0, "goal_radius", "must be positive")
    need(len(cfg.max_steps) == 6 and all(int(m) > 0 for m in cfg.max_steps), "max_steps",
         "must list six positive episode lengths, one per level")
    need(cfg.eval_max_steps > 0, "eval_max_steps", "must be positive")
    need(cfg.goal_dist_scale > 0, "goal_dist_scale", "must be positive")
    need(cfg.goal_dist_clip > 0, "goal_dist_clip", "must be positive")
    need(cfg.turn_threshold >= 0, "turn_threshold", "must be >= 0")
    need(0 <= cfg.detour_share <= 1, "detour_share", "must lie in [0, 1] (0: off)")
    need(cfg.detour_ratio >= 1, "detour_ratio", "must be >= 1 (path over straight line)")
    need(len(cfg.detour_levels) >= 1 and all(isinstance(x, int) and 1 <= x <= 6 for x in cfg.detour_levels),
         "detour_levels", "must list levels among 1-6")
    need(0 <= cfg.serpentine_share <= 1, "serpentine_share", "must lie in [0, 1] (0: off)")
    need(len(cfg.serpentine_levels) >= 1
         and all(isinstance(x, int) and 1 <= x <= 6 for x in cfg.serpentine_levels),
         "serpentine_levels", "must list levels among 1-6")
    need(0 <= cfg.deadend_share <= 1, "deadend_share", "must lie in [0, 1] (0: off)")
    need(len(cfg.deadend_levels) >= 1
         and all(isinstance(x, int) and 1 <= x <= 6 for x in cfg.deadend_levels),
         "deadend_levels", "must list levels among 1-6")
    need(cfg.detour_share == 0 or cfg.progress_path, "detour_share",
         "detour pairs are chosen on the pairs' path fields: set env.progress_path=true")
    for lam in ("lambda1", "lambda2", "lambda3", "lambda4", "lambda5", "lambda6", "lambda7",
                "lambda_progress"):
        need(getattr(cfg, lam) >= 0, lam, "reward weights are magnitudes and must be >= 0")
    need(cfg.wander_delta >= 0, "wander_delta", "must be >= 0")
    need(cfg.wander_stride >= 1, "wander_stride", "must be >= 1")
    need(cfg.wander_window >= 1, "wander_window", "must be >= 1")
    need(isinstance(cfg.progress_memory_steps, int) and cfg.progress_memory_steps >= 1,
         "progress_memory_steps", "must be an integer >= 1")
    for k in ("visit_stride", "visit_slots", "visit_sectors"):
        need(isinstance(getattr(cfg, k), int) and getattr(cfg, k) >= 1, k,
             "must be an integer >= 1")
    need(cfg.visit_radius > 0, "visit_radius", "must be > 0 m")
    need(0 <= cfg.visit_near < cfg.visit_radius, "visit_near",
         "must lie in [0, visit_radius): the near share and the sectors' ring")
    need(cfg.wander_min_age >= 0, "wander_min_age", "must be >= 0")
    need(0 <= cfg.n_dynamic <= cfg.pairs_per_world, "n_dynamic",
         "must lie in [0, pairs_per_world] (discs start at distinct spawn points)")
    need(cfg.dynamic_appear_steps >= 1, "dynamic_appear_steps", "must be >= 1")
    _range(cfg, "dynamic_radius", 0.01, 2.0)
    _range(cfg, "dynamic_speed", 0.0, 5.0)
    _range(cfg, "range_noise_std", 0.0, 1.0)
    _range(cfg, "beam_dropout", 0.0, 1.0)
    _range(cfg, "obs_delay", 0, 50)
    _range(cfg, "action_delay", 0, 50)
    _range(cfg, "velocity_lag", 0.0, 10.0)
    _range(cfg, "slip", 0.0, 0.9)
    # Every segment must own at least one beam (the original code's bins never filled).
    from envs.lidar import segment_layout  # local import: lidar imports this module

    try:
        segment_layout(cfg.n_beams, cfg.n_segments, cfg.segmentation)
    except ValueError as e:
        raise ConfigError(f"env.n_beams: {e}") from None
    return cfg
