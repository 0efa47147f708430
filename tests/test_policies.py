"""The committed policies (policies/NAME: config.json and the actor, no training state) load,
export and act without a GPU or the trainer."""

import os

import jax
import numpy as np
import pytest

from ctsac_jax import policy_io

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POLICIES = sorted(p for p in os.listdir(os.path.join(ROOT, "policies"))
                  if os.path.isfile(os.path.join(ROOT, "policies", p, "config.json")))


def test_there_is_a_committed_policy():
    assert POLICIES


@pytest.mark.parametrize("name", POLICIES)
def test_committed_policy_loads_exports_and_acts(name, tmp_path):
    from ctsac_jax import export_to_torch, torch_policy

    path = os.path.join(ROOT, "policies", name)
    cfg, agent, actor, step = policy_io.load(path)
    assert step > 0 and jax.tree.leaves(actor)
    assert not os.path.isdir(os.path.join(path, "checkpoints", str(step), "state")), \
        "a committed policy carries no training state"
    out = tmp_path / "policy.pt"
    assert export_to_torch.main([path, "--out", str(out), "--no-torchscript"]) == 0
    pol = torch_policy.load_policy(str(out))
    pol.reset()
    v, w = pol.act(np.full(cfg.env.n_beams, 3.0), np.linspace(-np.pi, np.pi, cfg.env.n_beams,
                                                               endpoint=False),
                   0.0, 0.0, goal=(2.0, 0.5))
    assert 0.0 <= v <= cfg.env.v_max and abs(w) <= cfg.env.w_max
