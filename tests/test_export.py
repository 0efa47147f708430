"""Export to PyTorch (SPEC 5): parity of the torch actors with the JAX actors, the raw-scan
preprocessing against the simulator's clustering, the policy files, and one-line errors."""

import json
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import run_folders
import torch

from ctsac_jax import config as C
from ctsac_jax import export_to_torch as ex
from ctsac_jax import torch_policy as tp
from ctsac_jax.config import AgentConfig
from ctsac_jax.policy_io import PolicyLoadError
from ctsac_jax.sac import SAC
from ctsac_jax.td3 import TD3
from envs import lidar
from envs.config import EnvConfig
from envs.nav_env import NavEnv
from envs.robot import command as env_command
from envs.worlds import build_bank

TOL = 1e-5
D = EnvConfig().obs_size
ARCHS = {  # name -> agent config (obs size D = 32 segments + 4)
    "compact": AgentConfig(embed=128, heads=8),
    "paper": AgentConfig(),
    "mlp": AgentConfig(network="mlp", history=1, mlp_hidden=(256, 256)),
    "td3": AgentConfig(algo="td3", network="mlp", history=1, td3_hidden=(800, 600)),
}
NO_REALISM = dict(range_noise_std=(0.0, 0.0), beam_dropout=(0.0, 0.0), obs_delay=(0, 0),
                  action_delay=(0, 0))


def make_agent(a):
    return (TD3 if a.algo == "td3" else SAC)(a, D)


def random_params(agent, seed=0):
    """Actor parameters of the agent's shapes with random values everywhere (biases and
    LayerNorm too, so that a misplaced bias or scale shows), without compiling Flax's init."""
    T = agent.cfg.history
    shapes = jax.eval_shape(lambda: agent.actor_net.init(
        jax.random.PRNGKey(0), jnp.zeros((1, T, D)), jnp.zeros((1, T), jnp.int32))["params"])
    rng = np.random.default_rng(seed)

    def fill(path, s):
        name = path[-1].key
        if name == "kernel":
            fan_in = np.prod(s.shape[:-1]) if path[-2].key == "out" else s.shape[0]
            return rng.normal(0, 1 / np.sqrt(fan_in), s.shape).astype(np.float32)
        base = 1.0 if name == "scale" else 0.0
        return (base + rng.normal(0, 0.2, s.shape)).astype(np.float32)

    return jax.tree_util.tree_map_with_path(fill, shapes)


def jax_out(agent, params, obs, first, valid):
    """Per-step (mu, log_std) and the last step's deterministic action, from the JAX agent's
    own code (policy_out / act), not from the exporter."""
    obs, first, valid = jnp.asarray(obs), jnp.asarray(first), jnp.asarray(valid)
    act = np.asarray(agent.act(params, obs, first, valid, jax.random.PRNGKey(0),
                               deterministic=True))
    if isinstance(agent, TD3):
        return np.asarray(agent.actor_net.apply({"params": params}, obs)), None, act
    from ctsac_jax.networks import segment_ids

    mu, log_std = agent.policy_out(params, obs, segment_ids(first, valid))
    return np.asarray(mu), np.asarray(log_std), act


def assert_parity(agent, params, policy, obs, first, valid):
    mu_j, ls_j, act_j = jax_out(agent, params, obs, first, valid)
    mu_t, ls_t = policy.actor_out(obs, first, valid)
    np.testing.assert_allclose(mu_t, mu_j, atol=TOL, rtol=0)
    np.testing.assert_allclose(np.tanh(mu_t[:, -1]), act_j, atol=TOL, rtol=0)
    if ls_j is not None:
        np.testing.assert_allclose(ls_t, ls_j, atol=TOL, rtol=0)
    else:
        assert np.all(ls_t == -np.inf)  # TD3 is deterministic
    return mu_t, ls_t


