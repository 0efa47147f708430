"""The runs committed under docs/runs keep metrics.jsonl compressed (metrics.jsonl.gz): the
scripts that read a run folder give the same output from either file, and a folder holding
both (a run still writing) is read from the plain one."""

import gzip
import os
import shutil
import subprocess
import sys

from ctsac_jax.runlog import metrics_path, read_metrics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = os.path.join(ROOT, "docs", "runs", "cpu_30min_w200_20261221_seed3")


def script(name, *args):
    return subprocess.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                          capture_output=True, text=True, check=True).stdout


def test_scripts_read_the_compressed_file_as_the_plain_one(tmp_path):
    plain, packed = tmp_path / "plain", tmp_path / "packed"
    plain.mkdir()
    packed.mkdir()
    shutil.copy(os.path.join(RUN, "metrics.jsonl.gz"), packed)
    with gzip.open(os.path.join(RUN, "metrics.jsonl.gz"), "rb") as f:
        (plain / "metrics.jsonl").write_bytes(f.read())
    recs = read_metrics(str(packed))
    assert len(recs) > 100 and recs == read_metrics(str(plain))
    for name, args in (("run_summary.py", ["--steps", "200000"]), ("val_table.py", [])):
        a = script(name, str(plain), *args)
        assert a and a == script(name, str(packed), *args), name
    out = script("same_metrics.py", str(plain), str(packed))
    assert f"identical over {len(recs)} chunks" in out, out


def test_a_folder_with_both_files_is_read_from_the_plain_one(tmp_path):
    with gzip.open(tmp_path / "metrics.jsonl.gz", "wt") as f:
        f.write('{"env_steps": 1}\n')
    assert metrics_path(str(tmp_path)).endswith(".gz")
    (tmp_path / "metrics.jsonl").write_text('{"env_steps": 2}\n')
    assert metrics_path(str(tmp_path)).endswith("metrics.jsonl")
    assert read_metrics(str(tmp_path)) == [{"env_steps": 2}]


def test_run_summary_means_a_logged_value_by_blocks_of_chunks(tmp_path):
    """--mean KEY: the chunks that logged KEY as a number (not the ones before learning, where
    it is null), --block at a time; a key no chunk logged is one error line."""
    import json

    recs = [dict(env_steps=100 * i, time_s=float(i), stage=1, episodes=1, success=0.0,
                 collision=0.0, timeout=0.0, loss_bc=None if i == 0 else float(i))
            for i in range(6)]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    out = script("run_summary.py", str(tmp_path), "--block", "2", "--mean", "loss_bc")
    assert "loss_bc by 2 chunks: 1.5 3.5 5\n" in out, out
    r = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "run_summary.py"),
                        str(tmp_path), "--mean", "loss_q"], capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.strip().endswith("no chunk logged 'loss_q' as a number")


def test_run_summary_between_counts_the_chunks_in_the_span_only(tmp_path):
    """--between LO HI --level L: L's episode-weighted success over the chunks whose env_steps
    lie in (LO, HI]; --seconds LO HI the same over the training loop's seconds (time_s); a span
    the run did not reach is one error line."""
    import json

    recs = [dict(env_steps=100 * i, time_s=float(i), stage=1, episodes=2, success=0.0,
                 collision=0.0, timeout=0.0, **{"level6/episodes": i, "level6/success": s})
            for i, s in ((1, 1.0), (2, 0.5), (3, 0.0), (4, 1.0))]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    for span, want in ((["--between", "100", "300"], "100 and 300 env steps"),
                       (["--seconds", "1", "3"], "1 and 3 s of the training loop")):
        out = script("run_summary.py", str(tmp_path), *span, "--level", "6")
        assert f"level 6 between {want}: success 0.200 (5)\n" in out, out
    for span, want in ((["--between", "100", "500"], "before --between's 500"),
                       (["--seconds", "1", "4.5"], "before --seconds' 4.5")):
        r = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "run_summary.py"),
                            str(tmp_path), *span, "--level", "6"], capture_output=True, text=True)
        assert r.returncode == 1 and want in r.stderr, r.stderr


def test_run_summary_window_reads_the_stages_full_windows_and_its_tests(tmp_path):
    """--window STAGE: the window's success over STAGE's chunks whose window was full (a stage's
    first chunks fill it), median, 90th percentile and highest with its env steps, and the
    sound tests the curriculum counted in the stage (it counts them stage by stage)."""
    import json

    rows = [(5, 200, 0.99, 4)] + [(6, 100, 0.99, 0)] + [
        (6, 200, sr, t) for sr, t in ((0.80, 0), (0.90, 1), (0.85, 1), (0.95, 2), (0.70, 2))]
    recs = [dict(env_steps=100 * (i + 1), time_s=float(i), stage=st, episodes=1, success=0.0,
                 collision=0.0, timeout=0.0, window_success_rate=sr, window_episodes=n,
                 **{"curriculum/tests": t}) for i, (st, n, sr, t) in enumerate(rows)]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    out = script("run_summary.py", str(tmp_path), "--window", "6")
    assert ("stage 6's window: 5 chunks with a full window, success median 0.850, 90th "
            "percentile 0.930, highest 0.950 (first at 600 env steps); 2 sound tests in the "
            "stage\n") in out, out
    assert "stage 4's window: no chunk\n" in script("run_summary.py", str(tmp_path), "--window", "4")


def test_run_summary_window_finds_where_the_last_stage_was_passed(tmp_path):
    """The final stage's pass: the first chunk that logged curriculum/finished; in older logs
    (no such key) the first chunk whose logged sound test passes, redone from its window at
    the run's settings (k-th test at false_pass / (k (k + 1)))."""
    import json

    cfg = dict(env=dict(n_levels=6), curriculum=dict(estimate="bound", stop_rate=0.9,
                                                     false_pass=0.01, window=200))
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    # 190 of 200 at the 1st test: P(X >= 190 | 0.9) is about 0.01 > 0.005, not passed;
    # 199 of 200 at the 2nd passes; the 3rd passes again, later.
    rows = [(5, 0, 0, 0), (6, 0, 0, 0), (6, 1, 200, 190), (6, 2, 200, 199), (6, 3, 200, 199)]

    def write(flags=None):
        recs = []
        for i, (st, k, n, x) in enumerate(rows):
            r = dict(env_steps=100 * (i + 1), time_s=float(i), stage=st, episodes=1, success=0.0,
                     collision=0.0, timeout=0.0, window_success_rate=0.9, window_episodes=200,
                     **{"curriculum/tests": k, "curriculum/block_episodes": n,
                        "curriculum/block_success": x / max(n, 1)})
            if flags is not None:
                r["curriculum/finished"] = flags[i]
            recs.append(r)
        (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
        return script("run_summary.py", str(tmp_path), "--window", "6")

    assert "last stage passed: at 400 env steps, 3.0 s (the logged test redone)\n" in write()
    assert "last stage passed: at 500 env steps, 4.0 s (logged)\n" in write([0, 0, 0, 0, 1])
    assert "last stage passed: no\n" in write([0, 0, 0, 0, 0])  # the flag, where logged, rules
    rows[3] = (6, 2, 200, 190)
    assert "last stage passed: at 500 env steps, 4.0 s (the logged test redone)\n" in write()
