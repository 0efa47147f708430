"""What `python -m ctsac_jax.train` runs with no arguments: sized to the backend (configs/cpu.py
on a CPU, configs/gpu.py on an accelerator)."""

import jax


def get_config():
    if jax.default_backend() == "cpu":
        from cpu import get_config as cfg
    else:
        from gpu import get_config as cfg
    return cfg()