def random_histories(T, B=16, seed=0, D=D):
    """States in the observation's ranges, random episode starts and padding before them."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (B, T, D)).astype(np.float32)
    obs[..., : D - 4] = np.abs(obs[..., : D - 4])  # (with a last action, 2 of them are not)
    start = rng.integers(0, T, (B, 1))
    valid = np.arange(T)[None] >= start
    first = (np.arange(T)[None] == start) | (valid & (rng.uniform(size=(B, T)) < 0.2))
    obs[~valid] = 0.0  # padding as the trainer writes it
    return obs, first, valid


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def agents():
    out = {}
    for name, a in ARCHS.items():
        agent = make_agent(a)
        out[name] = (agent, random_params(agent, seed=len(out)))
    return out


# ---- a short rollout of the simulator without realism noise -------------------------------------
@pytest.fixture(scope="module")
def rollout():
    """States, raw scans and poses of 4 robots for 36 steps (episodes cut every 13 steps, so
    histories cross episode boundaries)."""
    return simulate(EnvConfig(worlds_per_level=1, pairs_per_world=8, **NO_REALISM))


def simulate(cfg):
    bank = build_bank(jax.random.PRNGKey(0), cfg, levels=(0,))  # one level keeps it fast
    env = NavEnv(cfg, bank, episode_steps=13)
    N, S = 4, 36
    reset = jax.jit(jax.vmap(env.reset_with, in_axes=(None, 0, None)))
    step = jax.jit(jax.vmap(env.step_with, in_axes=(None, 0, 0)))
    scan = jax.jit(jax.vmap(env.scan, in_axes=(None, 0, None)))
    st = reset(bank, jax.random.split(jax.random.PRNGKey(1), N), env.default_level_probs)
    rec = {k: [] for k in ("obs", "first", "ranges", "x", "y", "theta", "v", "w", "goal")}
    for t in range(S):
        if t:
            act = jax.random.uniform(jax.random.PRNGKey(t), (N, 2), minval=-1, maxval=1)
            st = step(bank, st, act.at[:, 0].set(0.5 * act[:, 0] + 0.5))
        clean, noisy = scan(bank, st, jax.random.PRNGKey(7))
        r = st.pipeline_state.robot
        for k, v in (("obs", st.obs), ("first", st.info["first"] > 0), ("ranges", noisy),
                     ("x", r.x), ("y", r.y), ("theta", r.theta), ("v", r.v), ("w", r.w),
                     ("goal", st.pipeline_state.goal)):
            rec[k].append(np.asarray(v))
    rec = {k: np.stack(v, 1) for k, v in rec.items()}  # (N, S, ...)
    assert rec["first"][:, 1:].any(), "the rollout should cross an episode boundary"
    return cfg, rec


def windows(rec, T):
    """Every (robot, step) history of length T: (N*S, T, D) with flags, as the trainer
    keeps them (zeros and valid=False before the robot's first observation)."""
    obs, first = rec["obs"], rec["first"].copy()
    first[:, 0] = True
    N, S = first.shape
    D = obs.shape[-1]
    pad_o = np.concatenate([np.zeros((N, T - 1, D), np.float32), obs], 1)
    pad_f = np.concatenate([np.zeros((N, T - 1), bool), first], 1)
    pad_v = np.concatenate([np.zeros((N, T - 1), bool), np.ones((N, S), bool)], 1)
    idx = np.arange(S)[:, None] + np.arange(T)[None]
    return (pad_o[:, idx].reshape(N * S, T, D), pad_f[:, idx].reshape(N * S, T),
            pad_v[:, idx].reshape(N * S, T))


def goal_in_robot_frame(rec, n, t):
    dx, dy = rec["goal"][n, t] - np.array([rec["x"][n, t], rec["y"][n, t]])
    th = float(rec["theta"][n, t])
    return (np.cos(th) * dx + np.sin(th) * dy, -np.sin(th) * dx + np.cos(th) * dy)


# ---- run folders the exporter reads -------------------------------------------------------------
@pytest.fixture(scope="module")
def compact_run(agents, tmp_path_factory):
    """A run folder written directly (no training): compact transformer, random weights."""
    agent, params = agents["compact"]
    return write_run(tmp_path_factory.mktemp("compact") / "run", agent.cfg, params)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A real (short) training run of the smoke config: about 90 s on a busy 2-core CPU."""
    from ctsac_jax.train import run

    tmp = tmp_path_factory.mktemp("smoke")
    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        "train.run_dir=" + str(tmp), "train.total_env_steps=1600"]))
    return run(cfg, quiet=True)["run_dir"]


def _export(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "policy.pt"
    assert ex.main([run_dir, "--out", str(out)]) == 0
    return str(out)


@pytest.fixture(scope="module")
def compact_export(compact_run, tmp_path_factory):
    return _export(compact_run, tmp_path_factory)


@pytest.fixture(scope="module")
def smoke_export(smoke_run, tmp_path_factory):
    return _export(smoke_run, tmp_path_factory)


def run_and_export(request, which):
    """(run folder, exported policy.pt) of 'compact' (fast) or 'smoke' (trained, slow)."""
    return request.getfixturevalue(f"{which}_run"), request.getfixturevalue(f"{which}_export")


SOURCES = ["compact", pytest.param("smoke", marks=pytest.mark.slow)]


def write_run(tmp, agent_cfg, params, step=3):
    """A run folder of our own: config.json and a checkpoint whose policy item holds params."""
    return run_folders.write_run(tmp, C.Config(agent=agent_cfg), params, step)


# ---- parity of the networks ------------------------------------------------------------------
@pytest.mark.parametrize("name", ["compact", "paper", "mlp", "td3"])
def test_parity_on_random_histories(agents, name):
    agent, params = agents[name]
    pol = ex.build_torch_policy_from_jax(agent.cfg, params)
    obs, first, valid = random_histories(agent.cfg.history, B=4 if name == "paper" else 16)
    assert_parity(agent, params, pol, obs, first, valid)


def test_parity_where_log_std_is_clipped(agents):
    """Log-std outputs moved to straddle both clip limits: clipped values match too."""
    from ctsac_jax.networks import segment_ids

    agent, params = agents["compact"]
    a = agent.cfg
    obs, first, valid = random_histories(a.history, seed=1)
    raw = np.asarray(agent.actor_net.apply({"params": params}, jnp.asarray(obs), segment_ids(
        jnp.asarray(first), jnp.asarray(valid))))[..., 2:]
    b = np.array(params["head2"]["bias"])
    b[2:] += np.array([a.log_std_min, a.log_std_max]) - np.median(raw, axis=(0, 1))
    params = dict(params, head2=dict(params["head2"], bias=b))
    pol = ex.build_torch_policy_from_jax(a, params)
    _, ls = assert_parity(agent, params, pol, obs, first, valid)
    for i, lim in enumerate((a.log_std_min, a.log_std_max)):
        assert 0.2 < (ls[..., i] == lim).mean() < 0.8


@pytest.mark.parametrize("name", ["compact", "mlp", "td3"])
def test_parity_on_environment_histories(agents, rollout, name):
    agent, params = agents[name]
    pol = ex.build_torch_policy_from_jax(agent.cfg, params)
    assert_parity(agent, params, pol, *windows(rollout[1], agent.cfg.history))


def test_masks_match_the_jax_networks():
    from ctsac_jax import networks

    _, first, valid = random_histories(7, seed=3)
    seg_j = networks.segment_ids(jnp.asarray(first), jnp.asarray(valid))
    seg_t = tp.segment_ids(torch.as_tensor(first), torch.as_tensor(valid))
    np.testing.assert_array_equal(seg_t.numpy(), np.asarray(seg_j))
    np.testing.assert_array_equal(tp.visibility(seg_t).numpy(),
                                  np.asarray(networks.visibility(seg_j)))
    np.testing.assert_array_equal(tp.sinusoid(7, 16).numpy(), np.asarray(networks.sinusoid(7, 16)))


# ---- raw-scan preprocessing ------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["direction", "uniform"])
@pytest.mark.parametrize("d", [8, 32, 48])
def test_segment_geometry_matches_envs_lidar(mode, d):
    np.testing.assert_array_equal(tp.segment_edges(d, mode), lidar.segment_edges(d, mode))
    mod = tp.ScanPolicy(ex.policy_config(ARCHS["mlp"], EnvConfig(
        n_segments=d, segmentation=mode, n_beams=720)))
    rng = np.random.default_rng(d)
    edges = lidar.segment_edges(d, mode)
    angles = np.concatenate([rng.uniform(-10, 10, 2000), edges, np.nextafter(edges, 9),
                             np.nextafter(edges, -9), edges + 2 * np.pi, edges - 4 * np.pi])
    np.testing.assert_array_equal(mod.segment_of(torch.as_tensor(angles)).numpy(),
                                  lidar.assign_segments(angles, d, mode))


@pytest.mark.parametrize("mode", ["direction", "uniform"])
def test_clustering_matches_envs_lidar(mode):
    """Simulated beams through the env's own gather table and normalisation (jitted, as the
    env runs); an arbitrary scan (another beam count, with inf / NaN / 0 returns) against
    cluster_raw."""
    d, n, max_range = 32, 360, 6.0
    env_cfg = EnvConfig(n_segments=d, segmentation=mode)
    pol = ex.build_torch_policy_from_jax(*_mlp(), env_cfg)
    table = lidar.segment_layout(n, d, mode)
    env_segments = jax.jit(lambda r: lidar.cluster(jnp.clip(r, 0, max_range), table) / max_range)
    rng = np.random.default_rng(5)
    r = rng.uniform(0.05, 7.0, n).astype(np.float32)
    perm = rng.permutation(n)
    s = pol.state_vector(r[perm], lidar.beam_angles(n)[perm], 0.0, 0.0, goal=(1.0, 0.0))
    np.testing.assert_array_equal(s[:d], np.asarray(env_segments(r)))
    m = 1000
    r = rng.uniform(0.05, 7.0, m).astype(np.float32)
    r[rng.uniform(size=m) < 0.1] = np.inf
    r[rng.uniform(size=m) < 0.05] = np.nan
    r[rng.uniform(size=m) < 0.05] = 0.0
    a = rng.uniform(-4, 4, m)
    raw = jax.jit(lambda r, a: lidar.cluster_raw(r, a, d, mode, max_range, xp=jnp) / max_range)
    with jax.enable_x64(True):  # angles in float64, as segment_layout assigns them
        ref = np.asarray(raw(jnp.asarray(r), jnp.asarray(a)))
    np.testing.assert_array_equal(pol.state_vector(r, a, 0.0, 0.0, goal=(1.0, 0.0))[:d], ref)


def _mlp():
    agent = make_agent(ARCHS["mlp"])
    return agent.cfg, random_params(agent)


def test_state_vector_matches_the_environment(rollout):
    """NavPolicy's state from the raw scan (beams shuffled) and the pose equals state.obs."""
    assert_states_match(*rollout)


