"""Experiment configuration: frozen dataclasses of plain values, one place for every knob.

A config file in configs/ defines `get_config() -> Config`. Command-line overrides take the
form `section.field=value` (e.g. `agent.embed=256 train.num_envs=512`). `validate` checks
every field once, before anything compiles, and names the bad one.
"""

from __future__ import annotations

import dataclasses
import math
import importlib.util
import os
import sys
import typing
from typing import Tuple

from envs.config import ConfigError, EnvConfig
from envs.config import validate as validate_env


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    algo: str = "sac"  # "sac" (CTSAC, CSAC, TSAC, C-TSAC) or "td3"
    network: str = "transformer"  # "transformer" or "mlp"
    history: int = 10  # T, original code
    embed: int = 1024  # SPEC 2 / original code
    heads: int = 8
    enc_layers: int = 2
    dec_layers: int = 2
    ff_mult: int = 4
    dropout: float = 0.1
    mlp_hidden: Tuple[int, ...] = (256, 256)  # (ours) CSAC widths
    # Critics (V, Q1, Q2): "" = the actor's network (the paper); "history_mlp" (ours) reads the
    # T-step window as one vector through LayerNorm layers of critic_hidden widths.
    critic_network: str = ""
    critic_hidden: Tuple[int, ...] = (512, 512)
    compute_dtype: str = "float32"  # "bfloat16" runs the matrix products in bf16
    # (ours) "einsum": attention as batched matrix products; "fused": the same sums as
    # elementwise-reduce kernels (networks.attend), faster at the paper's T = 10 on a GPU.
    attention: str = "einsum"
    # (ours) "tree": optax.adamw per parameter array; "flat": the same AdamW over one vector per
    # network (sac.flat_adamw), fewer kernels per update. Checkpoints resume only in their own.
    optimizer: str = "tree"
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    lr: float = 5e-4  # paper III-B
    weight_decay: float = 1e-4  # (ours) the paper uses weight decay without a value
    grad_clip: float = 0.5  # original code, per network
    gamma: float = 0.98  # paper III-B
    n_step: int = 1  # (ours) n-step return; 1 = the paper's one-step target
    tau: float = 0.005  # soft update of V target, original code
    target_every: int = 2  # V target and actor updated every 2 updates, original code
    policy_every: int = 2
    batch_size: int = 256  # paper III-B, sequences
    temperature: str = "eq8"  # "eq8": alpha0 / (1 + tau_alpha * n_e); "learned": the usual SAC
    alpha0: float = 1.0  # eq. 8
    alpha_decay: float = 1e-6  # eq. 8, tau
    target_entropy: float = -2.0  # for "learned": -|A|
    reward_scale: float = 1.0
    # (ours, SAC only, off in the paper's configs) the actor also regresses its mean action
    # onto the privileged demonstrator's (envs/expert.py) at every replayed state, the policy's
    # own included (as DAgger labels them): bc_weight x |tanh(mu) - a_expert|^2 joins the
    # actor's loss. The labels need the bank's path fields (env.progress_path).
    bc_weight: float = 0.0
    # (ours) the turn rate's share of that regression: err = (tanh(mu_v) - a_v)^2 +
    # bc_turn_weight x (tanh(mu_w) - a_w)^2. Before level 6's collisions the demonstrator turns
    # the other way than the policy in a third to a half of the steps (which side its map
    # chose, docs/LEVEL3.md section 29), and a squared error averages two sides towards
    # straight ahead; its speed (slowing near walls) the LiDAR shows. 1: both alike; 0: speed only
    bc_turn_weight: float = 1.0
    # (ours) the regression's per-dimension error: "squared" (tanh(mu) - a)^2, whose minimiser
    # over labels that one observation receives is their mean, or "absolute" |tanh(mu) - a|,
    # whose minimiser is their median: where maps that look alike send the demonstrator left in
    # some and right in others, the mean is straight ahead and the median the commoner side;
    # "pre_tanh": the squared error of mu to atanh of the label (clipped to +-0.95), over
    # atanh(0.95): on tanh(mu) the gradient fades by 1 - tanh(mu)^2 near the bounds (0.19 at
    # tanh 0.9), where the demonstrator turns in 0.55-0.63 of its steps and the policy in 0.05
    # (docs/LEVEL3.md section 29)
    bc_loss: str = "squared"
    # (ours, off) the Q-filter of Nair et al. 2018: the regression counts only at the replayed
    # states where both frozen critics' minimum at the demonstrator's action exceeds it at the
    # policy's sampled action, so where the map-reading demonstrator's choice cannot be told
    # from the observation (a gap beyond the LiDAR's range) the critics, not the labels, decide
    bc_filter: bool = False
    # (ours) the curriculum stage from which bc_filter applies; before it every label counts
    # (section 22 of docs/LEVEL3.md: the filter from the start slowed level 3 4.7-fold)
    bc_filter_from: int = 1
    # (ours, SAC only, off) an asymmetric critic (Pinto et al. 2018; with the history beside
    # the state, unbiased as Baisero & Amato 2022 show): V, V_target and both Q networks read,
    # at every step of their window, what the simulator knows and the LiDAR may not show
    # (envs/privileged.py); the actor, and so the exported policy, still reads the observation
    # alone. "label": the demonstrator's action (its route, its slowing near walls); "state":
    # that plus the free path's length to the goal and the room around the robot; "discs": that
    # plus the two nearest moving discs' position and velocity relative to it. Needs the
    # demonstrator's labels (agent.bc_weight > 0)
    critic_priv: str = "none"
    # (ours, SAC only; 0 = off) categorical critics (C51; ctsac_jax/categorical.py): V, V target
    # and both Q read out critic_atoms logits over returns evenly spaced on critic_vrange (in
    # units of the scaled reward) and learn by cross-entropy to the projected target
    # distribution; the actor and the Q-filter read its mean. V's target is the distribution of
    # the critic whose mean is the smaller at the sampled action, shifted by -alpha log pi.
    # The range holds a collision's -100 and the goal's 120 plus up to 140 of progress
    critic_atoms: int = 0
    critic_vrange: Tuple[float, ...] = (-150.0, 250.0)
    # (ours, SAC only; 0 = off) Polyak rate, per actor update, of an averaged copy of the actor
    # that validation, checkpoints' policy and the end-of-run evaluation use (sac.eval_params);
    # the live actor still acts while training
    actor_avg: float = 0.0
    # (ours, SAC only; () = off) (from, to, factor): the actor's learning rate falls linearly
    # from lr at update `from` to lr x factor at update `to` and stays there; the critics' and
    # the temperature's do not (issue 24: the deterministic policy's test worlds churned while
    # training success stood still)
    actor_lr_decay: Tuple[float, ...] = ()
    # TD3 (DRL-robot-navigation, Cimurs et al.)
    td3_hidden: Tuple[int, ...] = (800, 600)
    td3_policy_noise: float = 0.2
    td3_noise_clip: float = 0.5
    td3_expl_noise: Tuple[float, float] = (1.0, 0.1)  # linear decay from, to
    td3_expl_decay_steps: int = 500_000


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    mode: str = "review"  # "review" (CTSAC), "switch" (C-TSAC), "none" (TSAC: final level only)
    window: int = 100  # success window in episodes, original code
    # "rate": evaluated once this many episodes of the stage are logged; "bound": the fewest
    # a window must still hold to be tested (fewer only if the outcome ring overflowed)
    min_episodes: int = 30
    beta: float = 0.8  # advance above this success rate (Algorithm 1)
    stop_rate: float = 0.95  # training ends above this on the last stage
    start_stage: int = 1
    clear_replay_on_switch: bool = False  # the original code clears; the review keeps old levels
    # How "success above beta" is decided (curriculum.py, issue 17): "bound" tests each fresh,
    # non-overlapping window once (if the one before it read above beta) with an exact
    # one-sided binomial test (the Clopper-Pearson lower bound above beta) at
    # false_pass / (m (m + 1)) for the m-th test of the stage, so a stage at or below beta ever
    # passes with probability <= false_pass, at any number of robots; "rate" is the original
    # code's point estimate over the sliding window, tested every iteration (passes by chance
    # with many robots; for comparison and tests).
    estimate: str = "bound"
    false_pass: float = 0.01
    # (ours) the window's episodes of the stage's newest level must pass on their own as well
    newest_level: bool = False


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    num_envs: int = 1  # robots in parallel
    replay_capacity: int = 100_000  # transitions (paper); rounded to whole iterations
    update_every: int = 2  # environment iterations per update round (paper III-B)
    grad_steps: int = 1  # gradient updates per round
    learning_starts: int = 2560  # transitions before learning (original code)
    total_env_steps: int = 1_000_000  # robot-steps, across all robots
    max_minutes: float = 0.0  # wall-clock budget, 0 = none
    chunk_rounds: int = 50  # update rounds per jitted chunk between host logs
    checkpoint_every: int = 20  # chunks
    # (ours) every snapshot_every chunks (0 = never) the policy is also kept as a policy folder
    # RUN/snapshots/cNNNNNN (actor and config, no training state: what evaluate and
    # ctsac-export read), beside the checkpoints, of which only the last two are kept: for
    # evaluating a run's policies at short intervals (docs/LEVEL3.md sections 19-20).
    snapshot_every: int = 0
    seed: int = 1  # paper III-B
    run_dir: str = "runs"
    bank_refresh_chunks: int = 0  # regenerate the world bank every k chunks, 0 = never
    eval_episodes: int = 0  # per test world at the end of training, 0 = skip
    devices: int = 0  # (ours) devices the robots are split over (parallel.py); 0 = all visible
    # (ours, issue 17) Validation while training (ctsac_jax/validation.py): every val_every
    # chunks (0 = never) the policy runs val_episodes times on each of val_worlds procedural
    # worlds of levels 4-6 from their longest pairs (never training worlds) and on the six test
    # worlds (for the record only), at most val_max_steps steps a run (0 = env.eval_max_steps);
    # the policy best on validation success is kept in RUN/best.
    val_every: int = 0
    # (ours, off in the paper's configs) Robots 0 .. expert_robots-1 are driven by the
    # privileged path follower of envs/expert.py (it reads the map's path fields, so it needs
    # env.progress_path): their episodes enter the replay as demonstrations (as RLPD mixes
    # prior data in), and neither the curriculum nor the logged success rates count them.
    expert_robots: int = 0
    val_episodes: int = 4
    val_worlds: int = 16
    val_max_steps: int = 0


