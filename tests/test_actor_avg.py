"""The averaged actor (agent.actor_avg, issue 24: the live actor's test-world outcomes churned
between validations): a Polyak average that moves only when the actor does, off by default
(the state as before); a run with it on validates, checkpoints and evaluates the averaged
actor, records the live one beside it and keeps it in RUN/live."""

import dataclasses
import json
import os

import jax
import numpy as np

from batches import random_batch
from refusals import assert_refused
from ctsac_jax import config as C
from ctsac_jax.config import AgentConfig
from ctsac_jax.sac import SAC

D = 8
SMALL = AgentConfig(network="mlp", history=2, mlp_hidden=(16,), dropout=0.0, policy_every=2,
                    temperature="learned", actor_avg=0.1)


def leaves(t):
    return [np.asarray(x) for x in jax.tree.leaves(t)]


def test_the_average_follows_the_actor_at_its_updates_only():
    sac = SAC(SMALL, D)
    st0 = sac.init(jax.random.PRNGKey(0))
    for a, m in zip(leaves(st0.actor), leaves(st0.actor_avg)):
        np.testing.assert_array_equal(a, m)  # starts as the actor
    update = jax.jit(sac.update)
    st1, _ = update(st0, random_batch(32, 2, D, 0), jax.random.PRNGKey(1), 0.1)  # actor moves
    for a0, a1, m1 in zip(leaves(st0.actor), leaves(st1.actor), leaves(st1.actor_avg)):
        np.testing.assert_allclose(m1, 0.9 * a0 + 0.1 * a1, rtol=1e-6, atol=1e-7)
    assert any(not np.allclose(a, m) for a, m in zip(leaves(st1.actor), leaves(st1.actor_avg)))
    st2, _ = update(st1, random_batch(32, 2, D, 1), jax.random.PRNGKey(2), 0.1)  # step 1: not
    for m1, m2 in zip(leaves(st1.actor_avg), leaves(st2.actor_avg)):
        np.testing.assert_array_equal(m1, m2)
    assert sac.eval_params(st2) is st2.actor_avg and sac.policy_params(st2) is st2.actor


def test_off_by_default_the_state_is_as_before():
    sac = SAC(dataclasses.replace(SMALL, actor_avg=0.0), D)
    st = sac.init(jax.random.PRNGKey(0))
    assert st.actor_avg is None and sac.eval_params(st) is st.actor
    assert len(jax.tree.leaves(st)) == len(jax.tree.leaves(st.replace(actor_avg=None)))
    st, _ = jax.jit(sac.update)(st, random_batch(32, 2, D, 0), jax.random.PRNGKey(1), 0.1)
    assert st.actor_avg is None


def test_bad_rates_and_td3_are_refused_in_one_line():
    for over, msg in ((["agent.actor_avg=1.0"], "must lie in [0, 1)"),
                      (["agent.actor_avg=-0.1"], "must lie in [0, 1)"),
                      (["agent.algo=td3", "agent.actor_avg=0.01"], "SAC's actor only")):
        assert_refused(over, "agent.actor_avg", msg)


def test_a_run_validates_saves_and_evaluates_the_averaged_actor(tmp_path):
    from ctsac_jax import policy_io
    from ctsac_jax.evaluate import evaluate_run
    from ctsac_jax.train import run

    chunk = 16 * 5  # env steps of one smoke chunk
    cfg = C.validate(C.apply_overrides(C.load("smoke"), [
        f"train.run_dir={tmp_path}", "train.val_worlds=3", "train.val_episodes=1",
        "train.val_max_steps=20", "train.val_every=2", f"train.total_env_steps={4 * chunk}",
        "agent.actor_avg=0.05"]))
    s = run(cfg, quiet=True)
    d = s["run_dir"]
    recs = [json.loads(x) for x in open(os.path.join(d, "metrics.jsonl"))]
    for i, r in enumerate(recs, 1):
        assert ("live/val/success" in r) == ("val/success" in r) == (i % 2 == 0), (i, r.keys())
        assert ("live/test/T6" in r) == (i % 2 == 0)
    _, _, averaged, step = policy_io.load(d)
    _, _, live, live_step = policy_io.load(os.path.join(d, "live"))
    assert step == live_step == 4
    assert any(not np.allclose(a, b) for a, b in zip(leaves(averaged), leaves(live)))
    # the checkpoint's state holds both: its policy item is the average, RUN/live the actor
    from ctsac_jax.checkpoint import Checkpointer
    from ctsac_jax.trainer import Trainer

    tr = Trainer(cfg)
    ck = Checkpointer(d)
    ts, _, _ = ck.restore(tr.init(jax.random.PRNGKey(0)))
    ck.close()
    for x, y in zip(leaves(ts.agent.actor_avg), leaves(averaged)):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(leaves(ts.agent.actor), leaves(live)):
        np.testing.assert_array_equal(x, y)
    evaluate_run(d, runs=1, max_steps=5, best_dir=os.path.join(d, "best"),
                 live_dir=os.path.join(d, "live"))
    names = list(json.load(open(os.path.join(d, "eval", "results.json")))["methods"])
    assert names == [f"{cfg.name} (last, averaged actor)", f"{cfg.name} (best on validation)",
                     f"{cfg.name} (last, live actor)"], names
