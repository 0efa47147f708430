"""orbax checkpoints of the whole TrainState (networks, optimisers, curriculum, replay, key),
with the host-side progress (chunks, elapsed time, stage times) as a JSON item of the same
checkpoint, so resuming is exact.

orbax writes a step into a temporary folder and renames it when every item is written, so a
process killed mid-save leaves only a temporary folder, which `latest()` does not list. The
progress is an item of that same atomic step: a step is either complete or invisible."""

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
        """Saves the state with its progress and, as a separate small item, the policy
        parameters (what evaluation and export read without building the trainer). state
        None: the policy alone (a folder to evaluate or export, not to resume)."""
        items = {}
        if state is not None:
            items.update(state=ocp.args.StandardSave(state),
                         progress=ocp.args.JsonSave(progress))
        if policy is not None:
            items["policy"] = ocp.args.StandardSave(policy)
        self.mngr.save(step, args=ocp.args.Composite(**items))
        self.mngr.wait_until_finished()

    def latest(self):
        return self.mngr.latest_step()

    def _progress(self, step: int):
        """The step's progress, or None where the step cannot be resumed from. Checkpoints
        written before the progress became an item kept it in progress_{step}.json, saved
        after the step, so a step may lack it."""
        if os.path.isdir(os.path.join(self.dir, str(step), "progress")):
            return self.mngr.restore(step, args=ocp.args.Composite(
                progress=ocp.args.JsonRestore()))["progress"]
        if not os.path.isdir(os.path.join(self.dir, str(step), "state")):
            return None
        path = os.path.join(self.dir, f"progress_{step}.json")
        return json.load(open(path)) if os.path.isfile(path) else None

    def restore(self, like, step: int | None = None):
        """(state, progress, step) of `step`, or of the newest step that holds a state and its
        progress."""
        steps = sorted(self.mngr.all_steps(), reverse=True) if step is None else [step]
        for s in steps:
            progress = self._progress(s)
            if progress is None:
                continue
            abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
            state = self.mngr.restore(s, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract)))["state"]
            return state, progress, s
        what = "no checkpoint" if step is None else f"checkpoint {step} holds no"
        raise FileNotFoundError(f"{what} training state with its progress in {self.dir}")

    def restore_policy(self, like, step: int | None = None):
        step = self.latest() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.dir}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        return self.mngr.restore(step, args=ocp.args.Composite(
            policy=ocp.args.StandardRestore(abstract)))["policy"], step

    def close(self):
        self.mngr.close()
