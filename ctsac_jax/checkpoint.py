"""orbax checkpoints of the whole TrainState (networks, optimisers, curriculum, replay, key),
with the host-side progress (chunks, elapsed time, stage times) as a JSON item of the same
checkpoint, so resuming is exact.

orbax writes a step into a temporary folder and renames it when every item is written, so a
process killed mid-save leaves only a temporary folder, which `latest()` does not list. The
progress is an item of that same atomic step: a step is either complete or invisible.

A restore places every array where this host wants it (`sharding`: the trainer's shardings for a
state, this host's first device for a policy), never on the devices the checkpoint names: a
checkpoint written on a GPU, or split over N devices, restores on a CPU or on M devices. Where a
step still cannot be read, CheckpointError says why in one line, with the devices it was
written for (from its stored sharding metadata) and this host's."""

from __future__ import annotations

import json
import os

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(ValueError):
    """A checkpoint item that cannot be read here; the message is one line, `reason` the first
    line of orbax's error."""

    def __init__(self, msg: str, reason: str = ""):
        super().__init__(msg)
        self.reason = reason


def one_device():
    """This host's first device, as a sharding: where a policy (or a one-device state) goes."""
    return jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


def abstract(like, sharding=None):
    """Restore targets: the shapes and dtypes of `like` (arrays or their abstract shapes), each
    placed by `sharding` (a tree of shardings matching `like`, one sharding for every leaf, or
    None: this host's first device). The shardings `like`'s leaves carry are not used: an
    eval_shape tree has none, and orbax then falls back to the stored devices."""
    if sharding is None:
        sharding = one_device()
    if isinstance(sharding, jax.sharding.Sharding):
        sharding = jax.tree.map(lambda _: sharding, like)

    def one(x, sh):
        a = ocp.utils.to_shape_dtype_struct(x)
        if not isinstance(a, jax.ShapeDtypeStruct):  # a Python scalar: restored as stored
            return a
        return jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sh)

    return jax.tree.map(one, like, sharding)


def _flat(x):
    """The leaves of a nested list (a stored device mesh)."""
    if isinstance(x, (list, tuple)):
        return [y for z in x for y in _flat(z)]
    return [x]


def _describe(device_str=None, mesh_shape=None, ids=None) -> str | None:
    """'cuda:0' for one device; 'a 4-device mesh (ids 0-3)' for a mesh."""
    if device_str is not None:
        return str(device_str).replace("TFRT_CPU_", "cpu:")
    if mesh_shape is None:
        return None
    ids = sorted(int(i) for i in ids or [])
    if len(ids) > 1 and ids == list(range(ids[0], ids[0] + len(ids))):
        where = f" (ids {ids[0]}-{ids[-1]})"
    elif ids:
        where = f" (id{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))})"
    else:
        where = ""
    return f"a {int(np.prod(mesh_shape))}-device mesh{where}"


def _stored_shardings(item_dir: str):
    """Descriptions of the shardings an item's arrays were saved with: from its `_sharding`
    file (JSON, readable whatever else is damaged), else from orbax's metadata tree."""
    path = os.path.join(item_dir, "_sharding")
    if os.path.isfile(path):
        for v in json.load(open(path)).values():
            d = json.loads(v) if isinstance(v, str) else v
            mesh = (d.get("device_mesh") or {}).get("mesh")
            yield _describe(d.get("device_str"), d.get("shape"),
                            [m["id"] for m in _flat(mesh)] if mesh else None)
        return
    from etils import epath

    handler = ocp.StandardCheckpointHandler()
    try:
        tree = handler.metadata(epath.Path(os.path.abspath(item_dir)))
    finally:
        handler.close()
    for leaf in jax.tree.leaves(getattr(tree, "tree", tree)):
        sh = getattr(leaf, "sharding", None)
        mesh = getattr(getattr(sh, "device_mesh", None), "mesh", None)
        yield _describe(getattr(sh, "device_str", None), getattr(sh, "shape", None),
                        [m.id for m in _flat(mesh)] if mesh else None)


def written_for(item_dir: str) -> str | None:
    """The devices an item's arrays were written for, read from its stored sharding metadata
    without reading the arrays: 'cuda:0', 'a 4-device mesh (ids 0-3)', several joined by ' and
    '; None where the metadata cannot be read."""
    try:
        found = []
        for d in _stored_shardings(item_dir):
            if d is not None and d not in found:
                found.append(d)
        return " and ".join(found) or None
    except Exception:  # noqa: BLE001 - damaged metadata: the caller reports without it
        return None


def this_host() -> str:
    """'1 device (cpu:0)', '4 devices (cpu:0, cpu:1, cpu:2, cpu:3)': what restores here."""
    devs = [str(d).replace("TFRT_CPU_", "cpu:") for d in jax.local_devices()]
    names = ", ".join(devs[:4]) + (", ..." if len(devs) > 4 else "")
    return f"{len(devs)} device{'s' if len(devs) > 1 else ''} ({names})"


def _key(k) -> str:
    for attr in ("name", "key", "idx"):
        if hasattr(k, attr):
            return str(getattr(k, attr))
    return str(k)


def _leaf_shapes(tree) -> dict:
    """{'agent/actor/embed/kernel': shape, ...} of a tree's array leaves (arrays, abstract
    arrays or orbax's stored metadata)."""
    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        shape = getattr(leaf, "shape", None)
        if shape is not None:
            out["/".join(_key(k) for k in path)] = tuple(int(n) for n in shape)
    return out


