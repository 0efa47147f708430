"""The sweep: several agents in one vmapped program equal the same agents trained one by one."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from ctsac_jax import config as C
from ctsac_jax import sweep
from ctsac_jax.config import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_axes_and_agents():
    axes, plain = sweep.parse_axes(["agent.lr=1e-4,3e-4", "env.lambda4=2", "train.num_envs=8"])
    assert axes == {"agent.lr": ["1e-4", "3e-4"]}
    assert plain == ["env.lambda4=2", "train.num_envs=8"]
    with pytest.raises(ConfigError, match="agent.embed: only"):
        sweep.parse_axes(["agent.embed=16,32"])
    base = C.load("smoke")
    cfgs = sweep.agent_configs(base, axes, 2)
    assert [c.agent.lr for _, c in cfgs] == [1e-4, 1e-4, 3e-4, 3e-4]
    assert [c.train.seed for _, c in cfgs] == [base.train.seed, base.train.seed + 1] * 2
    assert cfgs[3][0] == f"lr=3e-4 seed={base.train.seed + 1}"


def _without_key_biases(tree):
    """The key bias of an attention layer shifts every logit of a query by the same amount, so
    its gradient is zero in exact arithmetic; Adam turns the float noise there into steps of
    the learning rate's size, which differ between any two programs. Masked out; the query and
    value biases beside it are compared."""
    def mask(path, x):
        p = jax.tree_util.keystr(path)
        x = np.asarray(x, np.float64)
        if p.endswith("['qkv']['bias']") or p.endswith("['kv']['bias']"):
            x = x.copy()
            x[..., 1 if "qkv" in p else 0, :, :] = 0.0
        return x

    return jax.tree_util.tree_map_with_path(mask, tree)


def test_vmapped_agents_equal_agents_trained_one_by_one():
    from ctsac_jax.trainer import Trainer

    base = C.validate(C.apply_overrides(C.load("smoke"), ["train.learning_starts=32"]))
    cfgs = sweep.agent_configs(base, {"agent.lr": ["1e-3", "3e-4"], "env.lambda4": ["0.2", "5"]},
                               1)
    other_seed = sweep.agent_configs(base, {}, 2)[1]
    cfgs = [cfgs[3], other_seed]  # lr 3e-4 and lambda4 5 with the base seed; the base settings
    # with the next seed
    sw = sweep.Sweep(base, [c for _, c in cfgs])
    ts = sw.start()
    for _ in range(3):
        ts, st = sw.chunk(ts, sw.trainer.bank)
    assert float(np.min(np.asarray(st["n_updates"]))) > 0, "the agents learned in this chunk"
    vm = _without_key_biases(jax.device_get(ts))
    for i, (_, cfg) in enumerate(cfgs):
        tr = Trainer(cfg, sw.trainer.bank)
        one = tr.init(jax.random.PRNGKey(cfg.train.seed))
        chunk = tr.jit_chunk()
        for _ in range(3):
            one, _ = chunk(one, tr.bank)
        for a, b in zip(jax.tree.leaves(_without_key_biases(jax.device_get(one))),
                        jax.tree.leaves(vm)):
            np.testing.assert_allclose(a, b[i], rtol=1e-4, atol=1e-5)
    # the agents differ from one another (the settings reached them)
    a0, a1 = (jax.tree.leaves(vm.agent.actor)[0][i] for i in (0, 1))
    assert not np.allclose(a0, a1)


def test_sweep_command_writes_curves_and_policies(tmp_path):
    out = tmp_path / "sw"
    r = subprocess.run([sys.executable, "-m", "ctsac_jax.sweep", "--config", "smoke", "--seeds",
                        "2", "--out", str(out), "--quiet", "agent.lr=1e-3,3e-4",
                        "train.total_env_steps=480"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.load(open(out / "sweep.json"))
    assert len(s["agents"]) == 4 and os.path.isfile(out / "curves.png")
    for a in s["agents"]:
        d = out / a["agent"]
        recs = [json.loads(x) for x in open(d / "metrics.jsonl")]
        assert recs[-1]["env_steps"] == a["env_steps"] >= 480
        assert a["stage_times"][0] == {"stage": 1, "env_steps": 0, "wall_s": 0.0}
        # when the last stage was passed: null, as no agent passes it in 480 env steps, and
        # each chunk's record says so (curriculum/finished)
        assert a["curriculum_finished_at"] is None and not a["curriculum_finished"]
        assert [r["curriculum/finished"] for r in recs] == [0] * len(recs)
        assert os.path.isfile(d / "curves.png")
    from ctsac_jax import policy_io

    cfg, _, actor, _ = policy_io.load(str(out / "agent_03"))
    assert cfg.agent.lr == 3e-4 and jax.tree.leaves(actor)
    r = subprocess.run([sys.executable, "-m", "ctsac_jax.sweep", "--config", "smoke",
                        "agent.heads=3,4"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and r.stderr.strip().startswith("error: agent.heads: only")


def test_where_an_agent_finished_is_its_first_chunk_that_says_so():
    """sweep.json's curriculum_finished_at: the first chunk whose record has
    curriculum/finished set (the agent trains on after it, the flag stays), else null."""
    from ctsac_jax.runlog import first_finished
    from ctsac_jax.sweep import at_finish

    recs = [dict(env_steps=100 * i, wall_s=10.04 * i, **{"curriculum/finished": f})
            for i, f in enumerate([0, 0, 1, 1, 1], start=1)]
    assert at_finish(first_finished(recs)) == dict(env_steps=300, wall_s=30.1)
    for r in recs:
        r["curriculum/finished"] = 0
    assert at_finish(first_finished(recs)) is None
    assert at_finish(first_finished([])) is None
