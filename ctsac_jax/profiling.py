"""Device kernels of a compiled function, read from the JAX profiler's trace: how many a call
launches and how long each kind runs (GPU only; the CPU backend runs no kernels to count)."""

from __future__ import annotations

import collections
import glob
import os
import tempfile

import jax


def device_kernels(fn, args, n_calls: int = 10, top: int = 40):
    """fn(*args) n_calls times under the profiler (after one untraced call) -> kernels per
    call, device-busy microseconds per call and the `top` kernels by time; None without a GPU
    or where the trace holds no device plane."""
    if jax.default_backend() != "gpu":
        return None
    d = tempfile.mkdtemp(prefix="ctsac_trace_")
    jax.block_until_ready(fn(*args))
    with jax.profiler.trace(d):
        out = None
        for _ in range(n_calls):
            out = fn(*args)
        jax.block_until_ready(out)
    paths = glob.glob(os.path.join(d, "**", "*.xplane.pb"), recursive=True)
    if not paths:
        return None
    from jax.profiler import ProfileData

    by_name = collections.defaultdict(lambda: [0, 0.0])
    lines = set()
    for plane in ProfileData.from_file(paths[0]).planes:
        if not plane.name.startswith("/device:GPU"):
            continue
        for line in plane.lines:
            lines.add(line.name)
            low = line.name.lower()
            if "stream" not in low or "memcpy" in low:  # kernels live on the stream lines
                continue
            for ev in line.events:
                by_name[ev.name][0] += 1
                by_name[ev.name][1] += ev.duration_ns / 1e3
    if not by_name:
        return dict(kernels_per_call=None, lines=sorted(lines))
    ranked = sorted(by_name.items(), key=lambda kv: -kv[1][1])[:top]
    return dict(kernels_per_call=sum(v[0] for v in by_name.values()) / n_calls,
                busy_us_per_call=sum(v[1] for v in by_name.values()) / n_calls,
                lines=sorted(lines),
                top=[dict(name=k[:160], count_per_call=v[0] / n_calls,
                          us_per_call=v[1] / n_calls) for k, v in ranked])
