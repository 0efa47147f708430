"""The reward audit (ctsac_jax/reward_audit.py) over every shipped config, and the audit itself
against closed forms, so that it can fail."""

import math

import numpy as np
import pytest

from ctsac_jax import config as C
from ctsac_jax import reward_audit as ra

# TD3's discount is the DRL-robot-navigation baseline's 0.99999 (SPEC 6): at a discount this
# close to 1 any behaviour that never ends costs more than a crash, whatever the step cost.
NEAR_ONE = ("td3",)


@pytest.fixture(scope="module")
def audits():
    return {name: ra.audit(C.validate(C.load(name))) for name in ra.shipped_configs()}


def test_every_config_that_trains_passes(audits):
    """At every distance up to the arena's diagonal, along the straight line and a detour x1.5,
    arriving beats crashing and standing still; and (all but the near-undiscounted TD3)
    driving on or searching a wall for its gap beats crashing."""
    assert set(audits) >= {"cpu", "ctsac_gpu", "ctsac", "ctsac_compact", "td3", "smoke"}
    for name, a in audits.items():
        if name in ra.PAPER_CONFIGS:
            continue
        assert a["passes"], (name, a["where"])
        if name not in NEAR_ONE:
            assert a["crash_never_pays"], (name, a["where"])
        assert max(a["distances"]) >= 28.2


def test_the_papers_terms_are_audited_and_reported(audits):
    """configs/ctsac.py keeps eq. 2-7's weights: its audit is there, with the wander term's
    growth while standing (unbounded by the window: 200 stored positions)."""
    a = audits["ctsac"]
    assert a["weights"]["lambda4"] == 0.2 and a["weights"]["lambda_progress"] == 0.0
    stand_end = a["per_step"][0]["wander_standing_at_end"]
    assert stand_end <= -0.2 * 150, stand_end


def test_the_old_cpu_default_fails_where_the_issue_computed_it():
    """lambda4 = 2 (today's CPU default until this change): living costs 0.2 + 2 min(d/10, 1) a
    step, below the collision's -100 at gamma 0.98 from d = 9 m on."""
    cfg = C.validate(C.apply_overrides(C.load("cpu"), [
        "env.lambda4=2", "env.lambda6=0.2", "env.wander_window=200", "env.progress_path=false",
        "agent.bc_weight=0", "agent.critic_priv=none", "train.expert_robots=0"]))
    a = ra.audit(cfg)
    assert not a["crash_never_pays"]
    assert a["where"]["crash_beats_living_from_m"] == pytest.approx(9.1, abs=0.05)
    live = np.asarray(a["values"]["live"])
    d = np.asarray(a["distances"])
    want = -(0.2 + 2.0 * np.minimum(d / 10, 1.0)) / (1 - cfg.agent.gamma)
    np.testing.assert_allclose(live, want, rtol=1e-5)


def test_arriving_matches_its_closed_form():
    """The paper's terms, straight to a goal 3 m away at 1 m/s: n steps of
    -(lambda4 d_k/10 + lambda7), then lambda1 discounted."""
    cfg = C.validate(C.apply_overrides(C.load("ctsac"), ["env.lambda3=0", "env.lambda5=0"]))
    e, g = cfg.env, cfg.agent.gamma
    a = ra.audit(cfg, distances=[3.0])
    n = math.ceil((3.0 - e.goal_radius) / (e.v_max * e.dt))
    dk = [3.0 - 3.0 * (k * 0.1) / 3.0 for k in range(1, n)]
    want = sum(g ** (k - 1) * -(e.lambda4 * min(x / 10, 1) + e.lambda7)
               for k, x in enumerate(dk, 1)) + g ** (n - 1) * e.lambda1
    assert a["values"]["arrive_1"][0] == pytest.approx(want, rel=1e-5)
    assert a["values"]["crash"][0] == -e.lambda2


def test_the_command_prints_and_fails_on_a_failing_config(tmp_path, capsys):
    rc = ra.main(["--configs", "cpu", "--set", "env.lambda4=4", "env.lambda_progress=0",
                  "--json", str(tmp_path / "a.json")])
    out = capsys.readouterr().out
    assert rc == 1 and "FAILS" in out and "configs that fail the audit: cpu" in out
    assert (tmp_path / "a.json").exists()
    assert ra.main(["--configs", "cpu"]) == 0
