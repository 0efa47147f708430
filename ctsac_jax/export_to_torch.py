"""Export a trained policy to PyTorch: `ctsac-export RUN_DIR_OR_CHECKPOINT --out policy.pt`.

Writes
  policy.pt   state_dict + a config of plain values (architecture, sizes, log-std limits, the
              environment's observation constants, history T); read it with
              ctsac_jax.torch_policy.load_policy (torch.load(weights_only=True), no JAX)
  policy.ts   TorchScript of the same module with the LiDAR preprocessing and the history, for
              libtorch (C++/ROS): methods reset(), state(...), step(...) (default: OUT with the
              suffix .ts; --no-torchscript skips it)
  --onnx F    optionally, the actor alone as ONNX (batch 1, inputs obs_seq (1, T, D) and seg
              (1, T)), where the onnx package is installed
Before writing, the torch module is checked against the JAX actor on random histories.
Errors are one line, `error: ...`, exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from types import SimpleNamespace

import numpy as np

from ctsac_jax import torch_policy as tp
from ctsac_jax.policy_io import PolicyLoadError

PARITY_TOL = 1e-4  # float32 round-off of the paper-size net is ~1e-6; a mapping error is O(1)


class ExportError(ValueError):
    """The checkpoint cannot be exported (unknown architecture, parameters of another shape,
    failed parity check); the message names the problem in one line."""


def architecture(agent_cfg) -> str:
    """'transformer' (CTSAC, TSAC, C-TSAC), 'mlp' (CSAC) or 'td3'."""
    algo, net = getattr(agent_cfg, "algo", None), getattr(agent_cfg, "network", None)
    if algo == "td3":
        return "td3"  # td3.py always builds an MLP actor
    if algo == "sac" and net in ("transformer", "mlp"):
        return net
    raise ExportError(f"unknown architecture agent.algo={algo!r}, agent.network={net!r}: the "
                      f"exporter knows sac + transformer, sac + mlp and td3")


def policy_config(agent_cfg, env_cfg, source: dict | None = None) -> dict:
    """The plain-valued config stored in policy.pt; torch_policy.ScanPolicy rebuilds from it."""
    arch = architecture(agent_cfg)
    a, e = agent_cfg, env_cfg
    if getattr(e, "obs_visit_memory", False):
        raise ExportError("env.obs_visit_memory is not exported: the module would need the "
                          "robot's odometry pose each period (trained with it, the policy "
                          "runs in the simulator and ctsac_jax.evaluate only)")
    cfg = dict(arch=arch, obs_dim=int(e.obs_size), act_dim=2, history=int(a.history),
               log_std_min=float(a.log_std_min), log_std_max=float(a.log_std_max),
               n_segments=int(e.n_segments), segmentation=str(e.segmentation),
               max_range=float(e.max_range), v_max=float(e.v_max), w_max=float(e.w_max),
               goal_dist_scale=float(e.goal_dist_scale),
               goal_dist_clip=float(e.goal_dist_clip), n_beams=int(e.n_beams),
               lidar_features=str(e.lidar_features), obs_last_action=bool(e.obs_last_action),
               obs_progress_memory=bool(e.obs_progress_memory),
               progress_memory_steps=int(e.progress_memory_steps),
               trained_dtype=str(a.compute_dtype), source=dict(source or {}))
    if arch == "transformer":
        cfg.update(embed=int(a.embed), heads=int(a.heads), enc_layers=int(a.enc_layers),
                   dec_layers=int(a.dec_layers), ff_mult=int(a.ff_mult))
    else:
        cfg["hidden"] = [int(n) for n in (a.td3_hidden if arch == "td3" else a.mlp_hidden)]
    return cfg


# ---- Flax parameters -> torch state_dict ------------------------------------------------------
_RENAME = {"self_att": "self", "cross_att": "cross"}


def flax_path(torch_name: str) -> tuple:
    """'enc.0.self_att.qkv' -> ('enc0', 'self', 'qkv'); 'net.fc.1' -> ('fc1',): the torch
    modules mirror networks.py, with lists where Flax numbers its names."""
    parts, out, i = torch_name.split("."), [], 0
    while i < len(parts):
        p = parts[i]
        if p in ("enc", "dec", "fc") and i + 1 < len(parts) and parts[i + 1].isdigit():
            out.append(p + parts[i + 1])
            i += 2
            continue
        if p != "net":  # the MLP's wrapper level, absent in Flax
            out.append(_RENAME.get(p, p))
        i += 1
    return tuple(out)


def actor_state_dict(actor, params) -> dict:
    """Maps Flax actor params onto `actor`'s Linear and LayerNorm modules.

    Flax Dense / DenseGeneral kernels are (in..., out...): qkv (E, 3, H, dh), q (E, H, dh),
    kv (E, 2, H, dh), out (H, dh, E). Flattened in C order they are the (in, out) matrix whose
    rows and columns follow the torch module's reshape order, and torch wants its transpose.
    """
    import torch
    from flax.traverse_util import flatten_dict
    from torch import nn

    flat = {k: np.asarray(v, np.float32) for k, v in flatten_dict(dict(params)).items()}
    used, sd = set(), {}
    for name, mod in actor.named_modules():
        if isinstance(mod, nn.Linear):
            pairs = (("kernel", "weight"), ("bias", "bias"))
        elif isinstance(mod, nn.LayerNorm):
            pairs = (("scale", "weight"), ("bias", "bias"))
        else:
            continue
        for fk, tk in pairs:
            key = flax_path(name) + (fk,)
            want = tuple(getattr(mod, tk).shape)
            if key not in flat:
                raise ExportError(f"the actor parameters lack {'/'.join(key)}: not an actor of "
                                  f"this architecture and size")
            x = flat[key]
            if x.size != int(np.prod(want)):
                need = (mod.in_features, mod.out_features) if fk == "kernel" else want
                raise ExportError(f"actor parameter {'/'.join(key)} has shape {x.shape}; the "
                                  f"run's config needs {need} (a checkpoint of another size?)")
            if fk == "kernel":
                x = x.reshape(mod.in_features, mod.out_features).T
            x = x.reshape(want)
            sd[f"{name}.{tk}"] = torch.from_numpy(np.array(x, np.float32, order="C"))  # a copy
            used.add(key)
    extra = sorted("/".join(k) for k in set(flat) - used)
    if extra:
        raise ExportError(f"the actor parameters hold {len(extra)} entries the torch module does "
                          f"not have (first: {extra[0]})")
    return sd


def build_torch_policy_from_jax(agent_cfg, actor_params, env_cfg=None,
                                source: dict | None = None) -> tp.NavPolicy:
    """A NavPolicy with the JAX actor's weights (env_cfg: the run's EnvConfig, default one)."""
    if env_cfg is None:
        from envs.config import EnvConfig

        env_cfg = EnvConfig()
    cfg = policy_config(agent_cfg, env_cfg, source)
    module = tp.ScanPolicy(cfg)
    module.actor.load_state_dict(actor_state_dict(module.actor, actor_params))
    return tp.NavPolicy(module, cfg)


# ---- checks and files -----------------------------------------------------------------------
def jax_actor_out(agent, actor_params, obs, first, valid):
    """(mu, log_std) per step from the JAX agent (TD3: pre-tanh output, log_std -inf)."""
    import jax.numpy as jnp

    from ctsac_jax.networks import segment_ids

    if architecture(agent.cfg) == "td3":
        mu = agent.actor_net.apply({"params": actor_params}, jnp.asarray(obs))
        return np.asarray(mu), np.full(mu.shape, -np.inf, np.float32)
    mu, log_std = agent.policy_out(actor_params, jnp.asarray(obs),
                                   segment_ids(jnp.asarray(first), jnp.asarray(valid)))
    return np.asarray(mu), np.asarray(log_std)


def check_parity(agent, actor_params, policy: tp.NavPolicy, batch: int = 8, seed: int = 0):
    """Max |difference| of actions tanh(mu) and log-std, torch vs JAX, on random histories."""
    rng = np.random.default_rng(seed)
    T, D = policy.history, policy.config["obs_dim"]
    obs = rng.uniform(-1, 1, (batch, T, D)).astype(np.float32)
    first = rng.uniform(size=(batch, T)) < 0.2
    valid = np.arange(T)[None] >= rng.integers(0, T, (batch, 1))
    first |= valid & ~np.roll(valid, 1, axis=1)  # an episode starts at the first valid step
    mu_j, ls_j = jax_actor_out(agent, actor_params, obs, first, valid)
    mu_t, ls_t = policy.actor_out(obs, first, valid)
    d_act = float(np.abs(np.tanh(mu_j) - np.tanh(mu_t)).max())
    d_ls = 0.0 if policy.config["arch"] == "td3" else float(np.abs(ls_j - ls_t).max())
    return dict(action=d_act, log_std=d_ls)


def export_onnx(policy: tp.NavPolicy, path: str) -> str:
    """The actor alone (batch 1) as ONNX; returns a message (skipped when onnx is absent)."""
    import importlib.util

    import torch

    missing = [m for m in ("onnx", "onnxscript") if importlib.util.find_spec(m) is None]
    if missing:  # torch.onnx's exporter writes through both packages
        return (f"ONNX skipped: {' and '.join(missing)} not installed (pip install "
                f"{' '.join(missing)})")

    obs, seg = policy.module.window()
    try:
        torch.onnx.export(policy.module, (obs, torch.zeros_like(seg)), path,
                          input_names=["obs_seq", "seg"], output_names=["mu", "log_std"])
    except Exception as e:  # exporter errors are long; keep the first line
        raise ExportError(f"ONNX export failed: {tp.first_line(e)}") from None
    return f"wrote {path}"


def check_shapes(agent, actor_params):
    """The restored parameters have the shapes the run's config implies (orbax restores what
    is stored, whatever the target shapes say)."""
    import jax
    from flax.traverse_util import flatten_dict

    like = agent.policy_params(jax.eval_shape(agent.init, jax.random.PRNGKey(0)))
    want = {k: tuple(v.shape) for k, v in flatten_dict(dict(like)).items()}
    got = {k: tuple(np.shape(v)) for k, v in flatten_dict(dict(actor_params)).items()}
    for k in sorted(set(want) | set(got)):
        if want.get(k) != got.get(k):
            raise ExportError(f"actor parameter {'/'.join(k)} has shape {got.get(k)}; the run's "
                              f"config needs {want.get(k)} (a checkpoint of another size?)")


def _precheck_architecture(path: str):
    """Names an unknown architecture before the restore fails on it less clearly."""
    from ctsac_jax.policy_io import locate

    run_dir, _ = locate(path)
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            agent = json.load(f).get("agent", {})
        ns = SimpleNamespace(algo=agent.get("algo", "sac"), network=agent.get("network",
                                                                             "transformer"))
    except (OSError, ValueError, AttributeError):
        return  # policy_io.load reports a broken config.json
    architecture(ns)


def export(path: str, out: str | None = None, torchscript: str | bool | None = None,
           onnx: str | None = None, say=print) -> dict:
    """Exports the run / checkpoint at `path`; returns the written paths and parity figures.
    torchscript: a path, None (OUT with suffix .ts) or False (none)."""
    from ctsac_jax import policy_io

    _precheck_architecture(path)
    cfg, agent, params, step = policy_io.load(path)
    run_dir, _ = policy_io.locate(path)
    source = dict(run_dir=run_dir, step=int(step), name=str(cfg.name), algo=str(cfg.agent.algo),
                  network=str(cfg.agent.network))
    check_shapes(agent, params)
    policy = build_torch_policy_from_jax(cfg.agent, params, cfg.env, source)
    parity = check_parity(agent, params, policy)
    if max(parity.values()) > PARITY_TOL:
        raise ExportError(f"parity check failed: torch and JAX actions differ by up to "
                          f"{parity['action']:.3g}, log-std by {parity['log_std']:.3g}")
    say(f"checkpoint {step} of {run_dir}: {policy.config['arch']} actor; parity with JAX: "
        f"max |d action| {parity['action']:.2g}, max |d log_std| {parity['log_std']:.2g}")
    out = out or os.path.join(run_dir, "policy.pt")
    written = {}
    try:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        policy.save(out)
        written["pt"] = out
        if torchscript is not False:
            ts = torchscript or os.path.splitext(out)[0] + ".ts"
            try:
                policy.save_torchscript(ts)
            except RuntimeError as e:  # a TorchScript compiler error (multi-line)
                raise ExportError(f"TorchScript export failed: {tp.first_line(e)}") from None
            written["torchscript"] = ts
    except OSError as e:
        raise ExportError(f"cannot write {e.filename or out}: {e.strerror or e}") from None
    for p in written.values():
        say(f"wrote {p}")
    if onnx:
        msg = export_onnx(policy, onnx)
        if msg.startswith("wrote"):
            written["onnx"] = onnx
        say(msg)
    return dict(written=written, step=int(step), parity=parity, config=policy.config)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ctsac-export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("path", help="run folder, its checkpoints/ folder, or checkpoints/STEP")
    ap.add_argument("--out", default=None, help="policy file (default: RUN_DIR/policy.pt)")
    ap.add_argument("--torchscript", default=None, help="TorchScript file (default: OUT.ts)")
    ap.add_argument("--no-torchscript", action="store_true", help="write no TorchScript file")
    ap.add_argument("--onnx", default=None, help="also write the actor as ONNX here")
    a = ap.parse_args(argv)
    try:
        export(a.path, a.out, False if a.no_torchscript else a.torchscript, a.onnx)
    except (PolicyLoadError, ExportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