def test_state_vector_matches_the_environment_across_the_goal_distance_clip():
    """A goal-distance clip (3 m) and scale (2 m) that level 1's goals (1.5-5 m) cross, so
    that the exporter's copy of them is checked on both sides, as in a 20 m world with goals
    beyond the default 23 m clip."""
    cfg, rec = simulate(EnvConfig(worlds_per_level=1, pairs_per_world=8, goal_dist_clip=3.0,
                                  goal_dist_scale=2.0, **NO_REALISM))
    dist = rec["obs"][..., cfg.n_segments + 2]
    assert (dist == np.float32(1.5)).any() and (dist < 1.4).any()
    assert_states_match(cfg, rec)


def test_policy_files_without_a_clip_keep_the_old_observation():
    """Files exported before env.goal_dist_clip existed: their simulator read
    min(d / goal_dist_scale, 3), and so does their policy."""
    agent_cfg, params = _mlp()
    cfg = ex.policy_config(agent_cfg, EnvConfig(goal_dist_scale=10.0))
    del cfg["goal_dist_clip"]
    mod = tp.ScanPolicy(cfg)
    ranges, angles = torch.full((360,), 5.0), torch.as_tensor(lidar.beam_angles(360))
    for d, want in ((12.0, 1.2), (29.0, 2.9), (40.0, 3.0)):
        got = float(mod.state(ranges, angles, 0.0, 0.0, d, 0.0)[-2])
        assert got == pytest.approx(want, abs=1e-6)
    new = tp.ScanPolicy(ex.policy_config(agent_cfg, EnvConfig()))
    assert float(new.state(ranges, angles, 0.0, 0.0, 40.0, 0.0)[-2]) == 1.0


