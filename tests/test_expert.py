"""The privileged demonstrator (envs/expert.py) and the robots it drives in training
(train.expert_robots): it reaches goals behind walls, and the trainer stores its actions while
the curriculum counts only the policy's robots."""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctsac_jax import config as C
from ctsac_jax.config import ConfigError
from envs import expert
from envs.nav_env import NavEnv

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))
import level_success  # noqa: E402  (the demonstrator's rollout lives there)
from batches import small_sac_and_labelled_batch  # noqa: E402


def _roll(cfg, bank, worlds, runs, steps):
    world = np.repeat(np.asarray(worlds), runs)
    keys = jax.random.split(jax.random.PRNGKey(3), len(world))
    return level_success.expert_outcomes(cfg, bank, world, keys, steps)


@pytest.mark.slow
def test_the_demonstrator_reaches_goals_behind_walls(field_bank):
    """Levels 1-4 (narrow passages and dead ends among them) from their stored pairs: nearly
    every run arrives; a broken path lookup (the field's rows and columns swapped, say) or
    steering away from the path makes it fail."""
    cfg, bank = field_bank
    lv = np.asarray(bank.level_start)
    worlds = np.concatenate([np.arange(lv[i], lv[i] + 2) for i in range(4)])
    out = _roll(cfg, bank, worlds, 6, 900)
    assert out[:, 3].all(), "every run ends within 900 steps"
    per_level = out[:, 0].reshape(4, -1).mean(1)
    assert per_level.min() >= 0.8, per_level
    assert out[:, 0].mean() >= 0.9, per_level


def test_the_demonstrator_needs_path_fields(cfg, bank):
    env = NavEnv(cfg, bank)
    st = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="progress_path"):
        expert.action(cfg, bank, st.pipeline_state)


@pytest.mark.fault
def test_expert_robots_are_checked():
    cfg = C.load("smoke")
    with pytest.raises(ConfigError, match="train.expert_robots: the demonstrator"):
        C.validate(C.apply_overrides(cfg, ["train.expert_robots=2"]))
    with pytest.raises(ConfigError, match="train.expert_robots: must lie"):
        C.validate(C.apply_overrides(cfg, ["train.expert_robots=16", "env.progress_path=true"]))


@pytest.mark.slow
def test_the_trainer_acts_with_the_demonstrator_and_counts_only_the_policy(tmp_path):
    from ctsac_jax.trainer import Trainer

    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        "train.expert_robots=3", "env.progress_path=true", "env.max_steps=(6,6,6,6,6,6)",
        "agent.bc_weight=1",
        f"train.run_dir={tmp_path}"]))
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    assert ts.cur.robot_ticket.shape == (cfg.train.num_envs - 3,)
    want = jax.vmap(lambda s: expert.action(cfg.env, tr.bank, s))(ts.env.pipeline_state)
    (ts2, st), _ = tr._env_iter(tr.bank, (ts, tr.zero_stats()), jax.random.PRNGKey(1))
    stored = np.asarray(ts2.replay.action[0])
    np.testing.assert_allclose(stored[:3], np.asarray(want)[:3], rtol=1e-6, atol=1e-6)
    assert not np.allclose(stored[3:], np.asarray(want)[3:], atol=1e-3)
    # agent.bc_weight: every robot's row carries the demonstrator's label, the policy's too
    np.testing.assert_allclose(np.asarray(ts2.replay.label[0]), np.asarray(want), rtol=1e-6,
                               atol=1e-6)
    # three chunks: the demonstrator's episodes are logged apart; the curriculum's tickets
    # (one per episode started) count exactly the policy robots' logged episodes
    chunk = jax.jit(tr.chunk)
    policy_eps = expert_eps = 0
    for _ in range(3):
        ts, st = chunk(ts, tr.bank)
        st = jax.device_get(st)
        assert np.isfinite(st["loss_bc"])
        policy_eps += int(st["episodes"])
        expert_eps += int(st["expert_episodes"])
    assert expert_eps > 0 and policy_eps > 0
    assert int(ts.cur.next_ticket) - (cfg.train.num_envs - 3) == policy_eps


