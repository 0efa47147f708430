"""The stop a signal asks for (ctsac_jax/stop_request.py), and the race it closes: a SIGTERM
that lands after a compiled chunk donated the state, before main bound its result (CI of
2026-12-21 failed so: orbax found the checkpointed state's arrays deleted)."""

import json
import os
import signal

import jax
import jax.numpy as jnp
import pytest

from ctsac_jax.stop_request import StopRequest, alive


def test_the_first_signal_asks_the_second_raises_and_the_handler_is_given_back():
    before = signal.getsignal(signal.SIGTERM)
    with StopRequest(quiet=True) as stop:
        assert not stop
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop and stop.requested == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(100):  # the handler runs at the next bytecode check
                pass
    assert signal.getsignal(signal.SIGTERM) is before


def test_an_ignored_sigint_stays_ignored():
    """A run started in the background (`cmd &`) has SIGINT ignored: it must stay so."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopRequest(quiet=True):
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


def test_alive_sees_a_donated_array():
    x = jnp.ones(4)
    assert alive({"a": x, "b": 1.0})
    jax.jit(lambda v: v + 1, donate_argnums=0)(x)
    assert x.is_deleted() and not alive({"a": x, "b": 1.0})


def _signal_after_each_chunk(real):
    """Trainer.jit_chunk whose compiled chunk sends SIGTERM to this process after it has
    run (the state donated), before main binds its result."""

    def jit_chunk(self):
        jitted = real(self)

        class Lowered:
            def __init__(self, lowered):
                self.lowered = lowered

            def compile(self):
                compiled = self.lowered.compile()

                def call(ts, bank):
                    out = compiled(ts, bank)
                    os.kill(os.getpid(), signal.SIGTERM)
                    return out

                return call

        class Chunk:
            def lower(self, *a):
                return Lowered(jitted.lower(*a))

        return Chunk()

    return jit_chunk


@pytest.mark.fault
def test_a_sigterm_between_a_chunk_and_its_result_checkpoints_that_chunk(tmp_path,
                                                                         monkeypatch):
    from ctsac_jax import trainer as trainer_mod
    from ctsac_jax.checkpoint import Checkpointer
    from ctsac_jax.train import main

    monkeypatch.setattr(trainer_mod.Trainer, "jit_chunk",
                        _signal_after_each_chunk(trainer_mod.Trainer.jit_chunk))
    assert main(["--quiet", "--config", "smoke", f"train.run_dir={tmp_path}",
                 "train.total_env_steps=100000000", "train.checkpoint_every=1000"]) == 0
    (run,) = [os.path.join(tmp_path, d) for d in os.listdir(tmp_path)]
    s = json.load(open(os.path.join(run, "summary.json")))
    assert s["status"] == "interrupted" and s["env_steps"] > 0
    ck = Checkpointer(run)
    try:
        assert ck.latest() == 1 and ck.resumable()
    finally:
        ck.close()