def state_difference(item_dir: str, like) -> str | None:
    """What separates a stored training state from the one this trainer builds (`like`):
    arrays it lacks, arrays it has that this one has not, arrays of another shape, each with the
    first example; None where they agree or the stored metadata cannot be read."""
    from etils import epath

    try:
        handler = ocp.StandardCheckpointHandler()
        try:
            meta = handler.metadata(epath.Path(os.path.abspath(item_dir)))
        finally:
            handler.close()
        stored = _leaf_shapes(getattr(meta, "tree", meta))
    except Exception:  # noqa: BLE001 - damaged metadata: nothing to compare
        return None
    want = _leaf_shapes(like)
    if not stored:
        return None
    missing = [p for p in want if p not in stored]
    extra = [p for p in stored if p not in want]
    other = [p for p in want if p in stored and stored[p] != want[p]]
    parts = []
    if missing:
        parts.append(f"it lacks {len(missing)} of this trainer's state arrays (first: "
                     f"{missing[0]})")
    if extra:
        parts.append(f"it holds {len(extra)} this trainer's state has not (first: {extra[0]})")
    if other:
        p = other[0]
        parts.append(f"{len(other)} differ in shape (first: {p}, {stored[p]} stored, "
                     f"{want[p]} here)")
    return "; ".join(parts) or None


def _first_line(e: Exception) -> str:
    msg = str(e).strip().splitlines()
    msg = msg[0].split(" See full TensorStore details")[0] if msg else type(e).__name__
    return msg[:200]


class Checkpointer:
    def __init__(self, run_dir: str, max_to_keep: int = 2):
        self.dir = os.path.join(os.path.abspath(run_dir), "checkpoints")
        self.mngr = ocp.CheckpointManager(self.dir, options=ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True))

    def save(self, step: int, state, progress: dict, policy=None, best=None):
        """Saves the state with its progress and, as a separate small item, the policy
        parameters (what evaluation and export read without building the trainer). state
        None: the policy alone (a folder to evaluate or export, not to resume). best: the
        policy that validated best so far (ctsac_jax/validation.py), kept for a resume."""
        items = {}
        if state is not None:
            items.update(state=ocp.args.StandardSave(state),
                         progress=ocp.args.JsonSave(progress))
        if policy is not None:
            items["policy"] = ocp.args.StandardSave(policy)
        if best is not None:
            items["best"] = ocp.args.StandardSave(best)
        self.mngr.save(step, args=ocp.args.Composite(**items))
        self.mngr.wait_until_finished()

    def latest(self):
        return self.mngr.latest_step()

    def resumable(self) -> bool:
        """Whether some step holds a training state with its progress (what restore needs;
        a policy-only step does not): read from the folders, without building a state."""
        return any(self._progress(s) is not None for s in self.mngr.all_steps())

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

    def _restore_item(self, step: int, name: str, like, sharding):
        """One StandardSave item of a step, its arrays placed by `sharding` (see abstract)."""
        item = os.path.join(self.dir, str(step), name)
        if not os.path.exists(item):
            raise FileNotFoundError(f"checkpoint {step} holds no {name} in {self.dir}")
        try:
            return self.mngr.restore(step, args=ocp.args.Composite(**{
                name: ocp.args.StandardRestore(abstract(like, sharding))}))[name]
        except Exception as e:  # orbax raises various errors for a foreign or damaged item
            was, reason = written_for(item), _first_line(e)
            raise CheckpointError(
                f"checkpoint {step} {name} cannot be read here ({reason}); it was "
                f"written for {was or 'devices its metadata does not name'}, this host has "
                f"{this_host()}", reason) from None

    def restore(self, like, step: int | None = None, sharding=None):
        """(state, progress, step) of `step`, or of the newest step that holds a state and its
        progress. like: the state or its abstract shape; sharding: where its arrays go (the
        trainer's state_sharding(); None: this host's first device)."""
        steps = sorted(self.mngr.all_steps(), reverse=True) if step is None else [step]
        for s in steps:
            progress = self._progress(s)
            if progress is None:
                continue
            # Compared before orbax reads an array: a read of arrays whose shapes differ fails,
            # and its unfinished tasks then print hundreds of lines of asyncio tracebacks
            # around the one-line refusal (a resume with another train.expert_robots did).
            diff = state_difference(os.path.join(self.dir, str(s), "state"), like)
            if diff is None:  # the same arrays (or metadata that cannot tell): orbax decides
                return self._restore_item(s, "state", like, sharding), progress, s
            raise CheckpointError(
                f"checkpoint {s} holds a training state of another shape than this "
                f"trainer's (written by another version of ctsac-jax or another config: "
                f"{diff}), so it cannot be resumed; its policy item still loads, evaluates "
                f"and exports (python -m ctsac_jax.evaluate RUN, ctsac-export RUN)", diff)
        what = "no checkpoint" if step is None else f"checkpoint {step} holds no"
        raise FileNotFoundError(f"{what} training state with its progress in {self.dir}")

    def restore_policy(self, like, step: int | None = None, sharding=None):
        """(policy item, step) of `step` (latest if None), on this host's first device unless
        `sharding` says otherwise."""
        step = self.latest() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {self.dir}")
        return self._restore_item(step, "policy", like, sharding), step

    def restore_best(self, like, step: int):
        """(best item, step) of `step`, on this host's first device; FileNotFoundError where
        the step holds none (a run without validation)."""
        return self._restore_item(step, "best", like, None), step

    def close(self):
        self.mngr.close()
