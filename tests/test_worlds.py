"""World generation: free, clear, reachable starts and goals; fields consistent with the grid."""

from collections import deque

import numpy as np
import pytest

from envs import grid
from envs.worlds import LEVELS


def _clearance_np(occ, cell):
    """Distance from each cell centre to the nearest occupied square, by brute force."""
    iy, ix = np.nonzero(occ)
    c = (np.arange(occ.shape[0]) + 0.5) * cell
    out = np.empty(occ.shape)
    for r in range(occ.shape[0]):
        ex = np.maximum(np.maximum(ix[None] * cell - c[:, None], c[:, None] - (ix[None] + 1) * cell), 0)
        ey = np.maximum(np.maximum(iy * cell - c[r], c[r] - (iy + 1) * cell), 0)[None]
        out[r] = np.sqrt(ex ** 2 + ey ** 2).min(axis=1)
    return out


def _reachable(trav, a, b):
    seen = np.zeros_like(trav)
    q = deque([a])
    seen[a] = True
    while q:
        y, x = q.popleft()
        if (y, x) == b:
            return True
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (y + dy, x + dx)
            if 0 <= n[0] < trav.shape[0] and 0 <= n[1] < trav.shape[1] and trav[n] and not seen[n]:
                seen[n] = True
                q.append(n)
    return False


def test_six_levels_with_rising_difficulty():
    assert len(LEVELS) == 6
    assert LEVELS[2].walls and LEVELS[3].traps and LEVELS[4].dynamic[1] > 0
    assert LEVELS[5].blocker > 0 and LEVELS[5].traps and LEVELS[5].walls


@pytest.mark.parametrize("world", [0, 3, 5, 7, 9, 11])
def test_pairs_are_free_clear_apart_and_reachable(cfg, bank, world):
    occ = np.asarray(bank.occ[world]).astype(bool)
    cell = cfg.cell_size
    clear = _clearance_np(occ, cell)
    trav = clear >= cfg.robot_radius + 0.5 * cell
    level = int(np.searchsorted(np.asarray(bank.level_start), world, side="right")) - 1
    lo, hi = LEVELS[level].pair_dist
    n = int(bank.n_pairs[world])
    assert n >= 1
    for sx, sy, gx, gy in np.asarray(bank.pairs[world, : min(n, 3)]):
        s, g = (int(sy / cell), int(sx / cell)), (int(gy / cell), int(gx / cell))
        assert clear[s] >= cfg.robot_radius + cfg.clearance - 1e-6
        assert clear[g] >= cfg.robot_radius + cfg.clearance - 1e-6
        assert lo <= np.hypot(gx - sx, gy - sy) <= hi
        assert _reachable(trav, s, g)


def test_packed_field_is_a_lower_bound_and_runs_are_exact(cfg, bank):
    occ = np.asarray(bank.occ[4]).astype(bool)
    words = np.asarray(bank.field[4]).astype(np.int64)
    clear = _clearance_np(occ, cfg.cell_size)
    packed_clear = (words & 255) * cfg.cell_size / 4
    assert np.all(packed_clear <= clear + 1e-9)
    assert np.all(((words >> 8) & 63)[occ] == 0)
    # +x run: free cells from each cell (inclusive) until the first occupied one, capped at 63.
    for y in (10, 77, 150):
        for x in (3, 50, 120):
            run = 0
            while x + run < occ.shape[1] and not occ[y, x + run] and run < 63:
                run += 1
            assert (words[y, x] >> 8) & 63 == run


def test_components_finds_the_largest_region():
    import jax.numpy as jnp

    m = np.zeros((10, 10), bool)
    m[:, :3] = True  # 30 cells
    m[:, 5:] = True  # 50 cells
    big = np.asarray(grid.largest_component(jnp.asarray(m)))
    assert big.sum() == 50 and big[:, 5:].all()


def test_test_worlds_have_fixed_reachable_start_and_goal(cfg, test_bank):
    assert test_bank.n_worlds == 6
    cell = cfg.cell_size
    for w in range(6):
        occ = np.asarray(test_bank.occ[w]).astype(bool)
        clear = _clearance_np(occ, cell)
        trav = clear >= cfg.robot_radius + 0.5 * cell
        pairs = np.asarray(test_bank.pairs[w])
        assert int(test_bank.n_pairs[w]) == 1 and np.all(pairs == pairs[0])
        sx, sy, gx, gy = pairs[0]
        assert _reachable(trav, (int(sy / cell), int(sx / cell)), (int(gy / cell), int(gx / cell)))
        assert np.isfinite(float(test_bank.heading[w]))


def test_new_key_gives_new_layouts(cfg):
    import jax

    from envs.worlds import generate_level

    a = generate_level(jax.random.PRNGKey(1), 1, cfg, 1)["occ"]
    b = generate_level(jax.random.PRNGKey(2), 1, cfg, 1)["occ"]
    assert not np.array_equal(np.asarray(a), np.asarray(b))
