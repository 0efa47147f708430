"""Run by tests/test_restore_devices.py, in a process with as many CPU devices as XLA_FLAGS
forces: restores a run's last training state for this process's trainer (split over every
device, or on one) from a target that carries no sharding of its own (jax.eval_shape), and
prints one JSON line: the device count, whether every leaf landed where the trainer places it,
and a digest of every value (equal digests: the same state, bit for bit, on any device count).

    python tests/restore_check.py RUN_DIR
"""

import hashlib
import json
import os
import sys

import jax
import numpy as np

from ctsac_jax import config as C, parallel
from ctsac_jax.checkpoint import Checkpointer
from ctsac_jax.trainer import Trainer, hyper


def digest(tree) -> str:
    h = hashlib.sha256()
    for x in jax.tree.leaves(tree):
        a = np.asarray(jax.device_get(x))
        h.update(str((a.shape, a.dtype)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def restore(run_dir: str, devices: int | None = None):
    """(trainer, state, step) of the run's last checkpoint, for a trainer over `devices` devices
    (None: every visible one; 1: the plain single-device trainer)."""
    cfg = C.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    n = jax.device_count() if devices is None else devices
    trainer = Trainer(cfg, mesh=parallel.make_mesh(n) if n > 1 else None)
    like = jax.eval_shape(trainer._init, jax.random.PRNGKey(0), trainer.bank, hyper(cfg))
    ck = Checkpointer(run_dir)
    try:
        ts, _, step = ck.restore(like, sharding=trainer.state_sharding())
    finally:
        ck.close()
    return trainer, ts, step


def placed_as_trainer(trainer, ts) -> bool:
    want = jax.tree.leaves(trainer.state_sharding())
    got = [x.sharding for x in jax.tree.leaves(ts)]
    return len(want) == len(got) and all(
        g.is_equivalent_to(w, x.ndim) for g, w, x in zip(got, want, jax.tree.leaves(ts)))


def main():
    trainer, ts, step = restore(sys.argv[1])
    print(json.dumps(dict(devices=jax.device_count(), step=step,
                          placed_as_trainer=placed_as_trainer(trainer, ts),
                          replay_shard_rows=list(ts.replay.obs.addressable_shards[0].data.shape),
                          env_steps=int(ts.env_steps), digest=digest(ts))))


if __name__ == "__main__":
    main()