def assert_states_match(cfg, rec):
    pol = ex.build_torch_policy_from_jax(*_mlp(), cfg)
    angles = lidar.beam_angles(cfg.n_beams)
    rng = np.random.default_rng(0)
    d = cfg.n_segments
    N, S = rec["first"].shape
    for n in range(N):
        for t in range(S):
            perm = rng.permutation(cfg.n_beams)
            s = pol.state_vector(rec["ranges"][n, t][perm], angles[perm], rec["v"][n, t],
                                 rec["w"][n, t], goal=goal_in_robot_frame(rec, n, t))
            np.testing.assert_array_equal(s[:d], rec["obs"][n, t, :d])  # the clustering: exact
            np.testing.assert_allclose(s[d:], rec["obs"][n, t, d:], atol=2e-6, rtol=0)


def _mlp_for(env_cfg):
    """A CSAC actor for another observation size (Flax's own initial weights)."""
    a = AgentConfig(network="mlp", history=1, mlp_hidden=(64, 64))
    agent = SAC(a, env_cfg.obs_size)
    params = agent.actor_net.init(jax.random.PRNGKey(0), jnp.zeros((1, 1, env_cfg.obs_size)),
                                  jnp.zeros((1, 1), jnp.int32))["params"]
    return a, params


def test_state_with_segment_means_and_the_last_action_matches_the_environment():
    """env.lidar_features="min+mean" and env.obs_last_action: the exported state from the raw
    scan (beams shuffled) is the simulator's observation: minima exactly, means to float32
    rounding (summed in another order), the last action as the module holds it."""
    cfg, rec = simulate(EnvConfig(worlds_per_level=1, pairs_per_world=8,
                                  lidar_features="min+mean", obs_last_action=True, **NO_REALISM))
    d = cfg.n_segments
    assert cfg.obs_size == 2 * d + 6 and rec["obs"].shape[-1] == cfg.obs_size
    pol = ex.build_torch_policy_from_jax(*_mlp_for(cfg), cfg)
    angles = lidar.beam_angles(cfg.n_beams)
    rng = np.random.default_rng(0)
    N, S = rec["first"].shape
    for n in range(N):
        for t in range(S):
            perm = rng.permutation(cfg.n_beams)
            pol.module.last_action.copy_(torch.as_tensor(rec["obs"][n, t, -2:]))
            s = pol.state_vector(rec["ranges"][n, t][perm], angles[perm], rec["v"][n, t],
                                 rec["w"][n, t], goal=goal_in_robot_frame(rec, n, t))
            o = rec["obs"][n, t]
            np.testing.assert_array_equal(s[:d], o[:d])
            np.testing.assert_allclose(s[d:2 * d], o[d:2 * d], atol=2e-6, rtol=0)
            np.testing.assert_allclose(s[2 * d:], o[2 * d:], atol=2e-6, rtol=0)
    starts = rec["obs"][rec["first"]][:, -2:]
    np.testing.assert_array_equal(starts, np.tile([-1.0, 0.0], (len(starts), 1)))


