"""`python -m ctsac_jax.ceiling`: the planners' per-level success, time-out and collision figures
and the ceiling (episodes that at least one planner completes)."""

import json

import pytest

from ctsac_jax import ceiling
from envs.config import EnvConfig


def test_rates_and_ceiling_from_the_planners_outcomes(monkeypatch):
    """Scripted planner outcomes on 2 worlds x 2 pairs of a small level-1 world: each planner's
    rates count its own episodes; the ceiling counts an episode that either planner completes;
    both planners meet the same episodes (same key, same pair) under the level's limit."""
    import ctsac_jax.planners as planners

    script = {"far": ["success", "success", "timeout", "collision"],
              "rrt_star_dwa": ["collision", "success", "success", "timeout"]}
    calls = []

    def fake(name, env, bank, world, key, max_steps, seed=0, planner=None):
        i = sum(1 for c in calls if c[0] == name)
        calls.append((name, world, tuple(int(x) for x in key), max_steps, env.episode_steps))
        out = script[name][i]
        return dict(success=out == "success", collision=out == "collision",
                    timeout=out == "timeout", steps=10 + i, trajectory=[[1.0, 2.0]],
                    path_length=1.0, time_to_goal=1.0)

    monkeypatch.setattr(planners, "run_episode", fake)
    cfg = EnvConfig(arena_size=6.0, pairs_per_world=4, max_steps=(77, 450, 500, 600, 700, 900))
    res = ceiling.run_level(1, cfg, worlds=2, pairs=2, planners=["far", "rrt_star_dwa"],
                            progress=None)
    assert res["episodes"] == 4 and res["max_steps"] == 77
    assert {c[3] for c in calls} == {77} and {c[4] for c in calls} == {77}
    far, rrt = [c for c in calls if c[0] == "far"], [c for c in calls if c[0] == "rrt_star_dwa"]
    assert [c[1:3] for c in far] == [c[1:3] for c in rrt], "the same episodes for both"
    assert len({c[2] for c in far}) == 4
    p = res["planners"]
    assert (p["far"]["success"]["value"], p["far"]["timeout"]["value"],
            p["far"]["collision"]["value"]) == (0.5, 0.25, 0.25)
    rrt = p["rrt_star_dwa"]
    assert (rrt["success"]["count"], rrt["collision"]["count"]) == (2, 1)
    assert res["ceiling"]["count"] == 3 and res["ceiling"]["value"] == 0.75
    assert [(e["world"], e["pair"]) for e in res["failures"]] == [(0, 0), (1, 0), (1, 1)]
    for e in res["failures"]:
        assert 1.5 <= e["distance_m"] <= 5.0  # level 1's pairs, read from the episode's reset
    md = ceiling.markdown(dict(worlds=2, pairs=2, seed=0, commit="x", wall_s=1.0, host="h",
                               planners=["far", "rrt_star_dwa"], levels=[res]))
    assert "| 1 open room" in md and "0.75 [" in md and "**below beta**" in md


@pytest.mark.slow
def test_command_writes_the_figures(tmp_path, capsys):
    """The command end to end on one level-1 episode with the FAR-style planner."""
    out = tmp_path / "ceiling"
    assert ceiling.main(["--worlds", "1", "--pairs", "1", "--levels", "1", "--planners", "far",
                         "--out", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    lv, = res["levels"]
    assert lv["level"] == 1 and lv["episodes"] == 1 and lv["max_steps"] == EnvConfig().max_steps[0]
    assert lv["ceiling"]["value"] == 1.0 == lv["planners"]["far"]["success"]["value"]
    assert "| 1 open room" in (out / "results.md").read_text()
    assert "written:" in capsys.readouterr().out
