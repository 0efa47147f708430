"""The trained CTSAC policy in plain PyTorch, for a robot: no JAX needed (torch and numpy only).

    from ctsac_jax.torch_policy import load_policy
    policy = load_policy("policy.pt")          # written by `ctsac-export RUN_DIR --out policy.pt`
    policy.reset()                             # a new goal: forget the history
    v, w = policy.act(ranges, angles, v_odom, w_odom, goal=(gx, gy))

Inputs, as a LaserScan and odometry give them:
  ranges   (n,) metres, any beam count and order; inf, NaN or <= 0 mean "no return"
  angles   (n,) radians in the robot frame, counter-clockwise, 0 = heading (any 2*pi offset)
  v, w     measured linear (m/s) and angular (rad/s) velocity
  goal     (x, y) in the robot frame (x ahead, y left), metres; or goal_dist= and goal_angle=
Output: the command (v, w) with v in [0, v_max], w in [-w_max, w_max].

The state is built exactly as the simulator builds it (envs/nav_env.py, envs/lidar.py):
  [segment minima / max_range (d values, direction-aware segments of eq. 1, or uniform),
   (lidar_features "min+mean": the segment means / max_range, d more),
   v / v_max, w / w_max, min(d_goal, goal_dist_clip) / goal_dist_scale, angle to goal / pi,
   (obs_progress_memory: min(d_goal - d_best, goal_dist_clip) / goal_dist_scale and
    min(steps since d_best last fell, progress_memory_steps) / progress_memory_steps, d_best
    the least goal distance since reset(); step() updates them, one call a control period),
   (obs_last_action: the policy's own last action in [-1, 1]^2, (-1, 0) after reset())]
(files exported before goal_dist_clip existed clip at 3 * goal_dist_scale, as their simulator did)
and the policy reads the robot's last T states of the current goal (padding before the first).

Module layout (mirrors ctsac_jax/networks.py; eval mode, so no dropout anywhere):
  TransformerActor  CTSAC / TSAC actor: embed, sinusoidal positions, encoder and decoder
                    blocks (post-LayerNorm), running mean over visible steps + embedding, heads
  MLPActor          CSAC actor (per-step MLP -> mu, log_std)
  TD3Actor          TD3 actor (per-step MLP, action tanh(out); deterministic: log_std = -inf)
  ScanPolicy        an actor + the LiDAR preprocessing + the history: what TorchScript saves,
                    with methods reset(), state(...), step(...) callable from C++
  NavPolicy         the Python front end: checks inputs, accepts goal formats, returns floats
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import re
import time
import zipfile
from typing import List, Tuple

import numpy as np
import torch
from torch import Tensor, nn

FORMAT = "ctsac-jax-torch-policy"
VERSION = 2  # 2: the file carries a SHA-256 of its config and weights
ARCHITECTURES = ("transformer", "mlp", "td3")
LN_EPS = 1e-6  # flax.linen.LayerNorm's default (torch's is 1e-5)


class PolicyFileError(ValueError):
    """A policy file is missing, damaged or of another kind; the message says which, in one line."""


# ---- LiDAR geometry (the same numbers as envs/lidar.py, which needs JAX to import) -----------
def segment_spans(d: int, mode: str = "direction") -> np.ndarray:
    """Angular span of each of the d segments (paper eq. 1, or uniform); they sum to 2*pi."""
    if mode == "uniform":
        return np.full(d, 2 * np.pi / d)
    if mode != "direction":
        raise ValueError(f"segmentation must be 'direction' or 'uniform', got {mode!r}")
    if d % 4:
        raise ValueError(f"eq. 1 needs the segment count divisible by 4, got {d}")
    narrow = 4 * np.pi / (3 * d - 4)
    wide = 4 * np.pi * (3 * d - 8) / (d * (3 * d - 4))
    return np.array([narrow] * (3 * d // 4) + [wide] * (d - 3 * d // 4))


def segment_edges(d: int, mode: str = "direction") -> np.ndarray:
    """d+1 edge angles; the front block (or segment 0 when uniform) is centred on the heading."""
    spans = segment_spans(d, mode)
    start = -spans[0] / 2 if mode == "uniform" else -spans[: 3 * d // 4].sum() / 2
    return start + np.concatenate([[0.0], np.cumsum(spans)])


def beam_angles(n_beams: int) -> np.ndarray:
    """The simulated LiDAR's beam angles (envs.lidar.beam_angles)."""
    return -np.pi + (np.arange(n_beams) + 0.5) * (2 * np.pi / n_beams)