def test_state_with_the_progress_memory_matches_the_environment():
    """env.obs_progress_memory: the exported module, told each period's goal distance
    (remember(), as step() does), holds the simulator's closest approach and the periods
    since it, and its state ends as the observation does; reset() starts them again."""
    cfg, rec = simulate(EnvConfig(worlds_per_level=1, pairs_per_world=8,
                                  obs_progress_memory=True, progress_memory_steps=9,
                                  **NO_REALISM))
    d = cfg.n_segments
    assert cfg.obs_size == d + 6
    pol = ex.build_torch_policy_from_jax(*_mlp_for(cfg), cfg)
    angles = lidar.beam_angles(cfg.n_beams)
    N, S = rec["first"].shape
    for n in range(N):
        for t in range(S):
            if t == 0 or rec["first"][n, t]:
                pol.reset()
            goal = goal_in_robot_frame(rec, n, t)
            pol.module.remember(float(np.hypot(*goal)))
            s = pol.state_vector(rec["ranges"][n, t], angles, rec["v"][n, t], rec["w"][n, t],
                                 goal=goal)
            np.testing.assert_array_equal(s[:d], rec["obs"][n, t, :d])
            np.testing.assert_allclose(s[d:], rec["obs"][n, t, d:], atol=2e-6, rtol=0)
    mem = rec["obs"][..., -2:]
    assert (mem[..., 0] > 0.01).any() and (mem[..., 1] == 1.0).any()  # both moved, clipped
    np.testing.assert_array_equal(mem[rec["first"]], 0.0)
    # act() (the TorchScript step) keeps the memory itself: 1 m farther than the best, 1 period
    pol.reset()
    r = np.full(cfg.n_beams, 3.0, np.float32)
    for g in ((2.0, 0.0), (3.0, 0.0)):
        pol.act(r, angles, 0.0, 0.0, goal=g)
    assert (float(pol.module.d_best), int(pol.module.since_best)) == (2.0, 1)
    np.testing.assert_allclose(pol.state_vector(r, angles, 0.0, 0.0, goal=(3.0, 0.0))[-2:],
                               [1.0 / cfg.goal_dist_scale, 1.0 / 9], atol=1e-7)


