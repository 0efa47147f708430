"""scripts/suite_timeline.py reads compile times from jax's cache entries and sums a timeline."""
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "scripts"))

import suite_timeline  # noqa: E402


def test_compile_times_are_read_from_the_entries(tmp_path):
    from jax._src.compilation_cache import combine_executable_and_time, compress_executable

    for name, secs in (("jit_one-aa", 12), ("jit_one-bb", 30), ("jit_chunk-cc", 7)):
        (tmp_path / f"{name}-cache").write_bytes(
            compress_executable(combine_executable_and_time(b"executable", secs)))
        (tmp_path / f"{name}-atime").write_bytes(b"\0" * 8)
    assert suite_timeline.cache_compile_times(str(tmp_path)) == {"jit_one": [12, 30],
                                                                  "jit_chunk": [7]}


def test_the_timeline_sums_per_worker_and_per_file(tmp_path):
    p = tmp_path / "t.jsonl"
    rows = [("gw0", "tests/a.py::x", 100.0, 110.0), ("gw1", "tests/b.py::y", 101.0, 104.0),
            ("gw0", "tests/a.py::z", 110.0, 111.5)]
    p.write_text("".join(json.dumps(dict(worker=w, test=t, t0=a, t1=b)) + "\n"
                         for w, t, a, b in rows))
    workers, files = suite_timeline.timeline_summary(str(p))
    assert workers == {"gw0": [2, 11.5, 11.5], "gw1": [1, 3.0, 4.0]}
    assert files == {"tests/a.py": 11.5, "tests/b.py": 3.0}
