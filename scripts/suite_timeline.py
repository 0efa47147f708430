"""Where the test suite's time goes (docs/BENCHMARKS.md, "The test suite's time").

As a pytest plugin it appends one JSON line a test (worker, test id, start and end, wall clock):

    PYTHONPATH=scripts SUITE_TIMELINE=/tmp/timeline.jsonl python -m pytest -q -n 2 -p suite_timeline

As a command it sums such a file per worker and per test file, and reads what XLA's persistent
cache holds: jax stores each program's compile time (whole seconds of wall clock, as the
compiling process saw it) in front of the executable, so a cache folder filled by a cold run
tells which programs the suite compiled and how long each took:

    python scripts/suite_timeline.py --timeline /tmp/timeline.jsonl --cache DIR [--top 20]
"""
import argparse
import collections
import json
import os
import time

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    t0 = time.time()
    yield
    with open(os.environ.get("SUITE_TIMELINE", "/tmp/timeline.jsonl"), "a") as f:
        f.write(json.dumps(dict(worker=os.environ.get("PYTEST_XDIST_WORKER", "main"),
                                test=item.nodeid, t0=t0, t1=time.time())) + "\n")


def cache_compile_times(folder: str) -> dict:
    """{program family (jit_<name>): [compile seconds of each entry]} of a jax cache folder."""
    from jax._src.compilation_cache import decompress_executable, extract_executable_and_time

    out = collections.defaultdict(list)
    for name in sorted(os.listdir(folder)):
        if not name.endswith("-cache"):
            continue  # jax's "-atime" files beside the entries
        with open(os.path.join(folder, name), "rb") as f:
            _, secs = extract_executable_and_time(decompress_executable(f.read()))
        out[name.rsplit("-", 2)[0]].append(secs)
    return dict(out)


def timeline_summary(path: str) -> tuple[dict, dict]:
    """Per worker (tests, busy s, last end s after the first start) and per test file busy s."""
    from ctsac_jax.runlog import read_jsonl  # here: the plugin imports nothing before conftest

    rows = read_jsonl(path)
    t0 = min(r["t0"] for r in rows)
    workers, files = {}, collections.Counter()
    for r in rows:
        w = workers.setdefault(r["worker"], [0, 0.0, 0.0])
        w[0] += 1
        w[1] += r["t1"] - r["t0"]
        w[2] = max(w[2], r["t1"] - t0)
        files[r["test"].split("::")[0]] += r["t1"] - r["t0"]
    return workers, dict(files)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timeline")
    ap.add_argument("--cache")
    ap.add_argument("--top", type=int, default=15)
    a = ap.parse_args(argv)
    if a.timeline:
        workers, files = timeline_summary(a.timeline)
        for w, (n, busy, end) in sorted(workers.items()):
            print(f"{w}: {n} tests, busy {busy:,.0f} s, last end {end:,.0f} s")
        for f, s in sorted(files.items(), key=lambda kv: -kv[1])[:a.top]:
            print(f"{s:8,.0f} s  {f}")
    if a.cache:
        fam = cache_compile_times(a.cache)
        total = sum(sum(v) for v in fam.values())
        print(f"{sum(len(v) for v in fam.values())} programs, {total:,} s of compile")
        print("| program | entries | compile s | longest s |\n|---|---:|---:|---:|")
        for k, v in sorted(fam.items(), key=lambda kv: -sum(kv[1]))[:a.top]:
            print(f"| {k} | {len(v)} | {sum(v):,} | {max(v)} |")


if __name__ == "__main__":
    main()