def test_the_last_action_is_the_policys_own_command():
    """After act(), the next state ends with the action behind the returned command; reset()
    puts back the stopped command (-1, 0), as the simulator starts an episode."""
    cfg = EnvConfig(obs_last_action=True)
    pol = ex.build_torch_policy_from_jax(*_mlp_for(cfg), cfg)
    r, a = np.full(360, 3.0, np.float32), lidar.beam_angles(360)
    assert list(pol.state_vector(r, a, 0.0, 0.0, goal=(2.0, 1.0))[-2:]) == [-1.0, 0.0]
    v, w = pol.act(r, a, 0.0, 0.0, goal=(2.0, 1.0))
    last = pol.state_vector(r, a, v, w, goal=(2.0, 1.0))[-2:]
    np.testing.assert_allclose(last, [2 * v / cfg.v_max - 1, w / cfg.w_max], atol=1e-6)
    assert not np.allclose(last, [-1.0, 0.0])
    pol.reset()
    assert list(pol.state_vector(r, a, 0.0, 0.0, goal=(2.0, 1.0))[-2:]) == [-1.0, 0.0]


@pytest.mark.parametrize("name", ["compact", "td3", pytest.param("smoke", marks=pytest.mark.slow)])
def test_commands_from_raw_scans_match_the_jax_agent(request, agents, rollout, name):
    """Robot by robot, step by step: NavPolicy on raw scans (reset at each new episode) gives
    the command the JAX agent gives on the environment's own observation histories."""
    cfg, rec = rollout
    if name == "smoke":  # the trained actor, through its exported file, on its own observation
        from ctsac_jax.policy_io import load

        run_dir, pt = run_and_export(request, "smoke")
        run_cfg, agent, params, _ = load(run_dir)
        pol = tp.load_policy(pt)
        cfg, rec = simulate(run_cfg.env.replace(worlds_per_level=1, pairs_per_world=8,
                                                goal_distance=(0.0, 0.0), **NO_REALISM))
    else:
        agent, params = agents[name]
        pol = ex.build_torch_policy_from_jax(agent.cfg, params, cfg)
    _, _, act = jax_out(agent, params, *windows(rec, agent.cfg.history))
    N, S = rec["first"].shape
    want = np.stack(env_command(act.T, cfg), -1).reshape(N, S, 2)
    angles = lidar.beam_angles(cfg.n_beams)
    got = np.zeros_like(want)
    for n in range(N):
        for t in range(S):
            if t == 0 or rec["first"][n, t]:
                pol.reset()
            if cfg.obs_last_action:  # the simulator's last action (the rollout's random one)
                pol.module.last_action.copy_(torch.as_tensor(rec["obs"][n, t, -2:]))
            got[n, t] = pol.act(rec["ranges"][n, t], angles, rec["v"][n, t], rec["w"][n, t],
                                goal=goal_in_robot_frame(rec, n, t))
    np.testing.assert_allclose(got, want, atol=TOL, rtol=0)
    assert np.all((got[..., 0] >= 0) & (got[..., 0] <= cfg.v_max))
    assert np.all(np.abs(got[..., 1]) <= cfg.w_max)


# ---- files ----------------------------------------------------------------------------------
@pytest.mark.parametrize("which", SOURCES)
def test_exported_files(request, which):
    """policy.pt through load_policy and the TorchScript file through torch.jit.load."""
    from ctsac_jax.policy_io import load

    run_dir, exported = run_and_export(request, which)
    cfg, agent, params, step = load(run_dir)
    pol = tp.load_policy(exported)
    c = pol.config
    assert (c["arch"], c["embed"], c["history"], c["n_segments"], c["source"]["step"]) == (
        "transformer", cfg.agent.embed, cfg.agent.history, cfg.env.n_segments, step)
    assert_parity(agent, params, pol, *random_histories(cfg.agent.history, seed=2,
                                                        D=cfg.env.obs_size))
    # TorchScript: same module, same history behaviour, same commands.
    ts = torch.jit.load(os.path.splitext(exported)[0] + ".ts")
    rng = np.random.default_rng(1)
    angles = lidar.beam_angles(360)
    pol.reset()
    ts.reset()
    for i in range(5):
        r = rng.uniform(0.1, 7, 360)
        r[rng.uniform(size=360) < 0.05] = np.inf
        g = (float(rng.uniform(-4, 4)), float(rng.uniform(-4, 4)))
        v, w = pol.act(r, angles, 0.4, -0.3, goal=g)
        out = ts.step(torch.as_tensor(r), torch.as_tensor(angles), 0.4, -0.3,
                      float(np.hypot(*g)), float(np.arctan2(g[1], g[0])), True)
        np.testing.assert_allclose(out.numpy(), [v, w], atol=1e-6)


