"""Run folders written directly, without training: what evaluate and export read."""

import json
import os

import numpy as np

from ctsac_jax import config as C
from ctsac_jax.checkpoint import Checkpointer


def write_run(path, cfg: C.Config, actor_params, step: int = 3) -> str:
    """config.json and a checkpoint whose policy item holds `actor_params`."""
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(C.to_dict(cfg), f)
    ck = Checkpointer(str(path))
    ck.save(step, dict(step=np.zeros((), np.int32)), {}, policy=dict(actor=actor_params))
    ck.close()
    return str(path)