@dataclasses.dataclass(frozen=True)
class Config:
    name: str = "ctsac"
    env: EnvConfig = EnvConfig()
    agent: AgentConfig = AgentConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    train: TrainConfig = TrainConfig()

    def replace(self, **sections) -> "Config":
        return dataclasses.replace(self, **sections)


SECTIONS = ("env", "agent", "curriculum", "train")


def _coerce(text: str, typ, where: str):
    origin = typing.get_origin(typ)
    try:
        if typ is bool:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if typ is int:
            if "e" not in text.lower():
                return int(text)
            x = float(text)  # 1e6 is a count users write; 2.5e0 or 1e400 is no int
            if not math.isfinite(x) or x != int(x):
                raise ValueError(text)
            return int(x)
        if typ is float:
            return float(text)
        if typ is str:
            return text
        if origin in (tuple, Tuple):
            args = typing.get_args(typ)
            inner = args[0] if args else float
            parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
            return tuple(_coerce(p.strip(), inner, where) for p in parts)
    except ValueError:
        raise ConfigError(f"{where}: cannot read {text!r} as {getattr(typ, '__name__', typ)}")
    raise ConfigError(f"{where}: unsupported field type {typ}")


def apply_overrides(cfg: Config, overrides) -> Config:
    """Applies `section.field=value` strings; unknown sections or fields are errors."""
    hints = {s: typing.get_type_hints(type(getattr(cfg, s))) for s in SECTIONS}
    for ov in overrides:
        if "=" not in ov:
            raise ConfigError(f"override {ov!r}: expected section.field=value")
        lhs, value = ov.split("=", 1)
        if lhs == "name":
            cfg = cfg.replace(name=value)
            continue
        if "." not in lhs or lhs.split(".", 1)[0] not in SECTIONS:
            raise ConfigError(f"override {ov!r}: the field must be one of "
                              f"{', '.join(s + '.<field>' for s in SECTIONS)} or name")
        sec, field = lhs.split(".", 1)
        if field not in hints[sec]:
            raise ConfigError(f"{lhs}: no such field in {sec} (fields: "
                              f"{', '.join(sorted(hints[sec]))})")
        new = dataclasses.replace(getattr(cfg, sec),
                                  **{field: _coerce(value, hints[sec][field], lhs)})
        cfg = cfg.replace(**{sec: new})
    return cfg