def test_the_bc_term_is_the_distance_to_the_demonstrators_action():
    """agent.bc_weight: the actor's loss grows by bc_weight x mean |tanh(mu) - label|^2 at the
    learned step, and nothing else changes; labels equal to the policy's own mean action cost
    nothing."""
    from ctsac_jax.sac import SAC

    T, D = 3, 36
    base, batch = small_sac_and_labelled_batch(T, D)
    plain, bc = SAC(base, D), SAC(base.__class__(**{**base.__dict__, "bc_weight": 2.5}), D)
    st = plain.init(jax.random.PRNGKey(0))
    key, alpha = jax.random.PRNGKey(1), jnp.float32(0.1)
    l0, aux0 = plain._losses(st.actor, st.critic, st, batch, key, alpha)
    l1, aux1 = bc._losses(st.actor, st.critic, st, batch, key, alpha)
    mu, _ = plain.improve(st.actor, batch)
    want = float(np.mean(np.sum((np.tanh(np.asarray(mu)) - np.asarray(batch["label"][:, T - 1]))
                                ** 2, -1)))
    assert float(aux1["loss_bc"]) == pytest.approx(want, rel=1e-5)
    assert float(l1 - l0) == pytest.approx(2.5 * want, rel=1e-4)
    same = dict(batch, label=batch["label"].at[:, T - 1].set(jnp.tanh(mu)))
    _, aux2 = bc._losses(st.actor, st.critic, st, same, key, alpha)
    assert float(aux2["loss_bc"]) < 1e-10


def test_the_turn_weight_scales_the_turn_rates_share_of_the_bc_term():
    """agent.bc_turn_weight: the regression is (tanh(mu_v) - a_v)^2 + weight x (tanh(mu_w) -
    a_w)^2; at 0 a label that differs from the policy's mean action in w only costs nothing."""
    from ctsac_jax.sac import SAC

    T, D = 3, 36
    base, batch = small_sac_and_labelled_batch(T, D, bc_weight=2.5)
    agents = {w: SAC(base.__class__(**{**base.__dict__, "bc_turn_weight": w}), D)
              for w in (1.0, 0.3, 0.0)}
    st = agents[1.0].init(jax.random.PRNGKey(0))
    key, alpha = jax.random.PRNGKey(1), jnp.float32(0.1)
    mu, _ = agents[1.0].improve(st.actor, batch)
    sq = (np.tanh(np.asarray(mu)) - np.asarray(batch["label"][:, T - 1])) ** 2  # (B, 2)
    for w, agent in agents.items():
        _, aux = agent._losses(st.actor, st.critic, st, batch, key, alpha)
        want = float(np.mean(sq[:, 0] + w * sq[:, 1]))
        assert float(aux["loss_bc"]) == pytest.approx(want, rel=1e-5), w
    only_w = dict(batch, label=batch["label"].at[:, T - 1, 0].set(jnp.tanh(mu)[:, 0]))
    _, aux0 = agents[0.0]._losses(st.actor, st.critic, st, only_w, key, alpha)
    _, aux1 = agents[1.0]._losses(st.actor, st.critic, st, only_w, key, alpha)
    assert float(aux0["loss_bc"]) < 1e-10 < float(aux1["loss_bc"])


