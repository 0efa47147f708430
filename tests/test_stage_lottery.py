"""scripts/stage_lottery.py's bar is the curriculum's own test (ctsac_jax.curriculum.passes),
and its simulated stages pass as the test allows."""
import os
import sys

import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))
import stage_lottery  # noqa: E402

from ctsac_jax import curriculum as cur_mod  # noqa: E402
from ctsac_jax.config import CurriculumConfig  # noqa: E402


def test_the_bar_is_the_curriculums_test():
    for window in (100, 200):
        cfg = CurriculumConfig(window=window)
        need = stage_lottery.needed(window, cfg.beta, cfg.false_pass, 64)
        for k in (1, 10, 40, 64):
            x = int(need[k - 1])
            assert bool(cur_mod.passes(jnp.float32(x), jnp.float32(window), cfg.beta, k, cfg))
            assert not bool(cur_mod.passes(jnp.float32(x - 1), jnp.float32(window), cfg.beta,
                                           k, cfg)), (window, k)
    assert list(stage_lottery.needed(100, 0.8, 0.01, 64)[[0, 9, 39, 63]]) == [91, 94, 96, 97]


def test_simulated_stages_pass_as_the_test_allows():
    sure = stage_lottery.episodes_to_pass(1.0, 100, 0.8, 0.01, 50, 10_000)
    assert np.all(sure == 100)  # every first window passes
    never = stage_lottery.episodes_to_pass(0.6, 100, 0.8, 0.01, 50, 10_000)
    assert np.all(np.isinf(never))
    mid = stage_lottery.episodes_to_pass(0.89, 100, 0.8, 0.01, 400, 20_000)
    assert 0.6 < np.mean(np.isfinite(mid)) < 1.0 and np.all(mid[np.isfinite(mid)] % 100 == 0)
