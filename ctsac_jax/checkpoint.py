"""orbax checkpoints of the whole TrainState (networks, optimisers, curriculum, replay, key),
with a JSON sidecar of host-side progress (elapsed time, stage times) so resuming is exact."""

from __future__ import annotations

import json
import os

import jax
import orbax.checkpoint as ocp


class Checkpointer:
    def __init__(self, run_dir: str, max_to_keep: int = 2):
        self.dir = os.path.join(os.path.abspath(run_dir), "checkpoints")
        self.mngr = ocp.CheckpointManager(self.dir, options=ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True))

    def save(self, step: int, state, progress: dict, policy=None):
        """Saves the state and, as a separate small item, the policy parameters (what
        evaluation and export read without building the trainer). state None: the policy
        alone (a folder to evaluate or export, not to resume)."""
        items = {} if state is None else dict(state=ocp.args.StandardSave(state))
        if policy is not None:
            items["policy"] = ocp.args.StandardSave(policy)
        self.mngr.save(step, args=ocp.args.Composite(**items))
        self.mngr.wait_until_finished()
        with open(os.path.join(self.dir, f"progress_{step}.json"), "w") as f:
            json.dump(progress, f)

    def latest(self):
        return self.mngr.latest_step()

    def restore(self, like, step: int | None = None):
        step = self.latest() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.dir}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        state = self.mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract)))["state"]
        path = os.path.join(self.dir, f"progress_{step}.json")
        progress = json.load(open(path)) if os.path.isfile(path) else {}
        return state, progress, step

    def restore_policy(self, like, step: int | None = None):
        step = self.latest() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.dir}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        return self.mngr.restore(step, args=ocp.args.Composite(
            policy=ocp.args.StandardRestore(abstract)))["policy"], step

    def close(self):
        self.mngr.close()
