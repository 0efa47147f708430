"""XLA's persistent compilation cache for the commands (train, sweep, evaluate): a program
compiled once on this machine (the world generators, the training chunk, the initial state, the
evaluation rollout) is loaded from disk by the next start instead of compiled again. It changes
no result: an entry is keyed by the program, the jax and XLA versions, the backend and the
compile options, and holds the very executable the compile would give.

Where it lives, first found wins:

- CTSAC_XLA_CACHE=DIR: that folder; CTSAC_XLA_CACHE=off (or 0, none, false, no, or empty): no
  persistent cache;
- JAX_COMPILATION_CACHE_DIR (jax's own setting, as the tests set it): that folder;
- otherwise $XDG_CACHE_HOME/ctsac_jax/xla, by default ~/.cache/ctsac_jax/xla.

A folder that cannot be created or written is a warning, and the command compiles as it would
without the cache. Every compiled program is stored, however short its compile (jax's default
keeps those of 1 s and more; the world bank's small programs then cost some 2.5 s a start on
2 CPU cores): JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=S sets another threshold. A start of
the CPU default writes some 30 files, about 4 MB; the folder is pruned only beyond
MAX_BYTES (JAX_COMPILATION_CACHE_MAX_SIZE=BYTES sets another bound, -1 none).

Processes that share the folder (two commands at once, the tests' subprocesses) take jax's file lock
around every read and write, and the folder is pruned beyond MAX_BYTES: jax does both only
where the cache has a size bound, so enable() sets one (where the filelock package is there,
as torch brings it). With a bound, jax reads every entry's access-time file before each write,
and a folder written without one (by an earlier version, or with the bound -1) has none: every
write then fails with a warning, so enable() first gives such entries one (adopt).

Test-suite workers that crashed inside XLA:CPU while loading a program from this cache (and
once, with the cache off, while compiling one) had run out of memory mappings, not read a bad
entry: ctsac_jax/compiled_memory.py. (jax's entries are compressed, and a cut one fails to
decompress and is compiled again.)"""

from __future__ import annotations

import os
import tempfile
import warnings

ENV = "CTSAC_XLA_CACHE"
OFF = ("", "0", "off", "none", "false", "no")
MAX_BYTES = 8 * 2 ** 30


def lock_entries():
    """Gives the cache a size bound (MAX_BYTES unless JAX_COMPILATION_CACHE_MAX_SIZE is set),
    which makes jax lock the folder around each entry's read and write; False where the
    filelock package is missing (jax would refuse the bound)."""
    import jax

    try:
        import filelock  # noqa: F401
    except ImportError:
        return False
    if "JAX_COMPILATION_CACHE_MAX_SIZE" not in os.environ:
        jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    return True


def adopt(path: str) -> int:
    """Gives each entry in `path` without an access-time file one (its modification time, in
    jax's format: nanoseconds, 8 bytes little-endian); returns how many it gave. Two processes
    doing this at once write the same bytes."""
    n = 0
    try:
        names = set(os.listdir(path))
    except OSError:
        return 0
    for name in names:
        if not name.endswith("-cache"):
            continue
        atime = name[: -len("-cache")] + "-atime"
        if atime in names:
            continue
        try:
            ns = os.stat(os.path.join(path, name)).st_mtime_ns
            with open(os.path.join(path, atime), "wb") as f:
                f.write(int(ns).to_bytes(8, "little"))
            n += 1
        except OSError:  # removed meanwhile, or read-only: jax's own warning says the rest
            pass
    return n


def default_dir() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "ctsac_jax", "xla")


def choose() -> str | None:
    """The cache folder the settings above name, or None for no cache."""
    value = os.environ.get(ENV)
    if value is not None:
        return None if value.strip().lower() in OFF else os.path.expanduser(value)
    import jax

    return jax.config.jax_compilation_cache_dir or default_dir()


def _writable(path: str) -> str | None:
    """None if `path` is (or can be made) a folder this process writes in, else why not."""
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            pass
    except OSError as e:
        return e.strerror or type(e).__name__
    return None


def enable() -> str | None:
    """Turns the persistent cache on (before the first compile); returns its folder, or None
    where it is off or cannot be written (then with a warning)."""
    import jax

    path = choose()
    if path is None:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    why = _writable(path)
    if why is not None:
        warnings.warn(f"XLA compilation cache: cannot write in {path} ({why}); compiling "
                      f"without it (set {ENV}=DIR elsewhere, or {ENV}=off)", stacklevel=2)
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_enable_compilation_cache", True)
    if lock_entries() and jax.config.jax_compilation_cache_max_size != -1:
        adopt(path)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path
