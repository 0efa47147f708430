"""The actor's learning-rate decay (agent.actor_lr_decay = FROM,TO,FACTOR; issue 24: the
deterministic policy's test worlds churned between validations while training success stood
still): the multiplier against NumPy's interpolation, one update's actor step scaled by it and
the critics' untouched, bad values refused in one line."""

import dataclasses

import jax
import numpy as np

from batches import random_batch
from refusals import assert_refused
from ctsac_jax import config as C
from ctsac_jax.config import AgentConfig
from ctsac_jax.sac import SAC, actor_lr_factor

D = 8
SMALL = AgentConfig(network="mlp", history=2, mlp_hidden=(16,), dropout=0.0, policy_every=1,
                    temperature="learned")


def leaves(t):
    return [np.asarray(x, np.float64) for x in jax.tree.leaves(t)]


def test_the_multiplier_is_linear_between_from_and_to_then_held():
    steps = np.arange(0, 400, 7)
    got = np.array([float(actor_lr_factor(s, (100.0, 300.0, 0.1))) for s in steps])
    np.testing.assert_allclose(got, np.interp(steps, [100, 300], [1.0, 0.1]), rtol=1e-6)
    assert actor_lr_factor(12345, ()) == 1.0


def one_step(decay, step):
    sac = SAC(dataclasses.replace(SMALL, actor_lr_decay=decay), D)
    st = sac.init(jax.random.PRNGKey(0)).replace(step=step)
    new, _ = jax.jit(sac.update)(st, random_batch(32, 2, D, 0), jax.random.PRNGKey(1), 0.1)
    da = [n - o for n, o in zip(leaves(new.actor), leaves(st.actor))]
    dc = [n - o for n, o in zip(leaves(new.critic), leaves(st.critic))]
    # the parameters are float32: a step is known to their rounding, a few ulps of the weight
    ulp = [4 * np.finfo(np.float32).eps * max(np.abs(o).max(), 1.0) for o in leaves(st.actor)]
    return da, dc, ulp


def test_one_update_moves_the_actor_by_the_factor_and_the_critics_as_before():
    da0, dc0, ulp = one_step((), 500)
    for decay, factor in (((100.0, 300.0, 0.1), 0.1),    # past TO: held at FACTOR
                          ((400.0, 600.0, 0.5), 0.75),   # halfway
                          ((600.0, 900.0, 0.2), 1.0)):   # before FROM
        da, dc, _ = one_step(decay, 500)
        for a, a0, u in zip(da, da0, ulp):
            np.testing.assert_allclose(a, factor * a0, rtol=0, atol=u)
        for c, c0 in zip(dc, dc0):
            np.testing.assert_array_equal(c, c0)
    assert min(np.abs(a).max() / u for a, u in zip(da0, ulp)) > 50  # steps far above rounding


def test_bad_values_and_td3_are_refused_in_one_line():
    for over, msg in ((["agent.actor_lr_decay=100,200"], "FROM,TO,FACTOR"),
                      (["agent.actor_lr_decay=300,200,0.1"], "FROM < TO"),
                      (["agent.actor_lr_decay=100,200,0"], "FACTOR must lie in (0, 1]"),
                      (["agent.actor_lr_decay=100,200,1.5"], "FACTOR must lie in (0, 1]"),
                      (["agent.algo=td3", "agent.actor_lr_decay=100,200,0.5"], "SAC's actor")):
        assert_refused(over, "agent.actor_lr_decay", msg)
    cfg = C.validate(C.apply_overrides(C.load("smoke"), ["agent.actor_lr_decay=1e5,2e5,0.1"]))
    assert cfg.agent.actor_lr_decay == (1e5, 2e5, 0.1)
