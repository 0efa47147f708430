"""Confidence intervals for the evaluation: Wilson for rates, bootstrap for times."""

from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95):
    """(rate, lo, hi) of k successes in n trials."""
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # At k = 0 and k = n the bounds are exactly 0 and 1; rounding would leave 1 - 1e-16.
    lo = 0.0 if k == 0 else max(0.0, c - h)
    hi = 1.0 if k == n else min(1.0, c + h)
    return p, lo, hi


def bootstrap_mean(x, n_boot: int = 2000, seed: int = 0):
    """(mean, lo, hi) with a 95% percentile bootstrap; NaNs when x is empty."""
    x = np.asarray(x, float)
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(x, (n_boot, len(x)), replace=True).mean(1)
    return float(x.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def set_with_ci(times, successes: int, n: int, n_boot: int = 2000, seed: int = 0):
    """SET = mean time-to-goal of the successful runs / SR, with a bootstrap CI over runs."""
    times = np.asarray(times, float)
    if successes == 0:
        return float("nan"), float("nan"), float("nan")
    value = times.mean() / (successes / n)
    rng = np.random.default_rng(seed)
    ok = np.concatenate([np.ones(successes, bool), np.zeros(n - successes, bool)])
    t_all = np.concatenate([times, np.zeros(n - successes)])
    vals = []
    for _ in range(n_boot):
        i = rng.integers(0, n, n)
        s = ok[i].sum()
        if s:
            vals.append(t_all[i][ok[i]].mean() / (s / n))
    return float(value), float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5))
