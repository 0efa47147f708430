"""How far the shortest free path leads back away from the goal, training pairs against the six
test worlds (issue 24, docs/LEVEL3.md section 34): along each pair's shortest path (steepest
descent of its path field, envs/path_field.py, coarse cells) the straight distance to the goal,
and its excess over the closest approach so far, max over the path. A path that closes to 5 m
and must then climb back to 13 m has an excess of 8 m: a policy that reads
the goal's direction and a LiDAR scan has to drive 8 m away from where it was nearest.

    python scripts/goal_excess.py [--config cpu] [section.field=value ...]

The training bank is the one `python -m ctsac_jax.train` with the same config and overrides
builds (loaded from the bank store when it is there); the config needs env.progress_path."""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

_STEPS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]


def trace(field: np.ndarray, start, cc: float, unreachable: float) -> np.ndarray:
    """(n, 2) coarse cell centres (m) of the steepest-descent path from `start` (x, y in m) on
    `field` ((Gc, Gc) path distances, row = y), ending where no neighbour is lower (the goal's
    cell). It begins in the start's own cell, or in that cell's lowest neighbour where the
    start's cell is blocked."""
    Gc = field.shape[0]

    def lowest_neighbour(i, j):
        return min(((i + di, j + dj) for di, dj in _STEPS if 0 <= i + di < Gc and 0 <= j + dj < Gc),
                   key=lambda c: field[c])

    j, i = (np.clip(np.floor(np.asarray(start) / cc).astype(int), 0, Gc - 1))
    if field[i, j] >= unreachable:
        i, j = lowest_neighbour(i, j)
    cells = [(i, j)]
    for _ in range(Gc * Gc):
        ni, nj = lowest_neighbour(i, j)
        if field[ni, nj] >= field[i, j]:
            break
        i, j = ni, nj
        cells.append((i, j))
    c = np.asarray(cells, np.float64)
    return np.stack([(c[:, 1] + 0.5) * cc, (c[:, 0] + 0.5) * cc], 1)


def excess(path_xy: np.ndarray, start, goal) -> float:
    """Max over the path of (straight distance to the goal) - (its minimum so far), in m."""
    pts = np.concatenate([np.asarray(start, np.float64)[None], path_xy])
    d = np.linalg.norm(pts - np.asarray(goal, np.float64), axis=1)
    return float(np.max(d - np.minimum.accumulate(d)))


def bank_excess(bank, fields, cfg_env) -> list:
    """Per world, an (n_pairs,) array of each stored pair's excess (m)."""
    from envs import path_field

    cc = path_field.coarse_cell(cfg_env)
    out = []
    for w in range(bank.n_worlds):
        n = int(bank.n_pairs[w])
        pairs = np.asarray(bank.pairs[w, :n])
        out.append(np.asarray([excess(trace(fields[w, p], pairs[p, :2], cc, path_field.UNREACHABLE),
                                      pairs[p, :2], pairs[p, 2:]) for p in range(n)]))
    return out


def main(argv=None):
    from detour_ratio import by_level, training_bank
    from envs import path_field
    from envs.test_worlds import TEST_WORLD_NAMES, build_test_bank

    cfg, bank = training_bank("goal_excess", __doc__, argv)
    print("| level | pairs | excess median (m) | p90 | p99 | max | > 2 m | > 4 m | > 6 m |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for L, e in by_level(bank, bank_excess(bank, np.asarray(bank.goal_path), cfg.env)):
        q = np.quantile(e, [0.5, 0.9, 0.99])
        print(f"| {L} | {len(e)} | {q[0]:.2f} | {q[1]:.2f} | {q[2]:.2f} | {e.max():.2f} | "
              f"{np.mean(e > 2):.3f} | {np.mean(e > 4):.3f} | {np.mean(e > 6):.3f} |")
    tb = build_test_bank(cfg.env)
    te = bank_excess(tb, np.asarray(path_field.bank_fields(tb, cfg.env)), cfg.env)
    print("\n| test world | excess (m) |\n|---|---|")
    for i, e in enumerate(te):
        print(f"| {TEST_WORLD_NAMES[i]} | {e[0]:.2f} |")


if __name__ == "__main__":
    main()
