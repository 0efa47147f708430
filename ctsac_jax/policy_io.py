"""Finding and loading a trained policy: a run folder, its checkpoints/ folder, or one step."""

from __future__ import annotations

import json
import os

import jax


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


def load(path: str):
    """(config, agent, actor params, step) of a trained run."""
    from ctsac_jax import config as config_mod
    from ctsac_jax.checkpoint import Checkpointer
    from ctsac_jax.trainer import make_agent

    run_dir, step = locate(path)
    try:
        cfg = config_mod.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyLoadError(f"{path}: config.json is not a ctsac-jax config ({e})") from None
    agent = make_agent(cfg, cfg.env.obs_size)
    like = dict(actor=agent.policy_params(jax.eval_shape(agent.init, jax.random.PRNGKey(0))))
    ck = Checkpointer(run_dir)
    try:
        pol, step = ck.restore_policy(like, step)
    except FileNotFoundError as e:
        raise PolicyLoadError(f"{path}: {e}") from None
    except Exception as e:  # orbax raises various errors for a foreign or damaged checkpoint
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise PolicyLoadError(f"{path}: checkpoint does not hold this run's policy ({msg[:200]})"
                              ) from None
    finally:
        ck.close()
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