def test_the_absolute_bc_loss_is_the_mean_absolute_error_with_the_turn_weight():
    """agent.bc_loss=absolute: err = |tanh(mu_v) - a_v| + bc_turn_weight x |tanh(mu_w) - a_w|
    (its minimiser over one state's labels is their median, not their mean)."""
    from ctsac_jax.sac import SAC

    T, D = 3, 36
    base, batch = small_sac_and_labelled_batch(T, D, bc_weight=2.5)
    sq = SAC(base, D)
    st = sq.init(jax.random.PRNGKey(0))
    key, alpha = jax.random.PRNGKey(1), jnp.float32(0.1)
    mu, _ = sq.improve(st.actor, batch)
    gap = np.abs(np.tanh(np.asarray(mu)) - np.asarray(batch["label"][:, T - 1]))  # (B, 2)
    for w in (1.0, 0.3):
        agent = SAC(base.__class__(**{**base.__dict__, "bc_loss": "absolute",
                                      "bc_turn_weight": w}), D)
        _, aux = agent._losses(st.actor, st.critic, st, batch, key, alpha)
        assert float(aux["loss_bc"]) == pytest.approx(float(np.mean(gap[:, 0] + w * gap[:, 1])),
                                                      rel=1e-5), w
    _, aux_sq = sq._losses(st.actor, st.critic, st, batch, key, alpha)
    assert float(aux_sq["loss_bc"]) == pytest.approx(float(np.mean(np.sum(gap ** 2, -1))), rel=1e-5)


def test_the_pre_tanh_bc_loss_regresses_mu_on_the_labels_pre_image():
    """agent.bc_loss=pre_tanh: err = sum over (v, w) of weight x ((mu - atanh(clip(a, -0.95,
    0.95))) / atanh(0.95))^2: an error in mu itself, whose gradient does not fade where tanh(mu)
    nears the label's bound (on tanh(mu) it falls by 1 - tanh(mu)^2)."""
    from ctsac_jax.sac import BC_BOUND, SAC

    T, D = 3, 36
    base, batch = small_sac_and_labelled_batch(T, D, bc_weight=2.5)
    agent = SAC(base.__class__(**{**base.__dict__, "bc_loss": "pre_tanh",
                                  "bc_turn_weight": 0.3}), D)
    st = agent.init(jax.random.PRNGKey(0))
    key, alpha = jax.random.PRNGKey(1), jnp.float32(0.1)
    mu, _ = agent.improve(st.actor, batch)
    lab = np.clip(np.asarray(batch["label"][:, T - 1], np.float64), -0.95, 0.95)
    gap = (np.asarray(mu, np.float64) - np.arctanh(lab)) / np.arctanh(0.95)
    _, aux = agent._losses(st.actor, st.critic, st, batch, key, alpha)
    assert BC_BOUND == 0.95
    want = np.mean(gap[:, 0] ** 2 + 0.3 * gap[:, 1] ** 2)
    assert float(aux["loss_bc"]) == pytest.approx(float(want), rel=1e-4)


