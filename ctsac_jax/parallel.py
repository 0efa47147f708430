"""Data parallelism over a device mesh: robots, their environment states and their replay rows
are split over the devices; networks, optimisers, the curriculum and the world bank are copied
on each.

The training program is the single-device program: `jax.jit` with `NamedSharding`s partitions it
(GSPMD), so every device steps its own robots and the curriculum sees all of them (its counts
are reductions over the robot axis, which XLA turns into all-reduces): one stage for all. Two
places need more than annotations:
- Replay sampling. The window indices are drawn for the global batch, as on one device; each
  device gathers the windows of its own robots (the others read as zeros) and a reduce-scatter
  sums them, so each device ends with its slice of the global batch, equal to the
  single-device batch, without moving the buffer (a plain gather over a sharded axis would
  all-gather it).
- The update then runs on a batch split over the devices with replicated parameters; the
  batch means in the losses become all-reduces, so the gradient is averaged over devices.
Several hosts: `initialize()` before anything touches a device; the mesh then spans every
host's devices and orbax writes each checkpoint once, restorable on any device count.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

AXIS = "robots"
# How long one process waits for the others at a join point (start, the first chunk, the
# shutdown barrier). jax's defaults (300 s; 30 s for a gloo context, not settable) were too
# short on a loaded 2-core machine, where one process can compile minutes after the other
# (issue 26); a dead process is found by the heartbeat, not by these.
SYNC_TIMEOUT_S = int(os.environ.get("CTSAC_SYNC_TIMEOUT_S", "1800"))
# How long the coordinator waits for a process's heartbeat before it stops the whole job. jax's
# 100 s was too short on CI's loaded 2-core machine (2026-12-21: both tasks reported "stopped
# sending heartbeats" while one compiled, i.e. the coordinator's process stalled > 100 s; the same
# message comes from SIGSTOPping process 0 longer than the timeout:
# scripts/two_hosts_under_load.py --pause 0). The price: a process that dies silently is found
# after this long.
HEARTBEAT_TIMEOUT_S = int(os.environ.get("CTSAC_HEARTBEAT_TIMEOUT_S", "600"))


def initialize() -> bool:
    """Joins a multi-host job when its standard variables are set (JAX_COORDINATOR_ADDRESS,
    JAX_NUM_PROCESSES, JAX_PROCESS_ID; or a cluster JAX detects itself: SLURM, Open MPI, ...
    with CTSAC_DISTRIBUTED=1). Returns whether it did. Must run before the first device use."""
    if not (os.environ.get("JAX_COORDINATOR_ADDRESS") or os.environ.get("CTSAC_DISTRIBUTED")):
        return False
    try:  # CPU hosts (and the tests' CPU processes) need a collectives library; GPUs use NCCL
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, ValueError):  # pragma: no cover - a jax without the option
        pass
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        jax.distributed.initialize(
            coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
            num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
            process_id=int(os.environ["JAX_PROCESS_ID"]),
            initialization_timeout=SYNC_TIMEOUT_S, shutdown_timeout_seconds=SYNC_TIMEOUT_S,
            heartbeat_timeout_seconds=HEARTBEAT_TIMEOUT_S)
        return True
    if os.environ.get("CTSAC_DISTRIBUTED") == "1":
        jax.distributed.initialize(initialization_timeout=SYNC_TIMEOUT_S,
                                   shutdown_timeout_seconds=SYNC_TIMEOUT_S,
                                   heartbeat_timeout_seconds=HEARTBEAT_TIMEOUT_S)
        return True
    return False


def sync(name: str, timeout_s: int | None = None) -> None:
    """Waits until every process of a multi-host job has reached `name` (one process: returns
    at once). Before the first collective of a program: gloo gives the processes 30 s to meet
    when it builds a device group's context, and a loaded host can be minutes late."""
    if jax.process_count() == 1:
        return
    from jax._src import distributed  # the coordination service's client (orbax uses it too)

    distributed.global_state.client.wait_at_barrier(
        f"ctsac/{name}", timeout_in_ms=1000 * (timeout_s or SYNC_TIMEOUT_S))


def local(tree):
    """Each array on one device of this process (a mesh copies replicated ones on each)."""
    return jax.tree.map(lambda x: x.addressable_data(0) if isinstance(x, jax.Array) else x, tree)


def make_mesh(n: int = 0) -> Mesh:
    """A one-axis mesh over the first n devices (0: all of them, every host's)."""
    devs = jax.devices()
    if n > len(devs):
        raise ValueError(f"train.devices={n}: only {len(devs)} devices are visible")
    return Mesh(np.array(devs[:n or len(devs)]), (AXIS,))


def _robot_axis(path, leaf, robots: int):
    """Which axis of a TrainState leaf indexes robots (None: the leaf is copied)."""
    names = [getattr(p, "name", getattr(p, "key", None)) for p in path]
    shape = getattr(leaf, "shape", ())
    if names[0] == "replay":
        ax = 1
    elif names[0] in ("env", "hist_obs", "hist_first", "hist_valid") or names[-1] == "robot_ticket":
        ax = 0
    else:
        return None
    return ax if len(shape) > ax and shape[ax] == robots else None


def state_sharding(ts, mesh: Mesh, robots: int):
    """NamedShardings for a TrainState (or its abstract shape)."""
    def one(path, leaf):
        ax = _robot_axis(path, leaf, robots)
        spec = P() if ax is None else P(*([None] * ax + [AXIS]))
        return NamedSharding(mesh, spec)

    return jax.tree_util.tree_map_with_path(one, ts)


def replicated(mesh: Mesh):
    return NamedSharding(mesh, P())


def copy_to_all(tree, mesh: Mesh):
    """The same host values (every host computes them from the same seed) on every device of
    the mesh. jax.device_put would first compare them across hosts, and NaN (the bank's
    'no heading' marker) never compares equal."""
    sh = replicated(mesh)

    def one(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sh, lambda idx: x[idx])

    return jax.tree.map(one, tree)


def window_sampler(mesh: Mesh, window_fn):
    """A `window(rb, start, robot, T)` for a replay buffer split over robots: the same batch as
    `window_fn` on one device, left split over the batch axis."""
    n = mesh.devices.size
    rb_spec = lambda rb: jax.tree.map(  # noqa: E731
        lambda x: P(None, AXIS) if x.ndim >= 2 else P(), rb)

    def sample(rb, start, robot, T):
        def local(rb_l, start, robot):
            per = rb_l.obs.shape[1]
            lo = jax.lax.axis_index(AXIS) * per
            mine = (robot >= lo) & (robot < lo + per)
            part = window_fn(rb_l, start, jnp.clip(robot - lo, 0, per - 1), T)

            def keep(x):
                m = mine.reshape(mine.shape + (1,) * (x.ndim - 1))
                x = jnp.where(m, x, jnp.zeros_like(x))
                # bools are summed as integers: exactly one device holds each window
                y = jax.lax.psum_scatter(x.astype(jnp.int32) if x.dtype == bool else x, AXIS,
                                         scatter_dimension=0, tiled=True)
                return y > 0 if x.dtype == bool else y

            return jax.tree.map(keep, part)

        B = start.shape[0]
        if B % n:
            raise ValueError(f"agent.batch_size={B} must divide over {n} devices")
        keys = ("obs", "first", "action", "reward", "term", "trunc") + (
            ("label",) if rb.label is not None else ())
        out_spec = {k: P(AXIS) for k in keys}
        return jax.shard_map(local, mesh=mesh, in_specs=(rb_spec(rb), P(), P()),
                             out_specs=out_spec, check_vma=False)(rb, start, robot)

    return sample
