"""What a process's compiled programs hold, and letting it go.

Every program XLA:CPU compiles keeps its machine code in mapped memory regions for as long as a
cache holds the executable: jax's own caches, and the lru caches here that hold jitted builders
(envs/worlds.py, envs/maps.py, ctsac_jax/rollout.py, ...). Linux caps a process at
vm.max_map_count regions (65,530 by default); past it an mmap fails and XLA aborts or
segfaults while compiling or loading a program. One long process that compiles hundreds of
distinct programs (the test suite's workers) reaches it: a worker of the full suite held
54,000 regions and 8 GB after 10 minutes (2026-12-18), and the suite's crashes came later.
"""
from __future__ import annotations

import functools
import gc
import sys

import jax

# Our packages: their module-level lru caches hold jitted functions and so executables.
PACKAGES = ("envs", "ctsac_jax")


def mapped_regions() -> int | None:
    """The process's mapped memory regions (Linux), None where /proc is not there."""
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return None


def map_limit() -> int | None:
    try:
        with open("/proc/sys/vm/max_map_count") as f:
            return int(f.read())
    except (OSError, ValueError):
        return None


def release() -> None:
    """Drops every compiled program this process caches; the next call of each compiles again
    (or loads it from the persistent cache). Changes no result."""
    for name, mod in list(sys.modules.items()):
        if mod is None or name.split(".")[0] not in PACKAGES:
            continue
        for obj in list(vars(mod).values()):
            if isinstance(obj, functools._lru_cache_wrapper):
                obj.cache_clear()
    jax.clear_caches()
    gc.collect()
