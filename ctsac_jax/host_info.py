"""Which machine and software a run's numbers came from (summary.json's `host`).

A run is bit-for-bit repeatable only on the same kind of host: on 2026-12-20 the CPU default
at 6f7521d and at a5ede56 gave identical metrics over 32 chunks on this project's machine, while
2026-12-18's run of 6f7521d, same seed, same bank, had differed from them from the first chunk
on (reward sums in the seventh digit) and reached stage 2 at 20,800 env steps against 27,200
(docs/LEVEL3.md section 16). The compiled program's floating point follows the CPU's
instruction set and XLA's version; a chaotic learner turns the last bit into another
trajectory. So a run records both, and `key` tells two runs that should match from two that
need not."""

from __future__ import annotations

import hashlib
import json
import os
import platform

# The instruction-set extensions XLA:CPU's code generation chooses between (vector width, fused
# multiply-add): a different set compiles to different rounding.
ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_bf16",
             "avx512_fp16", "amx_tile", "amx_bf16", "asimd", "sve")


def _cpu(cpuinfo: str) -> tuple[str, list[str]]:
    """(model name, the ISA_FLAGS present) from /proc/cpuinfo's text (Linux; "" elsewhere)."""
    model, flags = "", set()
    for line in cpuinfo.splitlines():
        k, _, v = line.partition(":")
        k = k.strip().lower()
        if k in ("model name", "cpu model", "hardware") and not model:
            model = v.strip()
        elif k in ("flags", "features") and not flags:
            flags = set(v.split())
    return model or platform.processor(), [f for f in ISA_FLAGS if f in flags]


def _read(path: str) -> str:
    try:
        with open(path) as f:
            return f.read()
    except OSError:
        return ""


def describe(cpuinfo: str | None = None) -> dict:
    """The host's record: CPU model and ISA extensions, core count, the accelerator, the
    library versions and XLA_FLAGS; `key` is a short hash of all of them."""
    import flax
    import jax
    import jaxlib
    import numpy
    import optax

    model, isa = _cpu(_read("/proc/cpuinfo") if cpuinfo is None else cpuinfo)
    rec = dict(cpu=model, cpu_isa=isa, cpu_count=os.cpu_count(), machine=platform.machine(),
               backend=jax.default_backend(), device=jax.devices()[0].device_kind,
               python=platform.python_version(), jax=jax.__version__,
               jaxlib=jaxlib.__version__, numpy=numpy.__version__, flax=flax.__version__,
               optax=optax.__version__, xla_flags=os.environ.get("XLA_FLAGS", ""))
    rec["key"] = key(rec)
    return rec


def key(rec: dict) -> str:
    """12 hex digits over every field but the key itself (the core count included: XLA:CPU may
    split a kernel's work, and so its sums, by the threads it has)."""
    body = {k: v for k, v in rec.items() if k != "key"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
