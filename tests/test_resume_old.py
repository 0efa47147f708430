"""A checkpoint written before the training state changed (issue 26, item 1): a resume says in
one line what differs and that the policy item still loads; no traceback."""

import json
import os

import flax.serialization
import jax
import numpy as np
import pytest

from ctsac_jax import config as C
from ctsac_jax.checkpoint import CheckpointError, Checkpointer


@pytest.fixture(scope="module")
def trainer_and_state(tmp_path_factory):
    from ctsac_jax.trainer import Trainer

    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        f"train.run_dir={tmp_path_factory.mktemp('runs')}"]))
    tr = Trainer(cfg)
    return cfg, tr, tr.init(jax.random.PRNGKey(0))


def _write(path, cfg, state_dict, policy):
    os.makedirs(path, exist_ok=True)
    json.dump(C.to_dict(cfg), open(os.path.join(path, "config.json"), "w"))
    ck = Checkpointer(path)
    ck.save(1, state_dict, dict(chunks=1, elapsed_s=1.0, stage_times=[], refresh=0),
            policy=dict(actor=policy))
    ck.close()
    return str(path)


@pytest.mark.fault
@pytest.mark.parametrize("change", ["removed", "reshaped"])
def test_a_state_of_another_shape_is_named_in_one_line(trainer_and_state, tmp_path, change):
    cfg, tr, ts = trainer_and_state
    sd = flax.serialization.to_state_dict(jax.device_get(ts))
    if change == "removed":  # as a state written before episodes kept their pair index
        del sd["env"]["pipeline_state"]["pair"]
        want = "lacks 1 of this trainer's state arrays (first: env/pipeline_state/pair)"
    else:  # as one written with another number of robots in the curriculum
        sd["cur"]["robot_ticket"] = np.zeros(3, np.int32)
        want = (f"1 differ in shape (first: cur/robot_ticket, (3,) stored, "
                f"({cfg.train.num_envs},) here)")
    run = _write(tmp_path / "run", cfg, sd, tr.agent.policy_params(jax.device_get(ts.agent)))
    ck = Checkpointer(run)
    real, read = ck.mngr.restore, []

    def spy(step, args=None, **kw):  # the items orbax is asked to read
        read.extend(args.keys())
        return real(step, args=args, **kw)

    ck.mngr.restore = spy
    with pytest.raises(CheckpointError) as e:
        ck.restore(ts, sharding=tr.state_sharding())
    ck.close()
    # told from the metadata, before any array is read: a failed read of arrays whose shapes
    # differ leaves orbax tasks that print hundreds of lines of tracebacks around the message
    assert "state" not in read and "progress" in read, read
    msg = str(e.value)
    assert "\n" not in msg and want in msg, msg
    assert "cannot be resumed" in msg and "policy item still loads, evaluates and exports" in msg

    # the command: one line on stderr, exit status 1 (SystemExit with the message), no traceback
    from ctsac_jax.train import run as train_run

    with pytest.raises(SystemExit) as ex:
        train_run(cfg, run_dir=run, resume=True, quiet=True)
    text = str(ex.value.code)
    assert text.startswith(f"error: --resume {run}: checkpoint 1 holds a training state of "
                           f"another shape") and "\n" not in text, text

    # and the policy item of that checkpoint still loads
    from ctsac_jax.policy_io import load

    _, _, params, step = load(run)
    assert step == 1 and jax.tree.leaves(params)
