"""The command lines take their positional arguments (overrides, run folders) before, between
and after options: `python -m ctsac_jax.sweep --seeds 3 agent.n_step=3` was refused
("unrecognized arguments") on the one GPU call of 2026-12-19 that started."""

import pytest

from ctsac_jax import sweep, train


def test_train_takes_overrides_on_both_sides_of_options():
    a = train.parse(["train.seed=2", "--config", "smoke", "train.num_envs=4", "--quiet",
                     "agent.n_step=3"])
    assert a.config == "smoke" and a.quiet
    assert a.overrides == ["train.seed=2", "train.num_envs=4", "agent.n_step=3"]


def test_sweep_takes_overrides_after_seeds():
    a = sweep.parse(["--seeds", "3", "agent.n_step=3", "--minutes", "5", "agent.lr=1e-3,5e-4"])
    assert (a.seeds, a.minutes) == (3, 5.0)
    assert a.overrides == ["agent.n_step=3", "agent.lr=1e-3,5e-4"]


def test_evaluate_takes_run_folders_between_options(tmp_path, capsys):
    from ctsac_jax import evaluate

    # two folders around --runs; neither exists, so the refusal names the first one (an
    # argparse refusal would raise SystemExit here instead)
    rc = evaluate.main([str(tmp_path / "a"), "--runs", "2", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert rc != 0 and "unrecognized arguments" not in err
    assert f"{tmp_path / 'a'}: no such file or folder" in err


def test_unknown_options_are_still_refused(capsys):
    with pytest.raises(SystemExit):
        train.parse(["--no-such-option", "train.seed=2"])
    assert "unrecognized arguments: --no-such-option" in capsys.readouterr().err


def test_sweep_refuses_a_folder_holding_another_sweeps_checkpoints(tmp_path, capsys):
    # On 2026-12-19 a second sweep into the same --out wrote no checkpoint below the first
    # sweep's newest step, and the evaluation after it scored the first sweep's policies.
    (tmp_path / "agent_00" / "checkpoints" / "3078400").mkdir(parents=True)
    assert sweep.main(["--config", "smoke", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: --out {tmp_path}: already holds a sweep's checkpoints")
    assert "agent_00/checkpoints/3078400" in err and "\n" not in err
    assert not (tmp_path / "sweep.json").exists()  # refused before anything ran