def scan_angles(angle_min: float, angle_increment: float, n: int) -> np.ndarray:
    """Beam angles of a ROS LaserScan (add the sensor's yaw if it is not mounted facing ahead)."""
    return angle_min + angle_increment * np.arange(n, dtype=np.float64)


def sinusoid(T: int, E: int) -> Tensor:
    """Positional encoding of networks.sinusoid (computed in float64, stored as float32)."""
    pos = np.arange(T)[:, None]
    div = np.exp(np.arange(0, E, 2) * (-math.log(10000.0) / E))
    pe = np.zeros((T, E), np.float32)
    pe[:, 0::2] = np.sin(pos * div)
    pe[:, 1::2] = np.cos(pos * div)[:, : E // 2]
    return torch.from_numpy(pe)


# ---- masks (networks.segment_ids / visibility) --------------------------------------------
def segment_ids(first: Tensor, valid: Tensor) -> Tensor:
    """Episode id per step from 'first step of an episode' flags (B, T); padding (not valid)
    gets a unique negative id so that only it sees itself."""
    seg = torch.cumsum(first.to(torch.long), dim=-1)
    pad = -1 - torch.arange(first.shape[-1], device=first.device)
    return torch.where(valid, seg, pad)


def visibility(seg: Tensor) -> Tensor:
    """(B, T, T) bool: step t sees step k iff k <= t and both belong to the same episode."""
    T = seg.shape[-1]
    causal = torch.tril(torch.ones(T, T, dtype=torch.bool, device=seg.device))
    return causal & (seg.unsqueeze(-1) == seg.unsqueeze(-2))


# ---- networks ------------------------------------------------------------------------------
def _attend(q: Tensor, k: Tensor, v: Tensor, vis: Tensor) -> Tensor:
    """q, k, v (B, T, H, dh) -> (B, T, H*dh); attention over the time axis, masked by vis."""
    B, T, H, dh = q.shape
    logits = torch.einsum("bthd,bkhd->bhtk", q, k) / math.sqrt(dh)
    logits = logits.masked_fill(~vis.unsqueeze(1), -1e30)
    w = torch.softmax(logits, dim=-1)
    return torch.einsum("bhtk,bkhd->bthd", w, v).reshape(B, T, H * dh)


class SelfAttention(nn.Module):
    def __init__(self, embed: int, heads: int):
        super().__init__()
        self.heads, self.dh = heads, embed // heads
        self.qkv = nn.Linear(embed, 3 * embed)  # flax DenseGeneral (E, 3, H, dh), flattened
        self.out = nn.Linear(embed, embed)  # flax DenseGeneral (H, dh, E), flattened

    def forward(self, x: Tensor, vis: Tensor) -> Tensor:
        B, T = x.shape[0], x.shape[1]
        qkv = self.qkv(x).reshape(B, T, 3, self.heads, self.dh)
        return self.out(_attend(qkv[:, :, 0], qkv[:, :, 1], qkv[:, :, 2], vis))


class CrossAttention(nn.Module):
    def __init__(self, embed: int, heads: int):
        super().__init__()
        self.heads, self.dh = heads, embed // heads
        self.q = nn.Linear(embed, embed)
        self.kv = nn.Linear(embed, 2 * embed)
        self.out = nn.Linear(embed, embed)

    def forward(self, x: Tensor, memory: Tensor, vis: Tensor) -> Tensor:
        B, T = x.shape[0], x.shape[1]
        q = self.q(x).reshape(B, T, self.heads, self.dh)
        kv = self.kv(memory).reshape(B, T, 2, self.heads, self.dh)
        return self.out(_attend(q, kv[:, :, 0], kv[:, :, 1], vis))


class EncoderBlock(nn.Module):
    """Post-LayerNorm block (networks.Block with cross=False)."""

    def __init__(self, embed: int, heads: int, ff_mult: int):
        super().__init__()
        self.self_att = SelfAttention(embed, heads)
        self.ln_self = nn.LayerNorm(embed, eps=LN_EPS)
        self.ff1 = nn.Linear(embed, ff_mult * embed)
        self.ff2 = nn.Linear(ff_mult * embed, embed)
        self.ln_ff = nn.LayerNorm(embed, eps=LN_EPS)

    def forward(self, x: Tensor, vis: Tensor) -> Tensor:
        x = self.ln_self(x + self.self_att(x, vis))
        return self.ln_ff(x + self.ff2(torch.relu(self.ff1(x))))


class DecoderBlock(nn.Module):
    """Post-LayerNorm block with cross-attention to the encoder output (cross=True)."""

    def __init__(self, embed: int, heads: int, ff_mult: int):
        super().__init__()
        self.self_att = SelfAttention(embed, heads)
        self.ln_self = nn.LayerNorm(embed, eps=LN_EPS)
        self.cross_att = CrossAttention(embed, heads)
        self.ln_cross = nn.LayerNorm(embed, eps=LN_EPS)
        self.ff1 = nn.Linear(embed, ff_mult * embed)
        self.ff2 = nn.Linear(ff_mult * embed, embed)
        self.ln_ff = nn.LayerNorm(embed, eps=LN_EPS)

    def forward(self, x: Tensor, memory: Tensor, vis: Tensor) -> Tensor:
        x = self.ln_self(x + self.self_att(x, vis))
        x = self.ln_cross(x + self.cross_att(x, memory, vis))
        return self.ln_ff(x + self.ff2(torch.relu(self.ff1(x))))


class TransformerActor(nn.Module):
    """networks.TransformerNet(out=2*A) + split_actor: (B, T, D), seg (B, T) -> mu, log_std
    (B, T, A) for every step; acting reads the last step."""

    def __init__(self, obs_dim: int, history: int, embed: int, heads: int, enc_layers: int,
                 dec_layers: int, ff_mult: int, log_std_min: float, log_std_max: float,
                 act_dim: int = 2):
        super().__init__()
        self.embed = nn.Linear(obs_dim, embed)
        self.register_buffer("pos", sinusoid(history, embed), persistent=False)
        self.enc = nn.ModuleList([EncoderBlock(embed, heads, ff_mult) for _ in range(enc_layers)])
        self.dec = nn.ModuleList([DecoderBlock(embed, heads, ff_mult) for _ in range(dec_layers)])
        self.head1 = nn.Linear(2 * embed, embed)
        self.head2 = nn.Linear(embed, 2 * act_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)

    def forward(self, obs: Tensor, seg: Tensor) -> Tuple[Tensor, Tensor]:
        vis = visibility(seg)
        h = self.embed(obs) + self.pos[: obs.shape[1]]
        e = h  # source = target = the embedded input, as the original code
        for blk in self.enc:
            e = blk(e, vis)
        d = h
        for blk in self.dec:
            d = blk(d, e, vis)
        w = vis.to(d.dtype)
        mean = torch.matmul(w / w.sum(-1, keepdim=True), d)  # causal running mean of visible
        f = torch.relu(self.head1(torch.cat([mean, h], -1)))
        mu, log_std = self.head2(f).chunk(2, dim=-1)
        return mu, torch.clamp(log_std, self.log_std_min, self.log_std_max)


class MLP(nn.Module):
    """networks.MLPNet: relu hidden layers, linear output, per step."""

    def __init__(self, obs_dim: int, hidden: List[int], out: int):
        super().__init__()
        widths = [obs_dim] + list(hidden)
        self.fc = nn.ModuleList([nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:])])
        self.out = nn.Linear(widths[-1], out)

    def forward(self, x: Tensor) -> Tensor:
        for layer in self.fc:
            x = torch.relu(layer(x))
        return self.out(x)