def least_window(rate: float, false_pass: float) -> int:
    """The fewest episodes a window needs for estimate="bound" to pass `rate` at all: the first
    window of a stage passes at best with all its episodes successful, whose probability at
    success `rate` is rate^window; the test needs it <= false_pass / 2. 0 for rate 1 (never)."""
    return math.ceil(math.log(false_pass / 2) / math.log(rate)) if rate < 1 else 0


def window_can_pass(rate: float, window: int, false_pass: float) -> bool:
    """Whether a window of `window` episodes, all successful, passes the test of "success <=
    rate" (estimate="bound"); least_window is the fewest for which it does."""
    return rate < 1 and rate ** window <= false_pass / 2


def stop_note(cfg: "Config") -> str | None:
    """A line for the user where the last stage's stop test (curriculum.stop_rate) can never
    pass at curriculum.window (estimate="bound"): the run then ends at its budget only."""
    c = cfg.curriculum
    if c.estimate != "bound" or c.mode == "none" or window_can_pass(c.stop_rate, c.window,
                                                                    c.false_pass):
        return None
    need = least_window(c.stop_rate, c.false_pass)
    return (f"note: the last stage's stop test cannot pass: at curriculum.window={c.window} even "
            f"{c.window} successes of {c.window} are too likely at curriculum.stop_rate="
            f"{c.stop_rate:g} (p = {c.stop_rate ** c.window:.4f} > {c.false_pass / 2:g}); "
            f"training ends at its budget" + (f" (a window of at least {need} episodes, all of "
                                               f"them successes, could pass it)" if need else ""))


