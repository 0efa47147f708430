"""Where one SAC update's time goes (issue 19): per-kernel device time from the JAX profiler,
kernels per update, and the update split into its parts, for a config at several batches.

    python scripts/profile_update.py --config ctsac_gpu --batches 1024 4096 --out DIR

Writes DIR/profile.json (rows below) and DIR/hlo_<config>_<batch>.txt (the optimised HLO);
--json PATH writes the rows there instead.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from ctsac_jax import config as config_mod  # noqa: E402
from ctsac_jax.profiling import device_kernels  # noqa: E402
from ctsac_jax.sac import SAC  # noqa: E402


def fake_batch(a, B, D=36, seed=0):
    rng = np.random.default_rng(seed)
    T = a.history
    return dict(obs=jnp.asarray(rng.uniform(0, 1, (B, T + 1, D)), jnp.float32),
                first=jnp.asarray(rng.uniform(size=(B, T + 1)) < 0.05),
                action=jnp.asarray(rng.uniform(-1, 1, (B, T, 2)), jnp.float32),
                reward=jnp.asarray(rng.normal(size=(B, T)), jnp.float32),
                term=jnp.zeros((B, T), bool), trunc=jnp.zeros((B, T), bool))


KERNEL_OPS = ("fusion", "custom-call", "convolution", "dot", "reduce", "scatter", "gather",
              "sort", "copy", "transpose", "all-reduce", "dynamic-update-slice", "rng",
              "reduce-window", "select-and-scatter", "cholesky", "triangular-solve", "while",
              "conditional", "broadcast", "concatenate", "pad", "slice", "dynamic-slice", "iota",
              "add", "multiply", "subtract", "divide", "exponential", "log", "compare", "select",
              "maximum", "minimum", "convert", "negate", "rsqrt", "sqrt", "tanh")


def hlo_kernels(text: str) -> dict:
    """Instructions that launch work, counted in the non-fused computations of optimised HLO
    (ENTRY and loop bodies): fusions, library calls (custom-call: cuBLAS, cuDNN), and unfused ops."""
    counts = collections.Counter()
    in_fused = False
    for line in text.splitlines():
        s = line.strip()
        if s.startswith(("%fused", "fused_computation", "%horizontally_fused", "%wrapped",
                         "wrapped_")) or re.match(r"^%?[\w.\-]*(fused|wrapped)[\w.\-]*\s.*\{$", s):
            in_fused = True
            continue
        if re.match(r"^(ENTRY\s|%?[\w.\-]+\s*\(.*\)\s*->.*\{$)", s) and "fused" not in s.split("(")[0] \
                and "wrapped" not in s.split("(")[0]:
            in_fused = False
            continue
        if in_fused or "=" not in s:
            continue
        m = re.match(r"^(ROOT\s+)?%?[\w.\-]+\s*=\s*[^ ]+(?:\s*\{[^}]*\})?\s+([\w\-]+)\(", s)
        if not m:
            m = re.search(r"=\s*\S.*?\s([a-z][\w\-]*)\(", s)
        if m:
            op = m.group(2) if m.lastindex == 2 else m.group(1)
            if op in ("parameter", "constant", "get-tuple-element", "tuple", "bitcast",
                      "after-all", "partition-id", "replica-id"):
                continue
            counts[op] += 1
    return dict(counts)


def timed(fn, args, reps=20):
    jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t)
    return 1000 * float(np.median(ts))


def parts(sac: SAC, st, batch, key):
    """The update's pieces as separate jitted functions (ms each)."""
    import optax
    a = sac.cfg
    T = a.history
    seg = jnp.zeros((batch["obs"].shape[0], T), jnp.int32)
    obs = batch["obs"][:, :T]
    fwd = jax.jit(lambda p, o: sac.actor_net.apply({"params": p}, o, seg))
    def actor_loss(p, o):
        return jnp.sum(sac.actor_net.apply({"params": p}, o, seg)[:, -1])
    actor_grad = jax.jit(jax.grad(actor_loss))
    loss_grad = jax.jit(jax.value_and_grad(sac._losses, argnums=(0, 1), has_aux=True))
    opt = jax.jit(lambda g, s, p: sac.actor_tx.update(g, s, p))
    copt = jax.jit(lambda g, s, p: sac.critic_tx.update(g, s, p))
    out = {}
    out["actor_forward"] = timed(fwd, (st.actor, obs))
    out["actor_fwd_bwd"] = timed(actor_grad, (st.actor, obs))
    out["all_losses_fwd_bwd"] = timed(loss_grad, (st.actor, st.critic, st, batch, key, 1.0))
    g = jax.tree.map(jnp.ones_like, st.actor)
    out["actor_adamw"] = timed(opt, (g, st.actor_opt, st.actor))
    gc = jax.tree.map(jnp.ones_like, st.critic)
    out["critic_adamw"] = timed(copt, (gc, st.critic_opt, st.critic))
    out["actor_leaves"] = len(jax.tree.leaves(st.actor))
    out["critic_leaves"] = len(jax.tree.leaves(st.critic))
    return out