class MLPActor(nn.Module):
    """CSAC actor: per-step MLP -> mu, log_std (seg is accepted and ignored)."""

    def __init__(self, obs_dim: int, hidden: List[int], log_std_min: float, log_std_max: float,
                 act_dim: int = 2):
        super().__init__()
        self.net = MLP(obs_dim, hidden, 2 * act_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)

    def forward(self, obs: Tensor, seg: Tensor) -> Tuple[Tensor, Tensor]:
        mu, log_std = self.net(obs).chunk(2, dim=-1)
        return mu, torch.clamp(log_std, self.log_std_min, self.log_std_max)


class TD3Actor(nn.Module):
    """TD3 actor: action = tanh(MLP(obs)) per step. Returned as mu (pre-tanh) with log_std =
    -inf, i.e. std 0, so that every actor means 'action = tanh(mu + std * eps)'."""

    def __init__(self, obs_dim: int, hidden: List[int], act_dim: int = 2):
        super().__init__()
        self.net = MLP(obs_dim, hidden, act_dim)

    def forward(self, obs: Tensor, seg: Tensor) -> Tuple[Tensor, Tensor]:
        mu = self.net(obs)
        return mu, torch.full_like(mu, -math.inf)


def build_actor(cfg: dict) -> nn.Module:
    """The actor module a policy config describes (weights not loaded)."""
    arch = cfg.get("arch")
    if arch == "transformer":
        return TransformerActor(cfg["obs_dim"], cfg["history"], cfg["embed"], cfg["heads"],
                                cfg["enc_layers"], cfg["dec_layers"], cfg["ff_mult"],
                                cfg["log_std_min"], cfg["log_std_max"], cfg["act_dim"])
    if arch == "mlp":
        return MLPActor(cfg["obs_dim"], cfg["hidden"], cfg["log_std_min"], cfg["log_std_max"],
                        cfg["act_dim"])
    if arch == "td3":
        return TD3Actor(cfg["obs_dim"], cfg["hidden"], cfg["act_dim"])
    raise ValueError(f"unknown policy architecture {arch!r} (known: {', '.join(ARCHITECTURES)})")


