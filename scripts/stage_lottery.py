"""How many of its episodes a stage needs to pass the curriculum's sound test ("bound",
ctsac_jax/curriculum.py) when every episode succeeds with probability p, independently:
windows of W episodes, the k-th tested window passes with successes x whose binomial tail at
beta is <= false_pass / (k (k + 1)), and a window is tested only if the one before it read above
beta (the stage's first always is). docs/LEVEL3.md section 23.

    python scripts/stage_lottery.py --window 100 200 --p 0.85 0.87 0.89 0.9
"""
import argparse

import numpy as np
from scipy.stats import binom


def needed(window: int, beta: float, false_pass: float, tests: int) -> np.ndarray:
    """needed[k - 1]: the fewest successes of `window` that pass the k-th test (window + 1:
    none can)."""
    x = np.arange(window + 1)
    tail = binom.sf(x - 1, window, beta)  # P(X >= x) at success beta
    d = false_pass / (np.arange(1, tests + 1) * np.arange(2, tests + 2))
    ok = tail[None, :] <= d[:, None]
    return np.where(ok.any(1), ok.argmax(1), window + 1)


def episodes_to_pass(p, window, beta, false_pass, streams, max_episodes, seed=0):
    """(streams,) episodes until the stage passed (inf: not within max_episodes)."""
    rng = np.random.default_rng(seed)
    n_win = max_episodes // window
    need = needed(window, beta, false_pass, n_win)
    x = rng.binomial(window, p, (streams, n_win))
    k = np.zeros(streams, int)
    gate = np.ones(streams, bool)
    done = np.full(streams, np.inf)
    for i in range(n_win):
        live = np.isinf(done)
        test = live & gate
        k += test
        passed = test & (x[:, i] >= need[np.maximum(k, 1) - 1])
        done[passed] = (i + 1) * window
        gate = x[:, i] > beta * window
    return done


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--window", type=int, nargs="+", default=[100, 200])
    ap.add_argument("--p", type=float, nargs="+", default=[0.8, 0.85, 0.87, 0.89, 0.9])
    ap.add_argument("--beta", type=float, default=0.8)
    ap.add_argument("--false-pass", type=float, default=0.01)
    ap.add_argument("--streams", type=int, default=2000)
    ap.add_argument("--max-episodes", type=int, default=100_000)
    a = ap.parse_args()
    print(f"beta {a.beta}, false_pass {a.false_pass}, {a.streams} streams of independent episodes")
    print("| window | p | needed at test 1 / 10 / 40 | passed within 2,000 | within 10,000 | "
          f"not within {a.max_episodes:,} | median episodes |")
    print("|---|---|---|---|---|---|---|")
    for w in a.window:
        need = needed(w, a.beta, a.false_pass, 40)
        for p in a.p:
            r = episodes_to_pass(p, w, a.beta, a.false_pass, a.streams, a.max_episodes)
            med = np.median(r)
            print(f"| {w} | {p:.2f} | {need[0]} / {need[9]} / {need[39]} | {np.mean(r <= 2000):.2f} "
                  f"| {np.mean(r <= 10000):.2f} | {np.mean(np.isinf(r)):.3f} | "
                  f"{'-' if np.isinf(med) else f'{med:,.0f}'} |")


if __name__ == "__main__":
    main()