def attention_micro(batches, T=10, H=8, dh=16):
    """Attention alone (fwd+bwd of sum(out)), three ways, at the actor's shapes (ms)."""
    rows = []
    for B in batches:
        ks = jax.random.split(jax.random.PRNGKey(B), 3)
        q, k, v = (jax.random.normal(kk, (B, T, H, dh)) for kk in ks)
        vis = jnp.tril(jnp.ones((T, T), bool))[None].repeat(B, 0)

        def einsum_att(q, k, v):
            lg = jnp.einsum("bthd,bkhd->bhtk", q, k) / 4.0
            lg = jnp.where(vis[:, None], lg, -1e30)
            w = jax.nn.softmax(lg, -1)
            return jnp.sum(jnp.einsum("bhtk,bkhd->bthd", w, v))

        def bcast_att(q, k, v):
            lg = jnp.sum(q[:, :, None] * k[:, None], -1) / 4.0  # (B, t, k, H)
            lg = jnp.where(vis[..., None], lg, -1e30)
            w = jax.nn.softmax(lg, 2)
            return jnp.sum(jnp.sum(w[..., None] * v[:, None], 2))

        row = dict(batch=B)
        for name, f in (("einsum", einsum_att), ("broadcast", bcast_att)):
            g = jax.jit(jax.grad(f, argnums=(0, 1, 2)))
            row[name + "_ms"] = timed(g, (q, k, v))
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="ctsac_gpu")
    ap.add_argument("--batches", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--set", nargs="*", default=[])
    ap.add_argument("--out", default=".out/profile")
    ap.add_argument("--scan", type=int, default=20, help="updates in one scanned program")
    ap.add_argument("--no-parts", action="store_true")
    ap.add_argument("--attn-micro", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    cfg = config_mod.validate(config_mod.apply_overrides(config_mod.load(args.config), args.set))
    rows = []
    if args.attn_micro:
        rows.append(dict(attention_micro=attention_micro(args.batches)))
    for B in args.batches:
        import dataclasses
        a = dataclasses.replace(cfg.agent, batch_size=B)
        sac = SAC(a, cfg.env.obs_size)
        st = sac.init(jax.random.PRNGKey(0))
        batch = fake_batch(a, B, cfg.env.obs_size)
        key = jax.random.PRNGKey(1)
        upd = jax.jit(sac.update)
        t = time.perf_counter()
        comp = upd.lower(st, batch, key, 1.0).compile()
        compile_s = time.perf_counter() - t
        text = comp.as_text()
        with open(os.path.join(args.out, f"hlo_{args.config}_{B}.txt"), "w") as f:
            f.write(text)

        def scanned(st, batch, key):
            def body(s, k):
                s, aux = sac.update(s, batch, k, 1.0)
                return s, aux["loss_q"]
            return jax.lax.scan(body, st, jax.random.split(key, args.scan))
        sc = jax.jit(scanned)
        t = time.perf_counter()
        scc = sc.lower(st, batch, key).compile()
        scan_compile_s = time.perf_counter() - t
        ms_scan = timed(scc, (st, batch, key), reps=5) / args.scan
        ms_single = timed(comp, (st, batch, key, 1.0))
        row = dict(config=args.config, batch=B, device=f"{jax.default_backend()}:"
                   f"{jax.devices()[0].device_kind}", jax=jax.__version__,
                   compile_s=compile_s, scan_compile_s=scan_compile_s,
                   ms_per_update_scanned=ms_scan, ms_per_update_dispatched=ms_single,
                   hlo_kernels=hlo_kernels(text), hlo_kernels_total=sum(hlo_kernels(text).values()),
                   state_leaves=len(jax.tree.leaves(st)), xla_flags=os.environ.get("XLA_FLAGS", ""))
        if jax.default_backend() == "gpu":
            row["profile_single"] = device_kernels(comp, (st, batch, key, 1.0), 10)
            row["profile_scanned"] = device_kernels(scc, (st, batch, key), 2)
        if not args.no_parts:
            row["parts_ms"] = parts(sac, st, batch, key)
        rows.append(row)
        brief = {k: v for k, v in row.items() if k not in ("hlo_kernels", "profile_single",
                                                           "profile_scanned")}
        print(json.dumps(brief), flush=True)
        for p in ("profile_single", "profile_scanned"):
            if row.get(p):
                pr = row[p]
                print(f"{p}: {pr['kernels_per_call']:.0f} kernels/call, busy "
                      f"{pr['busy_us_per_call']:.0f} us/call", flush=True)
                for t_ in pr["top"][:12]:
                    print(f"   {t_['us_per_call']:9.1f} us  x{t_['count_per_call']:6.1f}  {t_['name'][:90]}")
        with open(args.json or os.path.join(args.out, "profile.json"), "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
