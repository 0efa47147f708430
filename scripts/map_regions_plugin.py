"""A pytest plugin that logs, after every test, the worker's mapped memory regions, resident
memory and threads (the figures ctsac_jax/compiled_memory.py quotes):

    PYTHONPATH=scripts MAP_REGIONS_LOG=/tmp/regions python -m pytest -q -n 2 -p map_regions_plugin

writes DIR/<worker>.log, one line a test: unix time, regions, VmRSS, threads, test id."""
import os
import time

from ctsac_jax.compiled_memory import mapped_regions


def pytest_runtest_teardown(item, nextitem):
    out = os.environ.get("MAP_REGIONS_LOG", "/tmp/map_regions")
    os.makedirs(out, exist_ok=True)
    status = dict(line.split(":", 1) for line in open("/proc/self/status") if ":" in line)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(os.path.join(out, f"{worker}.log"), "a") as f:
        f.write(f"{time.time():.0f} {mapped_regions()} {status['VmRSS'].strip().replace(' ', '')} "
                f"{status['Threads'].strip()} {item.nodeid}\n")
