"""What a process's compiled programs hold, and letting it go.

Every program XLA:CPU compiles keeps its machine code in mapped memory regions for as long as a
cache holds the executable: jax's own caches, and the lru caches here that hold jitted builders
(envs/worlds.py, envs/maps.py, ctsac_jax/rollout.py, ...). Linux caps a process at
vm.max_map_count regions (65,530 by default); past it an mmap fails and XLA aborts or
segfaults while compiling or loading a program. Reproduced here (2026-12-18,
scripts/map_limit_crash.py) with the limit lowered to 12,000: "LLVM compilation error: Cannot
allocate memory", then a segmentation fault. One long process that compiles hundreds of
distinct programs reaches it: a worker of the full test suite held 62,800 regions in a run
that passed (scripts/map_regions_plugin.py), and the suite's crashes
("Fatal Python error: Aborted", segmentation faults, in jax's compile and cache-load calls)
came late in its runs, in the tests that compile the most.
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