# Values beside the demonstrator's 2-value action in each replayed transition's label row for
# agent.critic_priv (envs/privileged.py writes them)
PRIV_EXTRA = {"none": 0, "label": 0, "state": 2, "discs": 12}


def label_dim(a: AgentConfig) -> int:
    """Width of the replay's label row: 0 without the demonstrator, else its action (2) and
    the critic's privileged values."""
    return 0 if a.bc_weight <= 0 else 2 + PRIV_EXTRA.get(a.critic_priv, 0)


def validate(cfg: Config) -> Config:
    validate_env(cfg.env)
    a, c, t = cfg.agent, cfg.curriculum, cfg.train

    def need(cond, field, msg):
        if not cond:
            sec, name = field.split(".")
            raise ConfigError(f"{field}: {msg}, got {getattr(getattr(cfg, sec), name)!r}")

    need(a.algo in ("sac", "td3"), "agent.algo", "must be 'sac' or 'td3'")
    need(a.network in ("transformer", "mlp"), "agent.network", "must be 'transformer' or 'mlp'")
    need(a.critic_network in ("", "transformer", "mlp", "history_mlp"), "agent.critic_network",
         "must be '' (as agent.network), 'transformer', 'mlp' or 'history_mlp'")
    need(len(a.critic_hidden) >= 1 and min(a.critic_hidden) >= 1, "agent.critic_hidden",
         "must list positive widths")
    need(a.history >= 1, "agent.history", "must be >= 1")
    need(a.embed >= 8, "agent.embed", "must be >= 8")
    need(a.heads >= 1 and a.embed % a.heads == 0, "agent.heads", "must divide agent.embed")
    need(a.enc_layers >= 0, "agent.enc_layers", "must be >= 0")
    need(a.dec_layers >= 1 or a.network == "mlp", "agent.dec_layers", "must be >= 1")
    need(a.ff_mult >= 1, "agent.ff_mult", "must be >= 1")
    need(0.0 <= a.dropout < 1.0, "agent.dropout", "must lie in [0, 1)")
    need(len(a.mlp_hidden) >= 1 and min(a.mlp_hidden) >= 1, "agent.mlp_hidden",
         "must list positive widths")
    need(a.compute_dtype in ("float32", "bfloat16"), "agent.compute_dtype",
         "must be 'float32' or 'bfloat16'")
    need(a.attention in ("einsum", "fused"), "agent.attention", "must be 'einsum' or 'fused'")
    need(a.optimizer in ("tree", "flat"), "agent.optimizer", "must be 'tree' or 'flat'")
    need(a.log_std_min < a.log_std_max, "agent.log_std_min", "must be below log_std_max")
    need(a.lr > 0, "agent.lr", "must be positive")
    need(a.weight_decay >= 0, "agent.weight_decay", "must be >= 0")
    need(a.grad_clip > 0, "agent.grad_clip", "must be positive")
    need(0 < a.gamma < 1, "agent.gamma", "must lie in (0, 1)")
    need(1 <= a.n_step <= 64, "agent.n_step", "must lie in 1..64")
    need(0 < a.tau <= 1, "agent.tau", "must lie in (0, 1]")
    need(a.target_every >= 1, "agent.target_every", "must be >= 1")
    need(a.policy_every >= 1, "agent.policy_every", "must be >= 1")
    need(a.batch_size >= 1, "agent.batch_size", "must be >= 1")
    need(a.temperature in ("eq8", "learned"), "agent.temperature", "must be 'eq8' or 'learned'")
    need(a.alpha0 >= 0, "agent.alpha0", "must be >= 0")
    need(a.alpha_decay >= 0, "agent.alpha_decay", "must be >= 0")
    need(a.reward_scale > 0, "agent.reward_scale", "must be positive")
    need(a.bc_weight >= 0, "agent.bc_weight", "must be >= 0")
    need(0 <= a.bc_turn_weight <= 1, "agent.bc_turn_weight", "must lie in [0, 1]")
    need(a.bc_loss in ("squared", "absolute", "pre_tanh"), "agent.bc_loss",
         "must be squared, absolute or pre_tanh")
    need(0 <= a.actor_avg < 1, "agent.actor_avg", "must lie in [0, 1) (0: off)")
    need(a.actor_avg == 0 or a.algo == "sac", "agent.actor_avg",
         "averages SAC's actor only (agent.algo=sac)")
    need(a.bc_weight == 0 or a.algo == "sac", "agent.bc_weight",
         "the demonstrator's labels are SAC's only (TD3: 0)")
    need(not a.bc_filter or a.bc_weight > 0, "agent.bc_filter",
         "filters the demonstrator's regression: needs agent.bc_weight > 0")
    need(1 <= a.bc_filter_from <= cfg.env.n_levels, "agent.bc_filter_from",
         f"must lie in [1, {cfg.env.n_levels}] (a curriculum stage)")
    need(a.bc_filter_from == 1 or a.bc_filter, "agent.bc_filter_from",
         "is the stage from which agent.bc_filter applies: needs agent.bc_filter=true")
    need(a.critic_priv in PRIV_EXTRA, "agent.critic_priv",
         "must be none, label, state or discs")
    need(a.critic_priv == "none" or a.bc_weight > 0, "agent.critic_priv",
         "reads the demonstrator's labels: needs agent.bc_weight > 0 (or set "
         "agent.critic_priv=none)")
    need(a.critic_atoms == 0 or 3 <= a.critic_atoms <= 1001, "agent.critic_atoms",
         "must be 0 (scalar critics) or lie in 3..1001")
    need(a.critic_atoms == 0 or a.algo == "sac", "agent.critic_atoms",
         "categorical critics are SAC's only (agent.algo=sac)")
    need(len(a.critic_vrange) == 2 and a.critic_vrange[0] < a.critic_vrange[1],
         "agent.critic_vrange", "must be LO,HI with LO < HI (returns, scaled reward units)")
    d = a.actor_lr_decay
    need(len(d) in (0, 3), "agent.actor_lr_decay",
         "must be empty (off) or FROM,TO,FACTOR (updates, updates, lr multiplier)")
    need(len(d) != 3 or 0 <= d[0] < d[1], "agent.actor_lr_decay",
         "FROM,TO,FACTOR needs 0 <= FROM < TO (updates)")
    need(len(d) != 3 or 0 < d[2] <= 1, "agent.actor_lr_decay", "FACTOR must lie in (0, 1]")
    need(not d or a.algo == "sac", "agent.actor_lr_decay",
         "decays SAC's actor only (agent.algo=sac)")
    need(a.bc_weight == 0 or cfg.env.progress_path, "agent.bc_weight",
         "the demonstrator's labels follow the bank's path fields: set env.progress_path=true")
    need(len(a.td3_hidden) >= 1, "agent.td3_hidden", "must list widths")
    need(c.mode in ("review", "switch", "none"), "curriculum.mode",
         "must be 'review', 'switch' or 'none'")
    need(c.window >= 1, "curriculum.window", "must be >= 1")
    need(1 <= c.min_episodes <= c.window, "curriculum.min_episodes",
         "must lie in [1, curriculum.window]")
    need(0 < c.beta <= 1, "curriculum.beta", "must lie in (0, 1]")
    need(0 < c.stop_rate <= 1, "curriculum.stop_rate", "must lie in (0, 1]")
    need(1 <= c.start_stage <= cfg.env.n_levels, "curriculum.start_stage",
         f"must lie in [1, {cfg.env.n_levels}]")
    need(c.estimate in ("bound", "rate"), "curriculum.estimate", "must be 'bound' or 'rate'")
    need(0 < c.false_pass < 1, "curriculum.false_pass", "must lie in (0, 1)")
    if c.estimate == "bound" and c.mode != "none":
        least = least_window(c.beta, c.false_pass)
        need(window_can_pass(c.beta, c.window, c.false_pass), "curriculum.window",
             f"with curriculum.estimate='bound' no window of this size can ever pass "
             f"curriculum.beta={c.beta:g} at curriculum.false_pass={c.false_pass:g} (even all "
             f"successes are too likely at beta); "
             + (f"use at least {least} episodes" if c.beta < 1 else "beta must be below 1"))
    need(t.num_envs >= 1, "train.num_envs", "must be >= 1")
    need(0 <= t.expert_robots < t.num_envs, "train.expert_robots",
         "must lie in [0, train.num_envs - 1] (at least one robot must be the policy's)")
    need(t.expert_robots == 0 or cfg.env.progress_path, "train.expert_robots",
         "the demonstrator follows the bank's path fields: set env.progress_path=true too")
    need(t.update_every >= 1, "train.update_every", "must be >= 1")
    need(t.grad_steps >= 0, "train.grad_steps", "must be >= 0")
    need(t.learning_starts >= 0, "train.learning_starts", "must be >= 0")
    need(t.total_env_steps >= t.num_envs, "train.total_env_steps", "must cover one iteration")
    need(t.max_minutes >= 0, "train.max_minutes", "must be >= 0")
    need(t.chunk_rounds >= 1, "train.chunk_rounds", "must be >= 1")
    need(t.checkpoint_every >= 1, "train.checkpoint_every", "must be >= 1")
    need(t.snapshot_every >= 0, "train.snapshot_every", "must be >= 0 (0: no snapshots)")
    need(t.bank_refresh_chunks >= 0, "train.bank_refresh_chunks", "must be >= 0")
    need(t.eval_episodes >= 0, "train.eval_episodes", "must be >= 0")
    need(t.devices >= 0, "train.devices", "must be >= 0 (0: every visible device)")
    need(t.val_every >= 0, "train.val_every", "must be >= 0 (0: no validation)")
    need(t.val_episodes >= 1, "train.val_episodes", "must be >= 1")
    need(t.val_worlds >= 1, "train.val_worlds", "must be >= 1")
    need(t.val_max_steps >= 0, "train.val_max_steps", "must be >= 0 (0: env.eval_max_steps)")
    slots = t.replay_capacity // t.num_envs
    span = a.history + a.n_step - 1  # transitions per replayed window
    need(slots >= span + 2, "train.replay_capacity",
         f"must hold at least agent.history + agent.n_step + 1 = {span + 2} steps per robot "
         f"({t.num_envs} robots)")
    # Issue 11: values the checks above let through, and combinations of fields.
    for sec in ("agent", "curriculum", "train"):
        for f in dataclasses.fields(getattr(cfg, sec)):
            v = getattr(getattr(cfg, sec), f.name)
            if any(isinstance(x, float) and not math.isfinite(x)
                   for x in (v if isinstance(v, tuple) else (v,))):
                need(False, f"{sec}.{f.name}", "must be finite")
    need(min(a.td3_hidden) >= 1, "agent.td3_hidden", "must list positive widths")
    need(a.td3_policy_noise >= 0, "agent.td3_policy_noise", "must be >= 0")
    need(a.td3_noise_clip >= 0, "agent.td3_noise_clip", "must be >= 0")
    need(len(a.td3_expl_noise) == 2 and min(a.td3_expl_noise) >= 0, "agent.td3_expl_noise",
         "must be two noise scales (from, to), each >= 0")
    need(a.td3_expl_decay_steps >= 1, "agent.td3_expl_decay_steps", "must be >= 1")
    need(0 <= t.seed < 2 ** 32, "train.seed", "must lie in [0, 2^32) (jax.random.PRNGKey keeps "
         "32 bits)")
    need(isinstance(t.run_dir, str) and t.run_dir.strip() != "", "train.run_dir",
         "must name a folder")
    held = slots * t.num_envs  # transitions the replay buffer holds
    need(t.learning_starts <= held, "train.learning_starts",
         f"must not exceed the {held:,} transitions the replay buffer holds (learning would "
         f"never start)")
    windows = t.num_envs * (slots - span)
    need(a.batch_size <= windows, "agent.batch_size",
         f"must not exceed the {windows:,} windows of T = {a.history} steps the replay buffer "
         f"holds ({t.num_envs} robots x ({slots} rows - T)); raise train.replay_capacity")
    shortest = min(int(m) for m in cfg.env.max_steps)
    need(a.history <= shortest, "agent.history",
         f"T must not exceed the shortest episode (env.max_steps: {shortest} steps)")
    # Device memory: the replay buffer (obs, action 2, reward and 3 flags per transition,
    # counted as 4 bytes each; with agent.bc_weight the demonstrator's label and the
    # critic's privileged values too: label_dim) and the world bank (uint8
    # occupancy + uint32 field per cell).
    replay_b = held * (cfg.env.obs_size + 2 + 4 + label_dim(a)) * 4
    bank_b = cfg.env.n_levels * cfg.env.worlds_per_level * cfg.env.grid_size ** 2 * 5
    if cfg.env.progress_path:  # a float32 path-distance field per stored pair (path_field.py)
        bank_b += (cfg.env.n_levels * cfg.env.worlds_per_level * cfg.env.pairs_per_world
                   * cfg.env.path_grid_size ** 2 * 4)
    # and, with validation on, its bank beside the six test worlds
    val_b = (t.val_worlds + 6) * cfg.env.grid_size ** 2 * 5 if t.val_every else 0
    limit, where = 64 * 2 ** 30, "the 64 GiB allowed where the device does not report its memory"
    n_dev = device_count(cfg)
    try:
        import jax

        dev = jax.devices()[0]
        total = (dev.memory_stats() or {}).get("bytes_limit")
        if total:
            limit = int(0.8 * total)
            where = f"80% of the {total / 2 ** 30:.1f} GiB of the {dev.device_kind}"
            if n_dev > 1:  # the buffer is split over the devices, the bank copied on each
                replay_b //= n_dev
    except Exception:  # noqa: BLE001 - a backend that cannot say: the fixed cap stands
        pass
    sec, name = max((replay_b, "train", "replay_capacity"), (bank_b, "env", "worlds_per_level"),
                    (val_b, "train", "val_worlds"))[1:]
    need(replay_b + bank_b + val_b <= limit, f"{sec}.{name}",
         f"the replay buffer ({held:,} transitions, {replay_b / 2 ** 30:.1f} GiB) and the world "
         f"bank ({bank_b / 2 ** 30:.1f} GiB)"
         + (f" and the validation bank ({val_b / 2 ** 30:.1f} GiB)" if val_b else "")
         + f" need more than {where}; lower train.replay_capacity (or train.num_envs), "
         f"env.worlds_per_level" + (", train.val_worlds" if val_b else "") + " or env.arena_size")
    return cfg


