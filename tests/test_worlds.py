"""World generation: free, clear, reachable starts and goals; fields consistent with the grid."""

import math
import os
from collections import deque

import jax
import numpy as np
import pytest

from envs import grid, numpy_ref, worlds
from envs.config import EnvConfig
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


def _component(mask, a):
    """The cells 4-connected to `a` within `mask`, by breadth-first search."""
    seen = np.zeros(mask.shape, bool)
    q = deque([a])
    seen[a] = True
    while q:
        y, x = q.popleft()
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (y + dy, x + dx)
            if 0 <= n[0] < mask.shape[0] and 0 <= n[1] < mask.shape[1] and mask[n] and not seen[n]:
                seen[n] = True
                q.append(n)
    return seen


def _reachable(trav, a, b):
    return bool(_component(trav, a)[b])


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


def _largest_component_np(mask):
    """The largest 4-connected region of `mask` (components by breadth-first search)."""
    left, best = mask.copy(), np.zeros(mask.shape, bool)
    while left.any():
        comp = _component(mask, tuple(np.argwhere(left)[0]))
        left &= ~comp
        best = comp if comp.sum() > best.sum() else best
    return best


def test_start_candidates_against_numpy():
    """The cells a start or goal may take (worlds' pairs, detour starts): the body clearance
    (centre distance to the nearest occupied centre less half a cell's diagonal) in the
    largest region the body reaches (clearance >= robot radius + half a cell), kept
    `clearance` clear. A room behind a 7-cell slot (body clearance 0.33 m in its middle: open
    at 0.25 + 0.05, shut at 0.25 + 0.1) joins the big room; a closed room does not."""
    import jax.numpy as jnp

    cell, r, extra = 0.1, 0.25, 0.1
    occ = np.zeros((40, 40), bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    occ[:, 12] = True
    occ[8:15, 12] = False  # the slot into the room x < 12, y < 27
    occ[27, :13] = True  # closes the room x < 12, y > 27
    occ[20, 13:30] = True  # a wall into the big room: cells beside it lose their clearance
    clear, cand = (np.asarray(a) for a in grid.start_candidates(jnp.asarray(occ), cell, r, extra))
    iy, ix = np.nonzero(occ)
    d = np.sqrt((np.arange(40)[:, None, None] - iy) ** 2
                + (np.arange(40)[None, :, None] - ix) ** 2).min(-1)
    ref_clear = np.where(occ, 0.0, np.maximum(d * cell - cell * np.sqrt(0.5), 0.0))
    np.testing.assert_allclose(clear, ref_clear, atol=1e-5)
    ref = _largest_component_np(ref_clear >= r + 0.5 * cell) & (ref_clear >= r + extra)
    assert ref[:27, :12].any() and not ref[28:, :12].any() and ref[:, 13:].sum() > 100
    np.testing.assert_array_equal(cand, ref)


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


def _empty_arena_distances(cfg, pair_dist, keys=4):
    """Stored pair distances of finish_world on the walled, empty 20 m arena."""
    import jax
    import jax.numpy as jnp

    from envs.worlds import finish_world

    occ = grid.border_mask(cfg.grid_size, 2)
    fin = jax.jit(lambda k, o: finish_world(k, cfg, o, jnp.zeros((0, 4)), pair_dist))
    out = []
    for i in range(keys):
        w = fin(jax.random.PRNGKey(i), occ)
        p = np.asarray(w["pairs"][: int(w["n_pairs"])])
        assert int(w["n_pairs"]) == cfg.pairs_per_world, "every slot holds a pair"
        out.append(np.hypot(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]))
    return np.concatenate(out)


