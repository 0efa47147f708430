"""configs/gpu.py, the accelerator's default, is the configuration docs/BENCHMARKS.md measured
on the H200 of 2026-12-24, 15:59 UTC (the CPU default at 512 robots), and configs/default.py
picks it on an accelerator and configs/cpu.py on a CPU."""

import glob
import json
import os

import jax

from ctsac_jax import config as C

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEASURED = sorted(glob.glob(os.path.join(
    ROOT, "docs/runs/gpu_h200_20261224_s512/agent_*/config.json")))


def plain(cfg):
    return json.loads(json.dumps(C.to_dict(cfg)))  # tuples as the JSON files hold them


def test_gpu_config_is_the_measured_one():
    assert len(MEASURED) == 3
    for path in MEASURED:
        gpu, run = plain(C.load("gpu")), json.load(open(path))
        # the sweep's agents differ in their seed; the call set their time budget itself; a
        # sweep writes its policies once, at the end, so checkpoint_every never reached them
        # (and how often train.run checkpoints does not change what it learns)
        for d in (gpu, run):
            d["train"].pop("seed"), d["train"].pop("max_minutes"), d.pop("name")
            d["train"].pop("checkpoint_every")
        assert gpu == run, path
    c = C.load("gpu")
    assert (c.name, c.train.num_envs, c.train.max_minutes) == ("ctsac_gpu_scaled", 512, 10.0)
    assert c.train.checkpoint_every == 100
    C.validate(c)


def test_default_is_sized_to_the_backend(monkeypatch):
    assert C.load("default").name == "ctsac_cpu"
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert C.load("default").name == "ctsac_gpu_scaled"