def device_count(cfg: Config) -> int:
    """How many devices a run splits its robots over; checks the counts divide evenly."""
    import jax

    t, visible = cfg.train, jax.device_count()
    n = t.devices or visible
    if n > visible:
        raise ConfigError(f"train.devices: {n} asked for, {visible} visible")
    if n > 1:
        if t.num_envs % n:
            raise ConfigError(f"train.num_envs: {t.num_envs} robots do not split evenly over "
                              f"{n} devices (train.devices={t.devices}, 0 = all)")
        if cfg.agent.batch_size % n:
            raise ConfigError(f"agent.batch_size: {cfg.agent.batch_size} does not split evenly "
                              f"over {n} devices (train.devices={t.devices}, 0 = all)")
    return n


def load(path: str) -> Config:
    """Imports a config file and returns its get_config()."""
    if not os.path.isfile(path):
        here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                            "configs", os.path.basename(path))
        cand = [p for p in (path + ".py", here, here + ".py") if os.path.isfile(p)]
        if not cand:
            raise ConfigError(f"config file not found: {path}")
        path = cand[0]
    spec = importlib.util.spec_from_file_location("_ctsac_config", path)
    mod = importlib.util.module_from_spec(spec)
    folder = os.path.dirname(os.path.abspath(path))
    sys.path.insert(0, folder)  # configs import each other by file name
    try:  # get_config() may import its siblings lazily too (configs/default.py)
        spec.loader.exec_module(mod)
        if not hasattr(mod, "get_config"):
            raise ConfigError(f"config file {path}: defines no get_config()")
        cfg = mod.get_config()
    except ConfigError:
        raise
    except Exception as e:  # a user's file; report it in one line
        raise ConfigError(f"config file {path}: {type(e).__name__}: {e}") from None
    finally:
        sys.path.remove(folder)
    if not isinstance(cfg, Config):
        raise ConfigError(f"config file {path}: get_config() must return ctsac_jax.config.Config")
    return cfg


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(d: dict) -> Config:
    def build(cls, v):
        hints = typing.get_type_hints(cls)
        kw = {}
        for k, x in v.items():
            if k not in hints:
                continue
            typ = hints[k]
            kw[k] = tuple(x) if typing.get_origin(typ) in (tuple, Tuple) else x
        return cls(**kw)

    return Config(name=d.get("name", "ctsac"), env=build(EnvConfig, d["env"]),
                  agent=build(AgentConfig, d["agent"]),
                  curriculum=build(CurriculumConfig, d["curriculum"]),
                  train=build(TrainConfig, d["train"]))