# ---- the deployable module --------------------------------------------------------------------
class ScanPolicy(nn.Module):
    """Actor + the environment's preprocessing + the last-T-states history, scriptable.

    forward(obs_seq (B, T, D), seg (B, T)) -> (mu, log_std) per step: the actor alone.
    state(ranges, angles, v, w, goal_dist, goal_angle) -> (D,) state vector of one scan.
    step(...same..., deterministic) -> (2,) command [v, w]; pushes the state into the history.
    reset() forgets the history (call it for every new goal).
    """

    def __init__(self, cfg: dict):
        super().__init__()
        self.actor = build_actor(cfg)
        d, T = int(cfg["n_segments"]), int(cfg["history"])
        # files exported before these options existed: eq. 1's minima, no last action
        features = str(cfg.get("lidar_features", "min"))
        if features not in ("min", "min+mean"):
            raise ValueError(f"unknown lidar_features {features!r} (known: min, min+mean)")
        self.with_mean: bool = features == "min+mean"
        self.with_last_action: bool = bool(cfg.get("obs_last_action", False))
        self.with_memory: bool = bool(cfg.get("obs_progress_memory", False))
        self.memory_steps: int = int(cfg.get("progress_memory_steps", 500))
        want = (d * (2 if self.with_mean else 1) + 4 + (2 if self.with_memory else 0)
                + (2 if self.with_last_action else 0))
        if cfg["obs_dim"] != want:
            raise ValueError(f"obs_dim {cfg['obs_dim']} != {want} (n_segments {d}, "
                             f"lidar_features {features}, obs_progress_memory "
                             f"{self.with_memory}, obs_last_action {self.with_last_action})")
        self.n_segments, self.history, self.obs_dim = d, T, want
        self.max_range, self.v_max, self.w_max = (float(cfg["max_range"]), float(cfg["v_max"]),
                                                  float(cfg["w_max"]))
        self.goal_dist_scale = float(cfg["goal_dist_scale"])
        # Older files: the simulator clipped d / goal_dist_scale at 3.
        self.goal_dist_clip = float(cfg.get("goal_dist_clip", 3.0 * self.goal_dist_scale))
        edges = segment_edges(d, cfg["segmentation"])
        # float64, as envs.lidar assigns the simulated beams (numpy float64): same segment
        # for every angle, including those within float32 rounding of an edge.
        self.register_buffer("edge0", torch.tensor(edges[0], dtype=torch.float64), False)
        self.register_buffer("inner_edges", torch.from_numpy(edges[1:-1] - edges[0]), False)
        # XLA compiles the simulator's divisions by constants as multiplications by the float32
        # reciprocal; so do we, for bit-equal states.
        inv = [float(np.float32(1.0) / np.float32(x)) for x in (
            self.max_range, self.v_max, self.w_max, self.goal_dist_scale, np.pi)]
        self.register_buffer("inv_max_range", torch.tensor(inv[0]), persistent=False)
        self.register_buffer("inv_tail", torch.tensor(inv[1:]), persistent=False)
        self.register_buffer("hist_obs", torch.zeros(T, want), persistent=False)
        self.register_buffer("hist_len", torch.zeros((), dtype=torch.long), persistent=False)
        # the simulator's act_buf at an episode start: the stopped command
        self.register_buffer("last_action", torch.tensor([-1.0, 0.0]), persistent=False)
        # the progress memory (NavState.d_best, since_best); d_best < 0: none since reset()
        self.register_buffer("d_best", torch.tensor(-1.0), persistent=False)
        self.register_buffer("since_best", torch.zeros((), dtype=torch.long), persistent=False)
        self.register_buffer("inv_memory_steps",
                             torch.tensor(float(np.float32(1.0) / np.float32(self.memory_steps))),
                             persistent=False)

    def forward(self, obs_seq: Tensor, seg: Tensor) -> Tuple[Tensor, Tensor]:
        return self.actor(obs_seq, seg)

    @torch.jit.export
    def reset(self):
        self.hist_obs.zero_()
        self.hist_len.zero_()
        self.last_action.copy_(torch.tensor([-1.0, 0.0]))
        self.d_best.fill_(-1.0)
        self.since_best.zero_()

    @torch.jit.export
    def remember(self, goal_dist: float):
        """The progress memory after one control period (NavEnv.step_with): the least goal
        distance since reset() and the periods since it last fell."""
        d = torch.tensor(goal_dist, dtype=torch.float32, device=self.d_best.device)
        if bool(self.d_best < 0) or bool(d < self.d_best):  # the first period, or closer
            self.d_best.copy_(d)
            self.since_best.zero_()
        else:
            self.since_best.add_(1)

    @torch.jit.export
    def segment_of(self, angles: Tensor) -> Tensor:
        """Segment index of each beam angle (envs.lidar.assign_segments)."""
        u = torch.remainder(angles.to(torch.float64) - self.edge0, 2 * math.pi)
        return torch.searchsorted(self.inner_edges, u, right=True)

    @torch.jit.export
    def state(self, ranges: Tensor, angles: Tensor, v: float, w: float, goal_dist: float,
              goal_angle: float) -> Tensor:
        """envs.lidar.cluster_raw + NavEnv._features, in float32 as the simulator computes."""
        r = ranges.to(torch.float32)
        r = torch.where(torch.isfinite(r) & (r > 0), r, torch.full_like(r, self.max_range))
        r = torch.clamp(r, max=self.max_range)
        seg = self.segment_of(angles)
        own = seg.unsqueeze(-1) == torch.arange(self.n_segments, device=seg.device)
        mins = torch.where(own, r.unsqueeze(-1), r.new_full(own.shape, self.max_range)).amin(0)
        lidar = mins * self.inv_max_range
        if self.with_mean:  # envs.lidar.cluster_mean; a segment with no beam reads max_range
            n = own.sum(0)
            tot = torch.where(own, r.unsqueeze(-1), torch.zeros_like(r).unsqueeze(-1)).sum(0)
            means = torch.where(n > 0, tot / n.clamp(min=1).to(r.dtype),
                                torch.full_like(tot, self.max_range))
            lidar = torch.cat([lidar, means * self.inv_max_range])
        # The simulator's velocities never leave these ranges; odometry noise may.
        v_c = min(max(v, 0.0), self.v_max)
        w_c = min(max(w, -self.w_max), self.w_max)
        ang = (goal_angle + math.pi) % (2 * math.pi) - math.pi  # [-pi, pi), robot.wrap_angle
        tail = torch.tensor([v_c, w_c, goal_dist, ang], dtype=torch.float32, device=r.device)
        tail = torch.cat([tail[:2], torch.clamp(tail[2:3], max=self.goal_dist_clip),
                          tail[3:]]) * self.inv_tail
        if self.with_memory:  # envs.nav_env.progress_memory
            d = torch.tensor(goal_dist, dtype=torch.float32, device=r.device)
            best = torch.where(self.d_best < 0, d, self.d_best.to(d.dtype))
            back = torch.clamp(torch.clamp(d - best, max=self.goal_dist_clip)
                               * self.inv_tail[2], min=0.0)
            since = torch.clamp(self.since_best, max=self.memory_steps).to(torch.float32)
            tail = torch.cat([tail, torch.stack([back, since * self.inv_memory_steps])])
        if self.with_last_action:
            tail = torch.cat([tail, self.last_action.to(tail.dtype)])
        return torch.cat([lidar, tail])

    @torch.jit.export
    def push(self, s: Tensor):
        """Appends a state to the history (newest last, at most T kept)."""
        self.hist_obs[:-1] = self.hist_obs[1:].clone()
        self.hist_obs[-1] = s
        self.hist_len.copy_(torch.clamp(self.hist_len + 1, max=self.history))

    @torch.jit.export
    def window(self) -> Tuple[Tensor, Tensor]:
        """(1, T, D) history and its segment ids: one episode, padding before its start."""
        idx = torch.arange(self.history, device=self.hist_obs.device)
        seg = torch.where(idx >= self.history - self.hist_len, torch.zeros_like(idx), -1 - idx)
        return self.hist_obs.unsqueeze(0), seg.unsqueeze(0)

    @torch.jit.export
    def command(self, mu: Tensor, log_std: Tensor, deterministic: bool = True) -> Tensor:
        """(A,) actor outputs of one step -> [v, w] (robot.command of the simulator)."""
        u = mu if deterministic else mu + torch.exp(log_std) * torch.randn_like(mu)
        a = torch.clamp(torch.tanh(u), -1.0, 1.0)
        self.last_action.copy_(a.to(self.last_action.dtype))  # the next state's last action
        return torch.stack([(a[0] + 1.0) * 0.5 * self.v_max, a[1] * self.w_max])

    @torch.jit.export
    def step(self, ranges: Tensor, angles: Tensor, v: float, w: float, goal_dist: float,
             goal_angle: float, deterministic: bool = True) -> Tensor:
        if self.with_memory:
            self.remember(goal_dist)
        self.push(self.state(ranges, angles, v, w, goal_dist, goal_angle))
        obs, seg = self.window()
        mu, log_std = self.actor(obs, seg)
        return self.command(mu[0, -1], log_std[0, -1], deterministic)