def test_pairs_spread_evenly_over_the_range_as_far_as_the_world_reaches():
    """Pairs are drawn by distance, not as two uniform points (whose distance in a 20 m arena
    has a median near 9.6 m and rarely exceeds 20 m): on the empty arena an open-ended range
    from 2 m is covered evenly up to the corner-to-corner reach (about 26 m, starts and goals
    0.55 m clear of the walls), past the observation's clip; a short range fills every slot."""
    from envs.config import EnvConfig

    cfg = EnvConfig(pairs_per_world=32)
    d = _empty_arena_distances(cfg, (2.0, np.inf))
    reach = np.hypot(20 - 2 * (0.2 + 0.55), 20 - 2 * (0.2 + 0.55))
    assert d.min() >= 2.0 and d.max() <= reach + 0.1
    assert d.max() >= cfg.goal_dist_clip, "training shows goals at the observation's clip"
    q = np.quantile(d, [0.25, 0.5, 0.75])
    even = 2.0 + (reach - 2.0) * np.array([0.25, 0.5, 0.75])
    assert np.all(np.abs(q - even) < 2.0), (q, even)
    assert (d >= 20.0).mean() > 0.12
    short = _empty_arena_distances(cfg, (1.5, 5.0), keys=1)
    assert short.min() >= 1.5 and short.max() <= 5.0


def test_later_levels_reach_across_the_arena_early_ones_stay_short(bank):
    """Levels 1-3 keep their goals within 16 m (1-2 as before); levels 4-6 reach past the test
    worlds' 14-23 m, 5 and 6 without an upper bound."""
    assert [LEVELS[i].pair_dist[1] for i in range(3)] == [5.0, 10.0, 16.0]
    assert LEVELS[3].pair_dist[1] >= 22.0
    assert np.isinf(LEVELS[4].pair_dist[1]) and np.isinf(LEVELS[5].pair_dist[1])
    pairs, n = np.asarray(bank.pairs), np.asarray(bank.n_pairs)
    s0, s1 = int(bank.level_start[4]), int(bank.level_start[5] + bank.level_count[5])
    d = np.concatenate([np.hypot(*(pairs[w, :n[w], 2:] - pairs[w, :n[w], :2]).T)
                        for w in range(s0, s1)])  # levels 5 and 6: 4 worlds, 32 pairs
    assert d.max() > 20.0 and (d >= 14.0).mean() > 0.3, np.sort(d)  # until ccf13c3: <= 18 m


def test_goal_observation_covers_any_goal_in_the_arena():
    """Any goal in a 20 x 20 m world (up to its 28.3 m diagonal) reads within [0, 1], and the
    farthest read the same as the clip distance, which training reaches (test above)."""
    from envs import numpy_ref
    from envs.config import EnvConfig

    cfg = EnvConfig()
    far = numpy_ref.goal_features(cfg, (0.0, 0.0), 0.0, (20.0, 20.0))[0]
    at_clip = numpy_ref.goal_features(cfg, (0.0, 0.0), 0.0, (cfg.goal_dist_clip, 0.0))[0]
    assert far == at_clip == 1.0
    assert cfg.goal_dist_clip <= np.hypot(20 - 1.5, 20 - 1.5)