def test_the_q_filter_keeps_the_labels_the_critics_prefer():
    """agent.bc_filter: the regression counts only where min(Q1, Q2) at the demonstrator's
    action exceeds it at the policy's sampled action (recomputed here from the critics), and
    the other losses do not change."""
    from ctsac_jax import networks
    from ctsac_jax.sac import SAC

    T, D, B = 3, 36, 64
    base, batch = small_sac_and_labelled_batch(T, D, B, bc_weight=2.5)
    plain, filt = SAC(base, D), SAC(base.__class__(**{**base.__dict__, "bc_filter": True}), D)
    st = plain.init(jax.random.PRNGKey(0))
    key, alpha = jax.random.PRNGKey(1), jnp.float32(0.1)
    _, aux0 = plain._losses(st.actor, st.critic, st, batch, key, alpha)
    _, aux1 = filt._losses(st.actor, st.critic, st, batch, key, alpha)
    mu, log_std = plain.improve(st.actor, batch)
    pi, _ = networks.squashed_gaussian(mu, log_std, jax.random.split(key, 3)[0])
    seg = networks.segment_ids(batch["first"])[:, :T]
    acts = batch["action"][:, :T]

    def min_q(a_last):
        x = jnp.concatenate([batch["obs"][:, :T], acts.at[:, -1].set(a_last)], -1)
        qs = [plain.critic_net.apply({"params": jax.tree.map(lambda p: p[i], st.critic)}, x, seg,
                                     False)[:, -1, 0] for i in (1, 2)]
        return np.minimum(*map(np.asarray, qs))

    keep = min_q(batch["label"][:, T - 1]) > min_q(pi)
    err = np.sum((np.tanh(np.asarray(mu)) - np.asarray(batch["label"][:, T - 1])) ** 2, -1)
    assert 0 < keep.sum() < B  # both kinds of state occur in this batch
    assert float(aux1["bc_kept"]) == pytest.approx(keep.mean())
    assert float(aux1["loss_bc"]) == pytest.approx(float(np.sum(keep * err) / B), rel=1e-5)
    for k in ("loss_v", "loss_q", "loss_pi", "entropy"):
        assert float(aux1[k]) == pytest.approx(float(aux0[k]), rel=1e-6), k
    # agent.bc_filter_from: before that stage every label counts, from it on the filter
    late = SAC(base.__class__(**{**base.__dict__, "bc_filter": True, "bc_filter_from": 4}), D)
    for stage, want in ((3, np.ones(B)), (4, keep), (5, keep)):
        staged = dict(batch, stage=jnp.int32(stage))
        _, aux2 = late._losses(st.actor, st.critic, st, staged, key, alpha)
        assert float(aux2["bc_kept"]) == pytest.approx(want.mean()), stage
        assert float(aux2["loss_bc"]) == pytest.approx(float(np.sum(want * err) / B),
                                                       rel=1e-5), stage


@pytest.mark.fault
def test_bc_weight_is_checked():
    cfg = C.load("smoke")
    with pytest.raises(ConfigError, match="agent.bc_weight: the demonstrator"):
        C.validate(C.apply_overrides(cfg, ["agent.bc_weight=1"]))
    with pytest.raises(ConfigError, match="agent.bc_weight: must be >= 0"):
        C.validate(C.apply_overrides(cfg, ["agent.bc_weight=-1", "env.progress_path=true"]))
    with pytest.raises(ConfigError, match="agent.bc_filter: filters"):
        C.validate(C.apply_overrides(cfg, ["agent.bc_filter=true"]))
    ok = ["agent.bc_weight=1", "env.progress_path=true"]
    with pytest.raises(ConfigError, match="agent.bc_filter_from: is the stage"):
        C.validate(C.apply_overrides(cfg, ok + ["agent.bc_filter_from=4"]))
    with pytest.raises(ConfigError, match=r"agent.bc_filter_from: must lie in \[1, 6\]"):
        C.validate(C.apply_overrides(cfg, ok + ["agent.bc_filter=true", "agent.bc_filter_from=7"]))
    C.validate(C.apply_overrides(cfg, ok + ["agent.bc_filter=true", "agent.bc_filter_from=4"]))


def test_the_trainer_gives_the_q_filter_its_stage(tmp_path):
    """agent.bc_filter_from=2: in stage 1 every label is kept, in stage 2 the filter decides."""
    from ctsac_jax.trainer import Trainer

    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        "env.progress_path=true", "agent.bc_weight=1", "agent.bc_filter=true",
        "agent.bc_filter_from=2", f"train.run_dir={tmp_path}"]))
    tr = Trainer(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    chunk = jax.jit(tr.chunk)
    kept = {}
    for stage in (1, 1, 2, 2):
        ts = ts.replace(cur=ts.cur.replace(stage=jnp.asarray(stage, ts.cur.stage.dtype)))
        ts, st = chunk(ts, tr.bank)
        st = jax.device_get(st)
        if st["n_updates"] > 0:
            kept.setdefault(stage, []).append(float(st["bc_kept"]) / float(st["n_updates"]))
    assert kept[1] and kept[2], kept
    assert all(k == pytest.approx(1.0) for k in kept[1]), kept
    assert all(k < 0.99 for k in kept[2]), kept
