"""`python -m ctsac_jax.bench train`: the overrides reach the timed agent, bad input is one line."""

import json

import pytest

from ctsac_jax import bench


def test_set_reaches_the_timed_agent(tmp_path, capsys):
    out = tmp_path / "b.json"
    bench.main(["train", "--configs", "smoke:8", "--set", "agent.history=3",
                "agent.attention=fused", "--json", str(out)])
    row = json.loads(out.read_text())["updates"][0]
    assert (row["history"], row["attention"], row["batch"]) == (3, "fused", 8)
    assert row["ms_per_update"] > 0


def test_a_config_with_the_demonstrator_is_timed(tmp_path):
    """The CPU default's agent reads the demonstrator's label rows (agent.bc_weight,
    agent.critic_priv) and a wider observation than 36: the timed batch has both."""
    out = tmp_path / "b.json"
    bench.main(["train", "--configs", "cpu:8", "--json", str(out)])
    row = json.loads(out.read_text())["updates"][0]
    from ctsac_jax import config as C
    assert row["obs"] == C.load("cpu").env.obs_size != 36
    assert row["ms_per_update"] > 0


@pytest.mark.fault
@pytest.mark.parametrize("args, says", [
    (["--configs", "smoke:0"], "batch sizes must be positive"),
    (["--configs", "smoke"], "--configs takes NAME:B1,B2"),
    (["--configs", "smoke:8,x"], "--configs takes NAME:B1,B2"),
    (["--configs", "smoke:8", "--set", "agent.histori=2"], "agent.histori"),
    (["--configs", "smoke:8", "--set", "agent.history=0"], "agent.history"),
])
def test_bad_input_is_one_line(args, says, capsys):
    with pytest.raises(SystemExit) as e:
        bench.main(["train", *args])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert says in err and "Traceback" not in err, err


@pytest.mark.fault
def test_loop_bad_override_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        bench.main(["loop", "--config", "smoke", "--set", "train.grad_steps=-1"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "train.grad_steps" in err and "Traceback" not in err, err
