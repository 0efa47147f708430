"""tests/test_parallel.py::test_two_hosts_train_together's two processes under load (issue 26,
item 5): starts LOADS CPU training runs, waits WAIT s, runs the two jax.distributed processes
of the test from the checkout TREE, prints when each exits and with what, and the first error
line of each log (p0.log, p1.log in the run's temporary folder). A process still running 20 s
after the other exited is dumped with py-spy, when installed. --pause P stops process P
(SIGSTOP) for --pause-s s from --pause-at s after the start, as a stalled host would be: longer
than the coordinator's heartbeat timeout (CTSAC_HEARTBEAT_TIMEOUT_S, ctsac_jax/parallel.py)
ends the job.

    python scripts/two_hosts_under_load.py --tree . --loads 2 --trials 2
    CTSAC_HEARTBEAT_TIMEOUT_S=10 python scripts/two_hosts_under_load.py --loads 0 --pause 0
"""

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time


def two_hosts(tree: str, pause=None, pause_at=20.0, pause_s=30.0) -> list:
    sys.path.insert(0, os.path.join(os.path.abspath(tree), "tests"))
    import two_hosts  # the test's own processes (tests/two_hosts.py of that checkout)

    tmp = tempfile.mkdtemp(prefix="twohosts")
    t0 = time.time()
    logs = [open(os.path.join(tmp, f"p{i}.log"), "w") for i in range(2)]
    procs = two_hosts.start(os.path.abspath(tree), tmp, stdout=logs,
                            stderr=subprocess.STDOUT)
    done, dumped, paused = {}, 0, 0
    while len(done) < 2:
        now = time.time() - t0
        if pause is not None and paused == 0 and now > pause_at and pause not in done:
            os.kill(procs[pause].pid, signal.SIGSTOP)
            print(f"  process {pause} stopped at {now:.1f} s", flush=True)
            paused = 1
        if paused == 1 and now > pause_at + pause_s:
            os.kill(procs[pause].pid, signal.SIGCONT)
            print(f"  process {pause} continued at {now:.1f} s", flush=True)
            paused = 2
        for i, p in enumerate(procs):
            if i not in done and p.poll() is not None:
                done[i] = time.time() - t0
                print(f"  process {i} exited rc {p.returncode} at {done[i]:.1f} s", flush=True)
        if (len(done) == 1 and shutil.which("py-spy") and dumped < 3
                and time.time() - t0 - min(done.values()) > 20 + 60 * dumped):
            (i,) = [j for j in range(2) if j not in done]
            print(f"  py-spy dump of process {i} at {time.time() - t0:.1f} s", flush=True)
            subprocess.run(["py-spy", "dump", "--pid", str(procs[i].pid)])
            dumped += 1
        time.sleep(0.5)
    for i in range(2):
        text = open(os.path.join(tmp, f"p{i}.log")).read()
        for pat in (r"JaxRuntimeError.{0,150}", r"Barrier timed out.{0,50}", r"hosts met.*",
                    r"unhealthy \(stopped sending heartbeats\):\s*\d+\s*\d*"):
            m = re.search(pat, text)
            if m:
                print(f"  p{i}: {m.group(0)}")
    print(f"  logs: {tmp}/p0.log, p1.log")
    return [procs[i].returncode for i in range(2)]


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", default=".", help="the checkout whose train.py the test runs")
    ap.add_argument("--loads", type=int, default=2, help="CPU training runs beside it")
    ap.add_argument("--load-minutes", type=float, default=4.0)
    ap.add_argument("--wait", type=float, default=45.0, help="s between the loads and the test")
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--pause", type=int, choices=(0, 1), help="the process to SIGSTOP")
    ap.add_argument("--pause-at", type=float, default=20.0, help="s after the processes start")
    ap.add_argument("--pause-s", type=float, default=30.0, help="how long it stays stopped")
    a = ap.parse_args()
    fails = 0
    for t in range(a.trials):
        loads = [subprocess.Popen([sys.executable, "-m", "ctsac_jax.train",
                                   f"train.max_minutes={a.load_minutes}", f"train.seed={3 + i}",
                                   f"train.run_dir={tempfile.mkdtemp(prefix='load')}"],
                                  cwd=a.tree, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  env=dict(os.environ, PYTHONPATH=os.path.abspath(a.tree)))
                 for i in range(a.loads)]
        time.sleep(a.wait if a.loads else 0)
        print(f"trial {t + 1}, {a.loads} load(s), {time.strftime('%H:%M:%S', time.gmtime())} UTC",
              flush=True)
        rcs = two_hosts(a.tree, a.pause, a.pause_at, a.pause_s)
        fails += any(rcs)
        for p in loads:
            p.wait()
    print(f"{a.trials - fails} of {a.trials} passed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