# ---- the Python front end -------------------------------------------------------------------
def first_line(e: Exception) -> str:
    """The first non-blank line of an exception's text (at most 200 characters, terminal
    escapes removed), for one-line errors; the exception's type name when it has no text."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(e))
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return (lines[0] if lines else type(e).__name__)[:200]


def _array(x, dtype=None) -> np.ndarray:
    """x as a numpy array torch can share. A read-only one (np.asarray of a JAX array, a
    buffer-backed ROS message) is copied: torch.as_tensor warns on non-writable memory."""
    a = np.asarray(x, dtype)
    return a if a.flags.writeable else a.copy()


def _vector(x, name: str) -> Tensor:
    t = x if isinstance(x, Tensor) else torch.as_tensor(_array(x))
    if t.ndim != 1:
        raise ValueError(f"scan {name} must be 1-D, got shape {tuple(t.shape)}")
    return t


class NavPolicy:
    """A loaded policy that turns (scan, odometry, goal) into a velocity command."""

    def __init__(self, module: ScanPolicy, config: dict):
        self.module = module.eval().requires_grad_(False)  # inference only, also once scripted
        self.config = dict(config)
        self._script = None
        self._step = None

    def scripted(self):
        """TorchScript of the module, compiled once; it shares the weights and the history
        buffers with the eager module."""
        if self._script is None:
            import warnings

            with warnings.catch_warnings():  # recent torch flags torch.jit as deprecated, yet
                warnings.simplefilter("ignore", DeprecationWarning)  # libtorch loads it
                self._script = torch.jit.script(self.module)
        return self._script

    def _fast_step(self):
        # The scripted step cut the batch-1 decision on a CPU from 1.63 to 1.06 ms (compact,
        # docs/BENCHMARKS.md). Built on the first decision, so loading stays cheap; the eager
        # module is the fallback.
        if self._step is None:
            try:
                self._step = self.scripted().step
            except Exception:  # an older torch that cannot script it: same result, slower
                self._step = self.module.step
        return self._step

    @property
    def history(self) -> int:
        return self.module.history

    def reset(self):
        """Forget the history: call at every new goal (the policy was trained per episode)."""
        self.module.reset()

    @staticmethod
    def _check_scan(ranges, angles) -> Tuple[Tensor, Tensor]:
        r, a = _vector(ranges, "ranges"), _vector(angles, "angles")
        if r.shape[0] != a.shape[0]:
            raise ValueError(f"scan ranges and angles differ in length: {r.shape[0]} vs "
                             f"{a.shape[0]}")
        if r.shape[0] == 0:
            raise ValueError("scan is empty (0 beams)")
        if not bool(torch.isfinite(a.to(torch.float64)).all()):
            raise ValueError("scan angles must be finite")
        return r, a

    @staticmethod
    def _goal(goal, goal_dist, goal_angle) -> Tuple[float, float]:
        if (goal is None) == (goal_dist is None or goal_angle is None):
            raise ValueError("give the goal as goal=(x, y) in the robot frame, or as goal_dist= "
                             "and goal_angle=")
        if goal is not None:
            g = np.asarray(goal, np.float64).reshape(-1)
            if g.shape != (2,) or not np.isfinite(g).all():
                raise ValueError(f"goal must be two finite numbers (x, y), got {goal!r}")
            return float(math.hypot(g[0], g[1])), float(math.atan2(g[1], g[0]))
        if not (math.isfinite(goal_dist) and math.isfinite(goal_angle)):
            raise ValueError(f"goal_dist and goal_angle must be finite, got {goal_dist!r}, "
                             f"{goal_angle!r}")
        return float(goal_dist), float(goal_angle)

    @staticmethod
    def _odometry(v, w) -> Tuple[float, float]:
        v, w = float(v), float(w)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"odometry v and w must be finite, got {v!r}, {w!r}")
        return v, w

    def _inputs(self, ranges, angles, v, w, goal, goal_dist, goal_angle):
        r, a = self._check_scan(ranges, angles)
        return (r, a) + self._odometry(v, w) + self._goal(goal, goal_dist, goal_angle)

    def state_vector(self, ranges, angles, v: float, w: float, goal=None, *, goal_dist=None,
                     goal_angle=None) -> np.ndarray:
        """The state the policy sees for this input ((d + 4,) with eq. 1's features); the
        history is left unchanged."""
        args = self._inputs(ranges, angles, v, w, goal, goal_dist, goal_angle)
        with torch.inference_mode():
            return self.module.state(*args).numpy()

    def act(self, ranges, angles, v: float, w: float, goal=None, *, goal_dist=None,
            goal_angle=None, deterministic: bool = True) -> Tuple[float, float]:
        """One decision: appends this input's state to the history, returns (v, w) commands.
        Deterministic (tanh of the mean) unless deterministic=False."""
        args = self._inputs(ranges, angles, v, w, goal, goal_dist, goal_angle)
        with torch.inference_mode():
            cmd = self._fast_step()(*args, deterministic)
        return float(cmd[0]), float(cmd[1])

    __call__ = act

    def actor_out(self, obs_seq, first, valid) -> Tuple[np.ndarray, np.ndarray]:
        """(mu, log_std) (B, T, A) of state sequences, with the trainer's flags (B, T)."""
        obs = torch.as_tensor(_array(obs_seq, np.float32))
        seg = segment_ids(torch.as_tensor(_array(first, bool)),
                          torch.as_tensor(_array(valid, bool)))
        with torch.inference_mode():
            mu, log_std = self.module(obs, seg)
        return mu.numpy(), log_std.numpy()

    def save(self, path: str):
        """policy.pt: the state_dict, a config of plain values (torch.load weights_only) and
        the SHA-256 of both (content_digest), which load_policy checks."""
        sd = self.module.state_dict()
        torch.save(dict(format=FORMAT, version=VERSION, config=self.config, state_dict=sd,
                        sha256=content_digest(self.config, sd)), path)

    def save_torchscript(self, path: str):
        """A TorchScript file of ScanPolicy for libtorch (C++/ROS): torch::jit::load(path)."""
        torch.jit.save(self.scripted(), path)

    def benchmark(self, reps: int = 200, threads: int = 1, n_beams: int = 360,
                  seed: int = 0) -> dict:
        """Batch-1 decision time from a raw scan (preprocessing included), with torch limited
        to `threads` intra-op threads (restored afterwards); the history is reset after."""
        rng = np.random.default_rng(seed)
        angles = beam_angles(n_beams).astype(np.float32)  # float32, as a LaserScan's arrays
        scans = rng.uniform(0.1, 1.2 * self.module.max_range, (16, n_beams)).astype(np.float32)
        scans[rng.uniform(size=scans.shape) < 0.05] = np.inf
        prev = torch.get_num_threads()
        torch.set_num_threads(threads)
        try:
            self.reset()
            times = []
            # The warm-up fills the history and lets TorchScript's profiling executor settle
            # (it re-optimises during the first calls), as in a robot's running control loop.
            warm = max(self.history + 5, 50)
            for i in range(warm + reps):
                t = time.perf_counter()
                self.act(scans[i % 16], angles, 0.5, 0.1, goal=(3.0, 1.0))
                times.append(time.perf_counter() - t)
            ms = 1000 * np.asarray(times[warm:])
        finally:
            torch.set_num_threads(prev)
            self.reset()
        return dict(median_ms=float(np.median(ms)), p90_ms=float(np.percentile(ms, 90)),
                    reps=int(reps), threads=int(threads))


def policy_from_state(config: dict, state_dict: dict) -> NavPolicy:
    """Rebuilds the module from its config and checks that the weights fit it, key by key."""
    module = ScanPolicy(config)
    want = module.state_dict()
    missing = [k for k in want if k not in state_dict]
    extra = [k for k in state_dict if k not in want]
    if missing or extra:
        raise ValueError(f"the weights do not fit the config: {len(missing)} missing, "
                         f"{len(extra)} unexpected (first: {(missing + extra)[0]})")
    for k, v in want.items():
        if tuple(state_dict[k].shape) != tuple(v.shape):
            raise ValueError(f"size mismatch for {k}: the file holds {tuple(state_dict[k].shape)}"
                             f", the config needs {tuple(v.shape)}")
    module.load_state_dict(state_dict)
    return NavPolicy(module, config)


def content_digest(config: dict, state_dict: dict) -> str:
    """SHA-256 of a policy file's config (as sorted JSON) and weights (name, dtype, shape and
    bytes of each tensor). It catches damage and edits made after export; it is no signature
    (whoever edits a file can recompute it): torch.load(weights_only=True) is what keeps a
    file from running code."""
    h = hashlib.sha256(json.dumps(config, sort_keys=True).encode())
    for k in sorted(state_dict):
        t = state_dict[k].detach().cpu().contiguous()
        h.update(f"\0{k}\0{t.dtype}\0{tuple(t.shape)}\0".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def _check_archive(path: str):
    """A policy file is a zip archive (torch.save's format) whose members carry CRC-32s: a
    truncated file has no central directory, a changed byte fails its member's CRC."""
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except Exception as e:  # BadZipFile, zlib.error, EOFError, OSError of a damaged file
        raise PolicyFileError(f"{path}: not a complete policy file: truncated, damaged or not "
                              f"a torch file ({first_line(e)})") from None
    if bad is not None:
        raise PolicyFileError(f"{path}: damaged: the archive member {bad} fails its CRC check "
                              f"(the file was altered or corrupted after export)")


def load_policy(path: str) -> NavPolicy:
    """Loads policy.pt (written by ctsac-export) with torch.load(weights_only=True): the file
    holds only tensors and plain values, and the module is rebuilt from its config.
    Raises PolicyFileError (one line) for a missing, truncated, damaged, tampered or foreign
    file, or one holding any other pickled object (which is refused, never run)."""
    if not os.path.isfile(path):
        raise PolicyFileError(f"{path}: no such file")
    _check_archive(path)
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:  # weights_only met a global it does not allow
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(e))
        what = f" ({found.group(1)})" if found else ""
        raise PolicyFileError(f"{path}: refused: the file holds a pickled Python object{what} "
                              f"besides tensors and plain values; a ctsac-jax policy file holds "
                              f"none, so it was tampered with or is not one (nothing was "
                              f"loaded)") from None
    except Exception as e:  # pickle, zip and weights-only errors of a file that is not ours
        raise PolicyFileError(f"{path}: not a readable torch file ({first_line(e)})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise PolicyFileError(f"{path}: not a ctsac-jax policy file (no '{FORMAT}' header)")
    if blob.get("version") != VERSION:
        raise PolicyFileError(f"{path}: policy file version {blob.get('version')!r}, this "
                              f"reader knows {VERSION} (export the run again with ctsac-export)")
    if not isinstance(blob.get("sha256"), str):
        raise PolicyFileError(f"{path}: the policy file has no SHA-256 of its contents "
                              f"(tampered with?); export the run again")
    try:
        policy = policy_from_state(blob["config"], blob["state_dict"])
        digest = content_digest(blob["config"], blob["state_dict"])
    except KeyError as e:
        raise PolicyFileError(f"{path}: the policy config lacks {e}") from None
    except (ValueError, RuntimeError, TypeError, AttributeError) as e:  # unknown architecture,
        raise PolicyFileError(f"{path}: {first_line(e)}") from None  # weights of another shape
    if digest != blob["sha256"]:
        raise PolicyFileError(f"{path}: tampered or damaged: its config and weights do not "
                              f"match the SHA-256 written at export (sha256 {digest[:12]}... "
                              f"vs {blob['sha256'][:12]}...); export the run again")
    return policy
