"""NavEnv: goal-oriented LiDAR navigation in procedural grid worlds, brax `Env` interface.

One robot per call; `jax.vmap` runs many. The world bank is an explicit argument of the pure
`reset_with` / `step_with` (so that a jitted trainer passes it as a buffer, not a constant);
`reset` / `step` close over `self.bank` for brax users.

Observation (size d + 4), the normalisation the exported policy must repeat on real scans:
  [segment minima / max_range (d values, in segment order of envs.lidar),
   (env.lidar_features="min+mean": then the segment means / max_range, d more),
   v / v_max, w / w_max, min(d_goal, goal_dist_clip) / goal_dist_scale, angle to goal / pi,
   (env.obs_progress_memory: then min(d_goal - d_best, goal_dist_clip) / goal_dist_scale and
   min(steps since d_best last fell, progress_memory_steps) / progress_memory_steps, d_best the
   least goal distance of the episode so far, the start's included),
   (env.obs_visit_memory: then visit_sectors + 1 shares of the positions stored every
   visit_stride steps of this episode (the last visit_slots of them, / visit_slots): within
   visit_near m, then per sector of the robot frame between visit_near and visit_radius m),
   (env.obs_last_action: then the last action the policy output, in [-1, 1]^2, (-1, 0) at
   an episode's start: the stopped command)]
The angle to the goal is in the robot frame, counter-clockwise positive, in [-1, 1). An
observation delay holds back everything but the last action, which the policy knows at once.

Auto-reset: when an episode ends (goal, collision or time-out) the returned state is a fresh
episode in a newly drawn world of a level drawn from `state.info['level_probs']`; `done`, the
reward and the episode metrics describe the episode that just ended, and `obs` is the first
observation of the new one (as brax's AutoResetWrapper does, but drawing a new world instead of
replaying the first). Only the new pose is scanned, so the ending episode's last observation
is not produced: trainers must not bootstrap through a time-out transition
(`info['truncation']`), as brax's SAC does.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
from typing import Optional

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from envs import lidar, path_field, raycast, reward as reward_mod, robot as robot_mod
from envs.config import EnvConfig, validate
from envs.robot import Robot
from envs.worlds import WorldBank

# brax imports mujoco.mjx, whose warp backend prints "Failed to import warp: No module named
# 'warp'" and the same for mujoco_warp to stdout wherever the optional GPU package warp is
# absent (everywhere we run: the MJX check, envs/mjx_env.py, uses MJX's JAX backend, not warp).
# Those two lines are dropped; anything else the import prints (warp present but broken, say)
# is passed on.
_WARP_ABSENT = re.compile(r"Failed to import (mujoco_)?warp: No module named '?warp'?\s*")


@contextlib.contextmanager
def drop_warp_notices():
    """Runs an import that may pull in mujoco.mjx (brax, envs.mjx_scene) without the two
    'warp absent' lines; whatever else it prints is passed on."""
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            yield
    finally:
        rest = [ln for ln in out.getvalue().splitlines() if not _WARP_ABSENT.fullmatch(ln)]
        if rest:
            print("\n".join(rest), file=sys.stdout)


def _import_brax_env():
    with drop_warp_notices():
        from brax.envs.base import Env, State as BraxState
    return Env, BraxState


try:  # brax is a declared dependency; the fallback keeps the env usable where it is absent
    _BraxEnv, State = _import_brax_env()
except ImportError:  # pragma: no cover - exercised on machines without brax
    import abc

    @flax.struct.dataclass
    class State:
        pipeline_state: object
        obs: jax.Array
        reward: jax.Array
        done: jax.Array
        metrics: dict = flax.struct.field(default_factory=dict)
        info: dict = flax.struct.field(default_factory=dict)

    class _BraxEnv(abc.ABC):
        @property
        def unwrapped(self):
            return self


EPISODE_METRICS = ("success", "collision", "timeout", "episode_length", "time_to_goal",
                   "episode_return", "path_length", "level")


@flax.struct.dataclass
class NavState:
    robot: Robot
    goal: jax.Array  # (2,)
    world: jax.Array  # int32 index into the bank
    pair: jax.Array  # int32 index of the start/goal pair in the world's list
    level: jax.Array  # int32, 0-based
    t: jax.Array  # int32 steps taken in this episode
    dyn_pos: jax.Array  # (K, 2)
    dyn_vel: jax.Array  # (K, 2)
    dyn_rad: jax.Array  # (K,)
    dyn_appear: jax.Array  # (K,) int32 step at which the disc appears
    dyn_on: jax.Array  # (K,) bool, the disc exists in this episode
    hist: jax.Array  # (H, 2) ring of stored positions for the wandering penalty
    hist_t: jax.Array  # (H,) int32 step at which each was stored
    hist_n: jax.Array  # int32 positions stored in this episode (slot hist_n % H is next)
    obs_buf: jax.Array  # (max_obs_delay + 1, obs) newest first
    obs_delay: jax.Array  # int32
    act_buf: jax.Array  # (max_action_delay + 1, 2) newest first
    act_delay: jax.Array  # int32
    noise_std: jax.Array
    dropout: jax.Array
    lag_tau: jax.Array
    slip: jax.Array
    min_range: jax.Array  # clean minimum range of the last scan, m
    d_best: jax.Array  # least goal distance of this episode so far, m (progress memory)
    since_best: jax.Array  # int32 steps since d_best last fell
    trail: jax.Array  # (visit_slots, 2) ring of positions for the visit memory ((1, 2) if off)
    trail_n: jax.Array  # int32 positions stored in this episode (slot trail_n % slots is next)
    ep_return: jax.Array
    path_len: jax.Array
    key: jax.Array


def progress_memory(cfg: EnvConfig, dist, d_best, since_best):
    """env.obs_progress_memory's two values: the retreat from the closest approach to the goal
    and the time since it, both in [0, 1]."""
    back = jnp.minimum(dist - d_best, cfg.goal_dist_clip) / cfg.goal_dist_scale
    n = cfg.progress_memory_steps
    return jnp.stack([jnp.maximum(back, 0.0), jnp.minimum(since_best, n).astype(jnp.float32) / n])


def visit_memory(cfg: EnvConfig, pos, theta, trail, trail_n):
    """env.obs_visit_memory's visit_sectors + 1 values: of the stored positions, the share
    within visit_near m of pos, then per sector of the robot frame (sector j centred at
    2 pi j / S, counter-clockwise) the share between visit_near and visit_radius m."""
    n_slots, S = trail.shape[0], cfg.visit_sectors
    held = jnp.arange(n_slots) < trail_n
    rel = trail - pos
    r = jnp.linalg.norm(rel, axis=-1)
    bearing = jnp.arctan2(rel[:, 1], rel[:, 0]) - theta
    sector = jnp.floor(jnp.mod(bearing + jnp.pi / S, 2 * jnp.pi) / (2 * jnp.pi / S))
    sector = jnp.clip(sector.astype(jnp.int32), 0, S - 1)
    near = held & (r < cfg.visit_near)
    ring = held & (r >= cfg.visit_near) & (r < cfg.visit_radius)
    per = jnp.sum(ring[:, None] & (sector[:, None] == jnp.arange(S)), axis=0)
    return jnp.concatenate([jnp.sum(near)[None], per]).astype(jnp.float32) / n_slots


def visit_store(cfg: EnvConfig, trail, trail_n, pos, t):
    """The ring after step t: pos stored when t is a multiple of visit_stride."""
    store = (t % cfg.visit_stride) == 0
    slot = trail_n % trail.shape[0]
    trail = jnp.where(store, trail.at[slot].set(pos), trail)
    return trail, trail_n + store.astype(jnp.int32)


def _active_discs(s: NavState):
    return s.dyn_on & (s.t >= s.dyn_appear)


class NavEnv(_BraxEnv):
    """brax-compatible environment; see the module docstring for observation and reset rules."""

    def __init__(self, cfg: EnvConfig = EnvConfig(), bank: Optional[WorldBank] = None,
                 key: Optional[jax.Array] = None, episode_steps: Optional[int] = None,
                 level_probs=None):
        self.cfg = validate(cfg)
        if bank is None:
            from envs.worlds import build_bank

            bank = build_bank(jax.random.PRNGKey(0) if key is None else key, self.cfg)
        self.bank = bank
        self.episode_steps = episode_steps  # None: the level's max_steps
        n_levels = int(bank.level_count.shape[0])
        if level_probs is None:
            level_probs = np.ones(n_levels) / n_levels
        self.default_level_probs = jnp.asarray(level_probs, jnp.float32)
        self._table = lidar.segment_layout(cfg.n_beams, cfg.n_segments, cfg.segmentation)
        self._angles = jnp.asarray(lidar.beam_angles(cfg.n_beams), jnp.float32)
        self._max_steps = jnp.asarray(cfg.max_steps, jnp.int32)

    # ---- brax interface -------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self.cfg.obs_size

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "grid2d"

    def reset(self, rng: jax.Array) -> State:
        return self.reset_with(self.bank, rng, self.default_level_probs)

    def step(self, state: State, action: jax.Array) -> State:
        return self.step_with(self.bank, state, action)

    # ---- pure functions of the bank ---------------------------------------------------------
    def _draw_episode(self, bank: WorldBank, key, level_probs, world=None) -> NavState:
        """A new episode's state (its observation buffers are filled by the caller)."""
        cfg = self.cfg
        ks = jax.random.split(key, 16)
        if world is None:
            level = jax.random.categorical(ks[0], jnp.log(level_probs + 1e-30)).astype(jnp.int32)
            world = bank.level_start[level] + jax.random.randint(ks[1], (), 0,
                                                                   bank.level_count[level])
        else:
            world = jnp.asarray(world, jnp.int32)
            level = jnp.sum(bank.level_start <= world).astype(jnp.int32) - 1
        pair = jax.random.randint(ks[2], (), 0, jnp.maximum(bank.n_pairs[world], 1))
        start_goal = bank.pairs[world, pair]
        start, goal = start_goal[:2], start_goal[2:]
        h = bank.heading[world]
        heading = jnp.where(jnp.isnan(h), jax.random.uniform(ks[3], (), minval=-jnp.pi,
                                                             maxval=jnp.pi), h)
        K = cfg.n_dynamic
        # Discs start at the world's spawn points, away from this start and goal.
        q = jax.random.choice(ks[4], bank.spawn.shape[1], (K,), replace=False)
        pts = bank.spawn[world, q]
        far = (jnp.linalg.norm(pts - start, axis=-1) > 1.5) & (
            jnp.linalg.norm(pts - goal, axis=-1) > 1.0)
        ang = jax.random.uniform(ks[6], (K,), minval=-jnp.pi, maxval=jnp.pi)
        speed = jax.random.uniform(ks[7], (K,), minval=cfg.dynamic_speed[0],
                                   maxval=cfg.dynamic_speed[1])
        u = lambda k, r: jax.random.uniform(k, (), minval=r[0], maxval=r[1])  # noqa: E731
        ri = lambda k, r: jax.random.randint(k, (), r[0], r[1] + 1)  # noqa: E731
        return NavState(
            robot=Robot(x=start[0], y=start[1], theta=heading, v=jnp.zeros(()), w=jnp.zeros(())),
            goal=goal, world=world, pair=pair.astype(jnp.int32), level=level,
            t=jnp.zeros((), jnp.int32),
            dyn_pos=pts, dyn_vel=speed[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1),
            dyn_rad=jax.random.uniform(ks[8], (K,), minval=cfg.dynamic_radius[0],
                                       maxval=cfg.dynamic_radius[1]),
            dyn_appear=jax.random.randint(ks[9], (K,), 0, cfg.dynamic_appear_steps),
            dyn_on=(jnp.arange(K) < bank.n_dynamic[world]) & far,
            hist=jnp.zeros((cfg.wander_window, 2)), hist_t=jnp.zeros((cfg.wander_window,),
                                                                     jnp.int32),
            hist_n=jnp.zeros((), jnp.int32),
            obs_buf=jnp.zeros((cfg.max_obs_delay + 1, cfg.feature_size)),
            obs_delay=ri(ks[10], cfg.obs_delay),
            act_buf=jnp.zeros((cfg.max_action_delay + 1, 2)).at[:, 0].set(-1.0),
            act_delay=ri(ks[11], cfg.action_delay),
            noise_std=u(ks[12], cfg.range_noise_std), dropout=u(ks[14], cfg.beam_dropout),
            lag_tau=u(ks[13], cfg.velocity_lag), slip=u(ks[15], cfg.slip),
            min_range=jnp.full((), cfg.max_range), ep_return=jnp.zeros(()),
            d_best=jnp.linalg.norm(goal - start), since_best=jnp.zeros((), jnp.int32),
            trail=jnp.zeros((cfg.visit_slots if cfg.obs_visit_memory else 1, 2)),
            trail_n=jnp.zeros((), jnp.int32),
            path_len=jnp.zeros(()), key=jax.random.fold_in(key, 7))

    def _scan(self, bank: WorldBank, s: NavState, key):
        """Clean ranges (B,) and the corrupted ones the robot perceives."""
        cfg = self.cfg
        G = cfg.grid_size
        p = s.robot.pos
        ang = s.robot.theta + self._angles
        r = raycast.cast_grid(bank.field.reshape(-1), s.world * (G * G), G, cfg.cell_size, p,
                              ang, cfg.max_range, cfg.raycast_iters, cfg.unroll)
        if cfg.n_dynamic:
            r = jnp.minimum(r, raycast.cast_discs(p, ang, s.dyn_pos, s.dyn_rad, _active_discs(s),
                                                  cfg.max_range))
        return r, lidar.corrupt(key, r, s.noise_std, s.dropout, cfg.max_range)

    def scan(self, bank: WorldBank, state: State, key):
        """(clean, perceived) ranges (n_beams,) at the state's pose; beam angles in the robot
        frame are envs.lidar.beam_angles(cfg.n_beams). For classical planners and pictures."""
        return self._scan(bank, state.pipeline_state, key)

    def _features(self, s: NavState, ranges):
        cfg = self.cfg
        segs = lidar.cluster(ranges, self._table) / cfg.max_range
        if cfg.lidar_features == "min+mean":
            segs = jnp.concatenate([segs, lidar.cluster_mean(ranges, self._table) / cfg.max_range])
        rel = s.goal - s.robot.pos
        dist = jnp.linalg.norm(rel)
        angle = robot_mod.wrap_angle(jnp.arctan2(rel[1], rel[0]) - s.robot.theta)
        tail = jnp.stack([s.robot.v / cfg.v_max, s.robot.w / cfg.w_max,
                          jnp.minimum(dist, cfg.goal_dist_clip) / cfg.goal_dist_scale,
                          angle / jnp.pi])
        if cfg.obs_progress_memory:
            tail = jnp.concatenate([tail, progress_memory(cfg, dist, s.d_best, s.since_best)])
        if cfg.obs_visit_memory:
            tail = jnp.concatenate([tail, visit_memory(cfg, s.robot.pos, s.robot.theta, s.trail,
                                                       s.trail_n)])
        return jnp.concatenate([segs, tail])

    def _observe_new(self, bank, s: NavState, key):
        clean, noisy = self._scan(bank, s, key)
        obs = self._features(s, noisy)
        s = s.replace(obs_buf=jnp.broadcast_to(obs, s.obs_buf.shape), min_range=clean.min())
        return s, self._with_action(obs, s.act_buf[0])

    def _with_action(self, features, action):
        """The observation: the (possibly delayed) features, then the last action if asked."""
        if not self.cfg.obs_last_action:
            return features
        return jnp.concatenate([features, action.astype(features.dtype)])

    def reset_with(self, bank: WorldBank, rng, level_probs=None, world=None) -> State:
        """A new episode; `world` pins the bank world (evaluation), else the level is drawn."""
        if level_probs is None:
            level_probs = self.default_level_probs
        k1, k2 = jax.random.split(rng)
        s, obs = self._observe_new(bank, self._draw_episode(bank, k1, level_probs, world), k2)
        zero = jnp.zeros(())
        metrics = {k: zero for k in EPISODE_METRICS}
        metrics.update({reward_mod.term_key(k): zero for k in reward_mod.TERMS})
        info = {"truncation": zero, "level_probs": jnp.asarray(level_probs, jnp.float32),
                "first": jnp.ones(())}
        return State(pipeline_state=s, obs=obs, reward=zero, done=zero, metrics=metrics,
                     info=info)

    def _drive(self, bank: WorldBank, s: NavState, v_cmd, w_cmd):
        """One control period of the robot under the command: (the state with the robot moved,
        whether its body now overlaps an occupied cell). envs/mjx_env.py replaces this with
        physics."""
        cfg = self.cfg
        G = cfg.grid_size
        rb = robot_mod.step(s.robot, v_cmd, w_cmd, s.lag_tau, s.slip, cfg)
        wall = raycast.body_distance(bank.occ.reshape(-1), s.world * (G * G), G, cfg.cell_size,
                                     rb.pos, int(np.ceil(cfg.robot_radius / cfg.cell_size)) + 1)
        return s.replace(robot=rb), wall < cfg.robot_radius

    def _progress_dists(self, bank: WorldBank, s: NavState, rb: Robot, d_prev, d_goal):
        """(before, after) goal distances the progress term measures: along the free path
        where env.progress_path is on and the bank has its fields, else None (straight line).
        A pose with no free coarse cell around it (at a wall, by a cell) reads the straight
        line for both, so one step never mixes the two."""
        if not self.cfg.progress_path or bank.goal_path is None:
            return None
        dist = bank.goal_path[s.world, s.pair]
        before = path_field.lookup(dist, s.robot.pos, self.cfg)
        after = path_field.lookup(dist, rb.pos, self.cfg)
        ok = (before < path_field.UNREACHABLE) & (after < path_field.UNREACHABLE)
        return jnp.where(ok, before, d_prev), jnp.where(ok, after, d_goal)

    def step_with(self, bank: WorldBank, state: State, action, auto_reset: bool = True,
                  lam: dict | None = None) -> State:
        """One step; `lam` overrides the reward weights (envs.reward.weights, may be traced)."""
        cfg = self.cfg
        s: NavState = state.pipeline_state
        key, k_noise, k_reset = jax.random.split(s.key, 3)
        act_buf = jnp.concatenate([action[None].astype(jnp.float32), s.act_buf[:-1]])
        v_c, w_c = robot_mod.command(act_buf[s.act_delay], cfg)
        driven, wall_hit = self._drive(bank, s, v_c, w_c)
        rb = driven.robot
        t = s.t + 1

        # Dynamic discs move and reverse where their next position would overlap a wall.
        G = cfg.grid_size
        on = s.dyn_on & (t >= s.dyn_appear)
        nxt = s.dyn_pos + s.dyn_vel * cfg.dt
        cell = jnp.clip((nxt / cfg.cell_size).astype(jnp.int32), 0, G - 1)
        blocked = raycast.clearance(bank.field[s.world, cell[:, 1], cell[:, 0]],
                                    cfg.cell_size) < s.dyn_rad
        dyn_pos = jnp.where((on & ~blocked)[:, None], nxt, s.dyn_pos)
        dyn_vel = jnp.where(blocked[:, None], -s.dyn_vel, s.dyn_vel)

        disc_gap = jnp.linalg.norm(dyn_pos - rb.pos, axis=-1) - s.dyn_rad
        collided = wall_hit | jnp.any(on & (disc_gap < cfg.robot_radius))
        d_goal = jnp.linalg.norm(s.goal - rb.pos)
        reached = (d_goal < cfg.goal_radius) & ~collided
        limit = (self._max_steps[s.level] if self.episode_steps is None
                 else jnp.asarray(self.episode_steps, jnp.int32))
        timeout = (t >= limit) & ~collided & ~reached
        done = collided | reached | timeout

        r_p = reward_mod.wander_count(rb.pos, s.hist, s.hist_t, s.hist_n, t, cfg.wander_delta,
                                      cfg.wander_min_age)
        hist, hist_t, hist_n = reward_mod.wander_store(s.hist, s.hist_t, s.hist_n, rb.pos, t,
                                                       cfg.wander_stride)

        closer = d_goal < s.d_best
        if cfg.obs_visit_memory:
            driven = driven.replace(**dict(zip(("trail", "trail_n"), visit_store(
                cfg, s.trail, s.trail_n, rb.pos, t))))
        moved = driven.replace(t=t, dyn_pos=dyn_pos, dyn_vel=dyn_vel, hist=hist,
                               d_best=jnp.minimum(d_goal, s.d_best),
                               since_best=jnp.where(closer, 0, s.since_best + 1),
                               hist_t=hist_t, hist_n=hist_n, act_buf=act_buf, key=key,
                               path_len=s.path_len + jnp.linalg.norm(rb.pos - s.robot.pos))
        if auto_reset:
            fresh = self._draw_episode(bank, k_reset, state.info["level_probs"])
            nxt_s = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, moved)
        else:
            nxt_s = moved
        clean, noisy = self._scan(bank, nxt_s, k_noise)
        # On a time-out the new pose is not scanned: r3 uses the last scan of the episode.
        min_l = jnp.where(done, s.min_range, clean.min())
        d_prev = jnp.linalg.norm(s.goal - s.robot.pos)
        rew, terms = reward_mod.reward(cfg, reached, collided, rb.w, d_goal, min_l, r_p, lam,
                                       d_prev, self._progress_dists(bank, s, rb, d_prev, d_goal))
        obs_now = self._features(nxt_s, noisy)
        pushed = jnp.concatenate([obs_now[None], nxt_s.obs_buf[:-1]])
        started = done if auto_reset else jnp.zeros((), bool)
        obs_buf = jnp.where(started, jnp.broadcast_to(obs_now, pushed.shape), pushed)
        ep_return = s.ep_return + rew
        nxt_s = nxt_s.replace(obs_buf=obs_buf, min_range=clean.min(),
                              ep_return=jnp.where(started, 0.0, ep_return))
        f = lambda b: b.astype(jnp.float32)  # noqa: E731
        metrics = {reward_mod.term_key(k): v for k, v in terms.items()}
        metrics.update(success=f(reached), collision=f(collided), timeout=f(timeout),
                       episode_length=f(t), time_to_goal=jnp.where(reached, t * cfg.dt, 0.0).astype(jnp.float32),
                       episode_return=ep_return, path_length=moved.path_len, level=f(s.level))
        info = dict(state.info, truncation=f(timeout), first=f(started))
        obs = self._with_action(obs_buf[nxt_s.obs_delay], nxt_s.act_buf[0])
        return state.replace(pipeline_state=nxt_s, obs=obs, reward=rew,
                             done=f(done), metrics=metrics, info=info)