def test_export_from_a_checkpoint_step(compact_run, tmp_path):
    ck = os.path.join(compact_run, "checkpoints")
    step = max(int(s) for s in os.listdir(ck) if s.isdigit())
    res = ex.export(os.path.join(ck, str(step)), str(tmp_path / "p.pt"), torchscript=False,
                    say=lambda *a: None)
    assert res["step"] == step and set(res["written"]) == {"pt"}
    assert max(res["parity"].values()) < TOL


@pytest.mark.parametrize("name", ["mlp", "td3"])
def test_export_of_other_architectures(agents, tmp_path, name):
    agent, params = agents[name]
    run_dir = write_run(tmp_path / "run", agent.cfg, params)
    out = str(tmp_path / "out" / "policy.pt")
    assert ex.main([run_dir, "--out", out, "--torchscript", str(tmp_path / "p.ts")]) == 0
    pol = tp.load_policy(out)
    assert pol.config["arch"] == name
    obs, first, valid = random_histories(agent.cfg.history, seed=4)
    assert_parity(agent, params, pol, obs, first, valid)
    ts = torch.jit.load(str(tmp_path / "p.ts"))
    with torch.no_grad():
        mu, _ = ts(torch.as_tensor(obs), tp.segment_ids(torch.as_tensor(first),
                                                        torch.as_tensor(valid)))
    np.testing.assert_allclose(mu.numpy(), pol.actor_out(obs, first, valid)[0], atol=1e-6)


@pytest.mark.slow
def test_export_of_the_paper_size(agents, tmp_path):
    agent, params = agents["paper"]
    run_dir = write_run(tmp_path / "run", agent.cfg, params)
    out = str(tmp_path / "policy.pt")
    assert ex.main([run_dir, "--out", out]) == 0
    assert_parity(agent, params, tp.load_policy(out), *random_histories(10, B=2, seed=5))
    assert torch.jit.load(os.path.splitext(out)[0] + ".ts") is not None


