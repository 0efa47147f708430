"""scripts/memory_ablation.py: inside memory_at_zero(which) an environment observes zeros where
that memory is, and everything else as before; outside it the memory is back."""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))

import memory_ablation  # noqa: E402


def _obs(cfg, bank, action=(-1.0, 1.0)):
    from envs.nav_env import NavEnv

    env = NavEnv(cfg, bank, episode_steps=1000)
    step = jax.jit(lambda s, a: env.step_with(bank, s, a, auto_reset=False))
    st = env.reset(jax.random.PRNGKey(5))
    for _ in range(12):  # turning on the spot: no closer, the steps since the best count
        st = step(st, jnp.array(action))
    return np.asarray(st.obs)


def test_held_at_zero_only_inside():
    from envs.config import EnvConfig
    from envs.worlds import build_bank

    cfg = EnvConfig(worlds_per_level=1, pairs_per_world=8, obs_progress_memory=True,
                    obs_delay=(0, 0), action_delay=(0, 0), range_noise_std=(0.0, 0.0),
                    beam_dropout=(0.0, 0.0))
    bank = build_bank(jax.random.PRNGKey(0), cfg, levels=(0,))
    d = cfg.n_segments + 4
    real = _obs(cfg, bank)
    assert np.any(real[d:d + 2] != 0)
    with memory_ablation.memory_at_zero():
        held = _obs(cfg, bank)
    np.testing.assert_array_equal(held[d:d + 2], 0.0)
    np.testing.assert_array_equal(held[:d], real[:d])
    np.testing.assert_array_equal(_obs(cfg, bank), real)


def test_the_visit_memory_held_at_zero_only_inside():
    from envs.config import EnvConfig
    from envs.worlds import build_bank

    cfg = EnvConfig(worlds_per_level=1, pairs_per_world=8, obs_progress_memory=True,
                    obs_visit_memory=True, visit_stride=2, visit_near=0.2, obs_delay=(0, 0),
                    action_delay=(0, 0), range_noise_std=(0.0, 0.0), beam_dropout=(0.0, 0.0))
    bank = build_bank(jax.random.PRNGKey(0), cfg, levels=(0,))
    d = cfg.n_segments + 6  # the visit memory follows the progress memory
    drive = (0.0, 0.6)  # half speed on a curve: positions stored near and behind
    real = _obs(cfg, bank, drive)
    assert np.any(real[d:] != 0) and np.any(real[d + 1:] != 0)
    with memory_ablation.memory_at_zero("visit"):
        held = _obs(cfg, bank, drive)
    np.testing.assert_array_equal(held[d:], 0.0)
    np.testing.assert_array_equal(held[:d], real[:d])
    np.testing.assert_array_equal(_obs(cfg, bank, drive), real)