def test_pair_distance_picture(cfg, bank, tmp_path):
    """`python -m envs.render --pair-distances` writes the histogram and its figures: every
    level's pairs within its range, the six test worlds' distances as the layouts give them."""
    import json

    from envs.render import pair_distances

    out, stats, tests = pair_distances(str(tmp_path / "pairs.png"), cfg=cfg, bank=bank)
    assert (tmp_path / "pairs.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "pairs.json").read_text())
    assert saved["levels"] == stats and len(stats) == 6
    for r, spec in zip(stats, LEVELS):
        assert spec.pair_dist[0] <= r["min"] <= r["max"] <= spec.pair_dist[1]
        assert r["pairs"] == int(np.asarray(bank.n_pairs)[
            int(bank.level_start[r["level"] - 1]):][:int(bank.level_count[r["level"] - 1])].sum())
    np.testing.assert_allclose(list(tests.values()), [22.63, 21.26, 14.0, 19.80, 17.89, 21.92],
                               atol=0.01)


def test_test_worlds_moving_discs_start_where_they_did(test_bank):
    """The pair sampler draws its own randomness apart from the candidate cells, whose first
    ones are where dynamic discs start: T5's and T6's moving discs start where they did at
    ccf13c3, so test figures stay comparable across the change of the training pairs."""
    t5 = [[10.25, 10.25], [1.05, 11.15], [17.45, 16.35], [2.75, 8.55], [19.15, 17.05], [9.85, 5.75]]
    t6 = [[11.55, 11.15], [1.05, 11.15], [2.75, 8.55], [13.45, 18.35], [3.15, 6.05], [12.45, 4.75]]
    spawn = np.asarray(test_bank.spawn)
    np.testing.assert_allclose(spawn[4, :6], t5, atol=1e-4)
    np.testing.assert_allclose(spawn[5, :6], t6, atol=1e-4)


def _serpentine_walls_np(occ, cell):
    """The serpentine walls NumPy finds in an occupancy grid: [(axis, line index, the free
    runs of that line as (first cell, end cell))], for lines across the arena at least 80 %
    occupied inside the border (axis 0: a row, a horizontal wall); one line per wall."""
    occ = np.asarray(occ, bool)
    b = max(1, int(round(0.2 / cell)))  # the border wall's cells
    out = []
    for axis, grid_ in ((0, occ), (1, occ.T)):
        inner = grid_[:, b:-b]
        full = np.nonzero(inner.mean(1) >= 0.8)[0]
        full = full[(full >= b) & (full < grid_.shape[0] - b)]
        groups = np.split(full, np.nonzero(np.diff(full) > 1)[0] + 1) if len(full) else []
        for grp in groups:
            line = inner[grp[len(grp) // 2]]
            edges = np.diff(np.concatenate([[1], line.astype(int), [1]]))
            runs = list(zip(np.nonzero(edges == -1)[0] + b, np.nonzero(edges == 1)[0] + b))
            out.append((axis, int(grp[len(grp) // 2]), runs))
    return out


def _serpentine_worlds(cfg_s, level, n, key=0):
    import jax

    from envs.worlds import generate_level

    return generate_level(jax.random.PRNGKey(key), level, cfg_s, n)


def test_serpentine_worlds_against_numpy(cfg):
    """env.serpentine_share = 1: every world of the level has two walls across the arena, each
    with a single 0.8-1.2 m gap centred 1.5-4 m from an edge, the two gaps at opposite ends, so
    that the free path from the first corridor to the third (NumPy BFS on the body's cells)
    runs the length of the middle one although the walls lie at most 8.7 m apart."""
    from envs.worlds import SERPENTINE_END

    c, S = cfg.cell_size, cfg.arena_size
    cfg_s = cfg.replace(serpentine_share=1.0, serpentine_levels=(6,))
    part = _serpentine_worlds(cfg_s, 5, 4)
    for w in range(4):
        occ = np.asarray(part["occ"][w], bool)
        walls = _serpentine_walls_np(occ, c)
        assert len(walls) == 2 and walls[0][0] == walls[1][0], f"world {w}: {walls}"
        ends = []
        for _, _, runs in walls:
            assert len(runs) == 1, f"world {w}: one gap a wall, got {runs}"
            a, e = runs[0]
            assert 0.8 - 2 * c <= (e - a) * c <= 1.2 + 2 * c
            centre = (a + e) / 2 * c
            assert min(centre, S - centre) <= SERPENTINE_END[1] + c
            assert min(centre, S - centre) >= SERPENTINE_END[0] - c
            ends.append(centre > S / 2)
        assert ends[0] != ends[1], f"world {w}: both gaps at one end"
        # The body's cells; the corridors beyond the two walls; the path between them.
        axis, lines = walls[0][0], sorted(wl[1] for wl in walls)
        assert (lines[1] - lines[0]) * c <= S / 3 + 2.0 + c
        trav = grid_body_free = np.asarray(grid.body_clearance(occ, c)) > cfg.robot_radius
        if axis == 1:
            trav = grid_body_free.T
        mid = trav.shape[1] // 2
        a = (lines[0] - 12, mid)
        while not trav[a]:  # a free cell of the first corridor (boxes may cover the middle)
            a = (a[0], a[1] + 1)
        dist = _bfs_steps(trav, a)
        beyond = dist[lines[1] + 4:]
        reach = beyond[beyond >= 0]
        if reach.size:  # boxes may close a gap: then the far corridor is not reached at all
            assert reach.min() * c >= S - 2 * SERPENTINE_END[1] - 2.0, (w, reach.min() * c)


def _bfs_steps(mask, a):
    """4-connected steps from `a` to every cell of `mask` (-1: unreached)."""
    dist = np.full(mask.shape, -1)
    dist[a] = 0
    q = deque([a])
    while q:
        y, x = q.popleft()
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (y + dy, x + dx)
            if 0 <= n[0] < mask.shape[0] and 0 <= n[1] < mask.shape[1] and mask[n] and dist[n] < 0:
                dist[n] = dist[y, x] + 1
                q.append(n)
    return dist


def test_serpentine_share_leaves_other_worlds_and_levels_as_they_were(cfg):
    """With env.serpentine_share = 0.5 in level 6, each world is either the world the level
    draws without the option, array for array, or a serpentine one (two walls, one gap each,
    as NumPy finds them); both occur. A level not listed is unchanged bit for bit."""
    n = 8
    plain = _serpentine_worlds(cfg, 5, n)
    half = _serpentine_worlds(cfg.replace(serpentine_share=0.5, serpentine_levels=(6,)), 5, n)
    same = [all(np.array_equal(np.asarray(plain[k][w]), np.asarray(half[k][w])) for k in plain)
            for w in range(n)]
    for w in range(n):
        if not same[w]:
            walls = _serpentine_walls_np(half["occ"][w], cfg.cell_size)
            assert len(walls) == 2 and all(len(r) == 1 for _, _, r in walls), (w, walls)
    assert 0 < sum(same) < n, same
    other = _serpentine_worlds(cfg.replace(serpentine_share=1.0, serpentine_levels=(6,)), 2, 2)
    base = _serpentine_worlds(cfg, 2, 2)
    assert all(np.array_equal(np.asarray(base[k]), np.asarray(other[k])) for k in base)


def test_layouts_are_those_of_201ddbe():
    """Every level's shapes, plain and serpentine, for four keys each, as 201ddbe drew them
    (tests/data/layouts_201ddbe.npz, written by that commit's envs/worlds.py): the wall and gap
    rows now built by _wall_rows / _gap_rows for both changed nothing (bit for bit on the
    machine that wrote the file; 1e-6 here, as another host's sin and cos may round
    differently). A deliberate change of the layouts rewrites the file."""
    ref = np.load(os.path.join(os.path.dirname(__file__), "data", "layouts_201ddbe.npz"))
    cfg = EnvConfig()
    seen = 0
    for li, spec in enumerate(worlds.LEVELS):
        for sp in (0.0, 0.5):
            got = jax.vmap(lambda k: worlds._layout(k, spec, cfg, sp))(
                jax.random.split(jax.random.PRNGKey(li), 4))
            assert got[6] is None  # no dead-end pairs at deadend_share 0
            for j, a in enumerate(got[:6]):
                want = ref[f"L{li + 1}_s{sp}_{j}"]
                assert np.asarray(a).shape == want.shape
                np.testing.assert_allclose(np.asarray(a), want, rtol=0, atol=1e-6)
                seen += 1
    assert seen == len(ref.files) == 72


def _free_ray(occ, c, a, angle, reach):
    """Metres from `a` along `angle` before the first occupied cell, at most `reach`."""
    step = np.array([math.cos(angle), math.sin(angle)])
    for t in np.arange(0.0, reach, c / 2):
        j, i = ((a + step * t) / c).astype(int)
        if not (0 <= i < occ.shape[0] and 0 <= j < occ.shape[1]) or occ[i, j]:
            return t
    return reach


def _retreats(w, cfg_d, last):
    """Per world, the last `last` valid pairs' retreat from their closest approach to the goal
    along the shortest path (scripts/goal_excess.py on NumPy's Dijkstra), and whether from the
    start a free ray of the LiDAR's range points within 45 degrees of the goal."""
    import goal_excess
    from envs import path_field

    cc = path_field.coarse_cell(cfg_d)
    out = []
    for i in range(w["occ"].shape[0]):
        n = int(w["n_pairs"][i])
        occ = np.asarray(w["occ"][i], bool)
        free = numpy_ref.coarse_free(np.asarray(w["field"][i]), cfg_d.cell_size,
                                     cfg_d.robot_radius, int(round(cc / cfg_d.cell_size)))
        row = []
        for p in np.asarray(w["pairs"][i, max(0, n - last):n], np.float64):
            fld = numpy_ref.path_distance(free, p[2:], cc)
            fld = np.where(np.isfinite(fld), fld, 1e6)
            ex = goal_excess.excess(goal_excess.trace(fld, p[:2], cc, 1e6), p[:2], p[2:])
            to_goal = math.atan2(p[3] - p[1], p[2] - p[0])
            blind = max(_free_ray(occ, cfg_d.cell_size, p[:2], to_goal + da, cfg_d.max_range)
                        for da in np.radians(np.arange(-45, 46, 5))) >= cfg_d.max_range
            row.append((ex, blind))
        out.append(row)
    return out


def test_deadend_worlds_against_numpy(cfg):
    """env.deadend_share = 1 in level 6: the last DEADEND_PAIRS pairs of most worlds start in
    a pocket whose way out leads away from the goal (the shortest path's retreat from its
    closest approach, NumPy Dijkstra, at least POCKET_IN's lower end, where the level's own
    pairs almost never retreat), and from such a start the LiDAR's 6 m shows no closed end
    towards the goal (a free ray of its full range within 45 degrees of it) in most pairs:
    the pocket is deeper than the scan reaches."""
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "scripts"))
    from envs.worlds import DEADEND_PAIRS, POCKET_IN

    cfg_d = cfg.replace(deadend_share=1.0, deadend_levels=(6,))
    dead = _retreats(_serpentine_worlds(cfg_d, 5, 8, key=5), cfg_d, DEADEND_PAIRS)
    plain = _retreats(_serpentine_worlds(cfg, 5, 8, key=5), cfg, DEADEND_PAIRS)
    back = lambda rows: [sum(ex >= POCKET_IN[0] for ex, _ in r) for r in rows]  # noqa: E731
    assert sum(b >= DEADEND_PAIRS // 2 for b in back(dead)) >= 6, back(dead)
    assert sum(back(plain)) <= 8, back(plain)
    pocket = [bl for r in dead for ex, bl in r if ex >= POCKET_IN[0]]
    assert np.mean(pocket) >= 0.6, (np.mean(pocket), len(pocket))


def test_deadend_share_leaves_other_worlds_and_levels_as_they_were(cfg):
    """With env.deadend_share = 0.5 in level 6 each world is either the one the level draws
    without it or has a pocket, and both kinds occur; level 5 is untouched at share 1."""
    n = 8
    plain = _serpentine_worlds(cfg, 5, n)
    half = _serpentine_worlds(cfg.replace(deadend_share=0.5, deadend_levels=(6,)), 5, n)
    same = [all(np.array_equal(np.asarray(plain[k][w]), np.asarray(half[k][w])) for k in plain)
            for w in range(n)]
    assert 0 < sum(same) < n, same
    other = _serpentine_worlds(cfg.replace(deadend_share=1.0, deadend_levels=(6,)), 4, 2)
    base = _serpentine_worlds(cfg, 4, 2)
    assert all(np.array_equal(np.asarray(base[k]), np.asarray(other[k])) for k in base)