def test_torch_policy_imports_without_jax(compact_export):
    exported = compact_export
    code = (
        "import sys\n"
        "for m in ('jax', 'jaxlib', 'flax', 'optax', 'orbax'): sys.modules[m] = None\n"
        "import numpy as np\n"
        "from ctsac_jax.torch_policy import load_policy, beam_angles\n"
        f"p = load_policy({exported!r})\n"
        "print(*p.act(np.full(360, 2.0), beam_angles(360), 0.2, 0.0, goal=(2.0, 1.0)))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    pol = tp.load_policy(exported)
    want = pol.act(np.full(360, 2.0), lidar.beam_angles(360), 0.2, 0.0, goal=(2.0, 1.0))
    np.testing.assert_allclose([float(x) for x in res.stdout.split()], want, atol=1e-6)


def test_benchmark_reports_latency(agents):
    agent, params = agents["mlp"]
    res = ex.build_torch_policy_from_jax(agent.cfg, params).benchmark(reps=5)
    assert res["reps"] == 5 and res["threads"] == 1
    assert 0 < res["median_ms"] <= res["p90_ms"]


# ---- errors: one line, naming the problem -----------------------------------------------------
def _main_error(capsys, argv):
    rc = ex.main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error: ") and "\n" not in err, (rc, err)
    return err


def test_missing_and_foreign_paths(capsys, tmp_path, compact_run):
    run_dir = compact_run
    out = ["--out", str(tmp_path / "p.pt")]
    assert "no such file" in _main_error(capsys, [str(tmp_path / "nope")] + out)
    with pytest.raises(PolicyLoadError, match="no such file"):
        ex.export(str(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    assert "no config.json" in _main_error(capsys, [str(tmp_path / "empty")] + out)
    bad = tmp_path / "garbage"
    (bad / "checkpoints" / "7").mkdir(parents=True)
    shutil.copy(os.path.join(run_dir, "config.json"), bad / "config.json")
    (bad / "checkpoints" / "7" / "policy").write_bytes(os.urandom(256))
    assert "checkpoint" in _main_error(capsys, [str(bad)] + out)
    other = json.load(open(os.path.join(run_dir, "config.json")))
    other["agent"]["embed"] = 32  # config and checkpoint of different sizes
    (bad / "checkpoints" / "7" / "policy").unlink()
    (bad / "checkpoints" / "7").rmdir()
    shutil.copytree(os.path.join(run_dir, "checkpoints"), bad / "checkpoints",
                    dirs_exist_ok=True)
    json.dump(other, open(bad / "config.json", "w"))
    err = _main_error(capsys, [str(bad)] + out)  # orbax restores the stored shapes as they are
    assert "has shape (2, 8, 16); the run's config needs (2, 8, 4)" in err  # H=8, dh 16 vs 4
    other["agent"]["network"] = "lstm"
    json.dump(other, open(bad / "config.json", "w"))
    assert "unknown architecture" in _main_error(capsys, [str(bad)] + out)
    assert not (tmp_path / "p.pt").exists()


def test_unknown_architecture_in_the_api():
    with pytest.raises(ex.ExportError, match="unknown architecture"):
        ex.policy_config(AgentConfig(network="gru"), EnvConfig())
    with pytest.raises(ValueError, match="unknown policy architecture"):
        tp.build_actor(dict(arch="gru"))


def test_policy_file_errors(tmp_path, compact_export):
    exported = compact_export
    cases = {"missing": None, "garbage": os.urandom(100), "foreign": "torch"}
    for name, content in cases.items():
        p = tmp_path / f"{name}.pt"
        if content == "torch":
            torch.save({"weights": torch.zeros(3)}, p)
        elif content is not None:
            p.write_bytes(content)
        with pytest.raises(tp.PolicyFileError) as e:
            tp.load_policy(str(p))
        assert "\n" not in str(e.value) and str(p) in str(e.value)
    blob = torch.load(exported, weights_only=True)
    blob["config"]["embed"] = 2 * blob["config"]["embed"]  # weights of another size
    torch.save(blob, tmp_path / "resized.pt")
    with pytest.raises(tp.PolicyFileError, match="size mismatch"):
        tp.load_policy(str(tmp_path / "resized.pt"))


def test_bad_scans(agents):
    pol = ex.build_torch_policy_from_jax(*_mlp())
    a = lidar.beam_angles(360)
    for ranges, angles, match in ((np.ones(359), a, "differ in length: 359 vs 360"),
                                  (np.ones((2, 180)), a.reshape(2, 180), "ranges must be 1-D"),
                                  (np.ones(360), a[None], "angles must be 1-D"),
                                  (np.ones(0), np.ones(0), "empty"),
                                  (np.ones(360), np.full(360, np.nan), "angles must be finite")):
        with pytest.raises(ValueError, match=match) as e:
            pol.act(ranges, angles, 0.0, 0.0, goal=(1.0, 0.0))
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="odometry v and w must be finite"):
        pol.act(np.ones(360), a, np.nan, 0.0, goal=(1.0, 0.0))
    with pytest.raises(ValueError, match="goal"):
        pol.act(np.ones(360), a, 0.0, 0.0)
    with pytest.raises(ValueError, match="goal"):
        pol.act(np.ones(360), a, 0.0, 0.0, goal=(1.0, 2.0, 3.0))


def test_act_through_torchscript_equals_the_eager_module(agents):
    """act() runs the scripted copy of the module; it must decide as the eager module does."""
    agent, params = agents["compact"]
    pol = ex.build_torch_policy_from_jax(agent.cfg, params)
    rng = np.random.default_rng(3)
    angles = tp.beam_angles(360).astype(np.float32)
    scans = rng.uniform(0.1, 7.0, (6, 360)).astype(np.float32)
    pol.reset()
    fast = [pol.act(s, angles, 0.4, -0.2, goal=(2.0, 1.0)) for s in scans]
    assert not isinstance(pol._step, type(pol.module.step))  # the scripted path was taken
    pol.reset()
    with torch.inference_mode():
        eager = [pol.module.step(torch.as_tensor(s), torch.as_tensor(angles), 0.4, -0.2,
                                 float(np.hypot(2.0, 1.0)), float(np.arctan2(1.0, 2.0)), True)
                 for s in scans]
    np.testing.assert_allclose(np.array(fast), np.array([e.numpy() for e in eager]),
                               rtol=1e-5, atol=1e-6)


def test_the_visit_memory_is_refused_in_one_line():
    """env.obs_visit_memory needs the robot's pose each period, which the module does not take:
    export refuses it by name instead of writing a policy whose states would differ."""
    agent = AgentConfig(network="transformer", history=3, embed=16, heads=2)
    with pytest.raises(ex.ExportError, match="obs_visit_memory"):
        ex.policy_config(agent, EnvConfig(obs_visit_memory=True))
    assert ex.policy_config(agent, EnvConfig())["obs_dim"] == EnvConfig().obs_size
