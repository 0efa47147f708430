"""Compiled programs hold mapped memory until released (ctsac_jax/compiled_memory.py)."""
import functools
import sys
import types

import jax
import jax.numpy as jnp
import pytest

from ctsac_jax import compiled_memory

pytestmark = pytest.mark.skipif(compiled_memory.mapped_regions() is None,
                                reason="no /proc/self/maps")


def _program(i):
    def f(x):
        for k in range(40):
            x = jnp.tanh(x @ x.T * (i + k)) + jnp.sort(x, axis=0)
        return x
    return jax.jit(f)


def test_release_frees_the_regions_of_programs_held_by_jax_and_by_our_lru_caches():
    # A module of ours whose lru cache holds jitted builders, as envs/worlds.py's does.
    mod = types.ModuleType("ctsac_jax._compiled_memory_probe")
    mod.build = functools.lru_cache(maxsize=None)(_program)
    sys.modules[mod.__name__] = mod
    try:
        compiled_memory.release()
        before = compiled_memory.mapped_regions()
        held = [_program(100 + i) for i in range(15)]  # alive: only jax's caches hold the code
        for i in range(15):
            mod.build(i)(jnp.ones((8, 8))).block_until_ready()
            held[i](jnp.ones((8, 8))).block_until_ready()
        grown = compiled_memory.mapped_regions()
        assert grown > before + 1000, (before, grown)
        compiled_memory.release()
        assert mod.build.cache_info().currsize == 0
        assert compiled_memory.mapped_regions() < before + 300, (before, grown)
        # Still callable: it compiles again.
        assert held[0](jnp.ones((8, 8))).shape == (8, 8)
    finally:
        del sys.modules[mod.__name__]


def test_the_limit_is_read_where_linux_has_one():
    assert compiled_memory.map_limit() is None or compiled_memory.map_limit() > 1000
