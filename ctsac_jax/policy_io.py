"""Finding and loading a trained policy: a run folder, its checkpoints/ folder, or one step."""

from __future__ import annotations

import json
import os
import re

import jax

# orbax (0.11-0.12) refuses a target whose shapes differ from the stored ones once the target
# carries a sharding; its reason gives both shapes.
_SHAPES = re.compile(r"Requested shape: (\([^)]*\)) is not compatible with the stored shape: "
                     r"(\([^)]*\))")


class PolicyLoadError(ValueError):
    """The path is not a ctsac-jax checkpoint; the message says why in one line."""


def locate(path: str):
    """(run_dir, step or None) for RUN_DIR, RUN_DIR/checkpoints or RUN_DIR/checkpoints/STEP."""
    p = os.path.abspath(path)
    if not os.path.exists(p):
        raise PolicyLoadError(f"{path}: no such file or folder")
    step = None
    if os.path.basename(p).isdigit() and os.path.basename(os.path.dirname(p)) == "checkpoints":
        step, p = int(os.path.basename(p)), os.path.dirname(os.path.dirname(p))
    elif os.path.basename(p) == "checkpoints":
        p = os.path.dirname(p)
    if not os.path.isfile(os.path.join(p, "config.json")):
        raise PolicyLoadError(f"{path}: not a ctsac-jax run folder (no config.json)")
    if not os.path.isdir(os.path.join(p, "checkpoints")):
        raise PolicyLoadError(f"{path}: the run has no checkpoints/ folder")
    return p, step


def _net_size(agent_cfg) -> str:
    """The size fields of the actor a config describes, for messages."""
    a = agent_cfg
    if a.algo == "td3":
        return f"agent.algo=td3, agent.td3_hidden={tuple(a.td3_hidden)}"
    if a.network == "mlp":
        return f"agent.network=mlp, agent.mlp_hidden={tuple(a.mlp_hidden)}"
    return (f"agent.embed={a.embed}, heads={a.heads}, enc_layers={a.enc_layers}, "
            f"dec_layers={a.dec_layers}, ff_mult={a.ff_mult}")


def size_mismatch(want: dict, got: dict, agent_cfg) -> str | None:
    """None when the actor parameter shapes `got` (flat path -> shape) are those the config
    needs (`want`); else one line naming the first parameter that differs."""
    for k in sorted(set(want) | set(got)):
        w, g = want.get(k), got.get(k)
        if w == g:
            continue
        name = "/".join(k)
        if g is None:
            what = f"actor parameter {name} is missing from the checkpoint"
        elif w is None:
            what = f"the checkpoint holds actor parameter {name}, which the run's config lacks"
        else:
            what = f"actor parameter {name} has shape {g}; the run's config needs {w}"
        return (f"{what}: the checkpoint holds a network of another size than config.json "
                f"describes ({_net_size(agent_cfg)})")
    return None


def _shapes(tree) -> dict:
    import numpy as np
    from flax.traverse_util import flatten_dict

    return {k: tuple(np.shape(v) if not hasattr(v, "shape") else v.shape)
            for k, v in flatten_dict(dict(tree)).items()}


def _stored_shapes(ck, step):
    """Flat shapes of the actor stored at `step` (latest if None), from orbax's metadata
    without reading the arrays; None where the metadata cannot be read (the restore then
    reports the damage)."""
    import orbax.checkpoint as ocp
    from etils import epath

    try:
        step = ck.latest() if step is None else step
        if step is None:
            return None
        # The item's handler reads its metadata without the warnings a second manager or a
        # StandardCheckpointer prints about step metadata.
        handler = ocp.StandardCheckpointHandler()
        try:
            tree = handler.metadata(epath.Path(ck.dir) / str(step) / "policy")
        finally:
            handler.close()
        tree = getattr(tree, "tree", tree)
        return _shapes(dict(tree)["actor"])
    except Exception:  # noqa: BLE001 - a damaged or foreign checkpoint: restore() says why
        return None


def load(path: str):
    """(config, agent, actor params, step) of a trained run, the actor on this host's first
    device (whatever devices wrote it). The checkpoint's actor must have the shapes the run's
    config.json implies: checked from the stored metadata before the restore, from orbax's
    refusal of other shapes, and on the restored arrays."""
    from ctsac_jax import config as config_mod
    from ctsac_jax.checkpoint import CheckpointError, Checkpointer, one_device
    from ctsac_jax.trainer import make_agent

    run_dir, step = locate(path)
    try:
        cfg = config_mod.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyLoadError(f"{path}: config.json is not a ctsac-jax config ({e})") from None
    agent = make_agent(cfg, cfg.env.obs_size)
    like = dict(actor=agent.policy_params(jax.eval_shape(agent.init, jax.random.PRNGKey(0))))
    want = _shapes(like["actor"])
    ck = Checkpointer(run_dir)
    try:
        stored = _stored_shapes(ck, step)
        msg = stored is not None and size_mismatch(want, stored, cfg.agent)
        if msg:
            raise PolicyLoadError(f"{path}: {msg}")
        # On this host's first device whatever devices wrote it (a GPU's, a mesh's).
        pol, step = ck.restore_policy(like, step, sharding=one_device())
    except PolicyLoadError:
        raise
    except CheckpointError as e:
        m = _SHAPES.search(e.reason)  # where the metadata did not give the shapes beforehand
        if m:
            raise PolicyLoadError(
                f"{path}: an actor parameter has shape {m[2]}; the run's config needs {m[1]}: "
                f"the checkpoint holds a network of another size than config.json describes "
                f"({_net_size(cfg.agent)})") from None
        raise PolicyLoadError(f"{path}: {e}") from None
    except FileNotFoundError as e:
        raise PolicyLoadError(f"{path}: {e}") from None
    except Exception as e:  # orbax raises various errors for a foreign or damaged checkpoint
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise PolicyLoadError(f"{path}: checkpoint does not hold this run's policy ({msg[:200]})"
                              ) from None
    finally:
        ck.close()
    msg = size_mismatch(want, _shapes(pol["actor"]), cfg.agent)
    if msg:
        raise PolicyLoadError(f"{path}: {msg}")
    return cfg, agent, pol["actor"], step


def save(dst: str, cfg, actor, step: int) -> str:
    """Writes a policy folder: config.json and checkpoints/STEP holding the actor alone (no
    training state: a few MB). evaluate and ctsac-export accept it like a run folder."""
    from ctsac_jax import config as config_mod
    from ctsac_jax.checkpoint import Checkpointer

    os.makedirs(dst, exist_ok=True)
    with open(os.path.join(dst, "config.json"), "w") as f:
        json.dump(config_mod.to_dict(cfg), f, indent=1)
    ck = Checkpointer(dst)
    ck.save(int(step), None, {}, policy=dict(actor=actor))
    ck.close()
    return dst


def main(argv=None):
    """`python -m ctsac_jax.policy_io RUN_DIR DST`: copies a run's trained policy (its latest
    checkpoint, or RUN_DIR/checkpoints/STEP) to DST without the training state."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m ctsac_jax.policy_io", description=main.__doc__)
    ap.add_argument("run"), ap.add_argument("dst")
    a = ap.parse_args(argv)
    try:
        cfg, _, actor, step = load(a.run)
    except PolicyLoadError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"policy of {a.run} (step {step}) -> {save(a.dst, cfg, actor, step)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
