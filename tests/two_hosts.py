"""The two-host training run of tests/test_parallel.py (two processes of 2 CPU devices each,
joined by jax.distributed over gloo), shared with scripts/two_hosts_under_load.py, which runs
the same processes beside training runs (issue 26)."""

import os
import socket
import subprocess
import sys


def start(root: str, run_dir: str, **popen):
    """The two processes of one run in `run_dir`, from the checkout `root`, started."""
    args = [sys.executable, "-m", "ctsac_jax.train", "--config", "smoke",
            f"train.run_dir={run_dir}", "train.num_envs=8", "agent.batch_size=32",
            "agent.network=mlp", "agent.critic_network=mlp", "train.total_env_steps=160",
            "train.chunk_rounds=10", "train.checkpoint_every=1"]
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    return [subprocess.Popen(args, cwd=root, env=dict(
        os.environ, PYTHONPATH=root, PYTHONUNBUFFERED="1", JAX_NUM_PROCESSES="2",
        JAX_COORDINATOR_ADDRESS=f"localhost:{port}", JAX_PROCESS_ID=str(i),
        XLA_FLAGS="--xla_force_host_platform_device_count=2"), **{
            k: (v[i] if isinstance(v, list) else v) for k, v in popen.items()})
        for i in range(2)]
