"""Ray casting against the Amanatides-Woo NumPy reference (exact grid traversal)."""

import jax
import jax.numpy as jnp
import numpy as np

from envs import lidar, numpy_ref, raycast


def _poses(bank, n, rng):
    w = rng.integers(bank.n_worlds, size=n)
    q = rng.integers(int(bank.pairs.shape[1]), size=n)
    p = np.asarray(bank.pairs)[w, q, :2] + rng.normal(0, 0.4, (n, 2))
    th = rng.uniform(-np.pi, np.pi, n)
    return w, np.asarray(jnp.asarray(p, jnp.float32), np.float64), th


def test_grid_ranges_match_exact_traversal(cfg, bank):
    rng = np.random.default_rng(0)
    G = cfg.grid_size
    ang = jnp.asarray(lidar.beam_angles(cfg.n_beams), jnp.float32)
    w, p, th = _poses(bank, 60, rng)
    f = jax.jit(jax.vmap(lambda b, o, t: raycast.cast_grid(
        bank.field.reshape(-1), b * G * G, G, cfg.cell_size, o, t + ang, cfg.max_range,
        cfg.raycast_iters, return_converged=True)))
    r, conv = f(jnp.asarray(w), jnp.asarray(p, jnp.float32), jnp.asarray(th, jnp.float32))
    r, conv = np.asarray(r), np.asarray(conv)
    assert conv.all(), "every ray terminates within the default iteration count"
    ambiguous = 0
    for i in range(len(w)):
        occ = np.asarray(bank.occ[w[i]])
        a = np.asarray(jnp.asarray(th[i], jnp.float32) + ang, np.float64)
        ref = numpy_ref.raycast_aw(occ, cfg.cell_size, p[i], a, cfg.max_range)
        for j in np.nonzero(np.abs(r[i] - ref) > cfg.cell_size)[0]:
            # A ray through a cell corner is ill-conditioned: accept the answer of a ray
            # turned by 1e-6 rad, and count how often that was needed.
            alt = [numpy_ref.raycast_aw(occ, cfg.cell_size, p[i], np.array([a[j] + d]),
                                        cfg.max_range)[0] for d in (-1e-6, 1e-6)]
            assert min(abs(x - r[i, j]) for x in alt) <= cfg.cell_size, (i, j, r[i, j], ref[j])
            ambiguous += 1
    assert ambiguous <= 2


def test_grid_ranges_are_exact_not_just_within_a_cell(cfg, bank):
    rng = np.random.default_rng(1)
    G = cfg.grid_size
    ang = jnp.asarray(lidar.beam_angles(90), jnp.float32)
    w, p, th = _poses(bank, 20, rng)
    for i in range(len(w)):
        r = raycast.cast_grid(bank.field.reshape(-1), int(w[i]) * G * G, G, cfg.cell_size,
                              jnp.asarray(p[i], jnp.float32), th[i] + ang, cfg.max_range, 32)
        a = np.asarray(jnp.asarray(th[i], jnp.float32) + ang, np.float64)
        ref = numpy_ref.raycast_aw(np.asarray(bank.occ[w[i]]), cfg.cell_size, p[i], a, 6.0)
        assert np.median(np.abs(np.asarray(r) - ref)) < 1e-3


def test_too_few_iterations_report_a_lower_bound(cfg, bank):
    G = cfg.grid_size
    ang = jnp.asarray(lidar.beam_angles(cfg.n_beams), jnp.float32)
    p = bank.pairs[0, 0, :2]
    full = raycast.cast_grid(bank.field.reshape(-1), 0, G, cfg.cell_size, p, ang, 6.0, 32)
    short, conv = raycast.cast_grid(bank.field.reshape(-1), 0, G, cfg.cell_size, p, ang, 6.0, 1,
                                    return_converged=True)
    assert not bool(conv.all())
    assert bool(jnp.all(short <= full + 1e-5))


def test_disc_ranges_match_reference():
    rng = np.random.default_rng(2)
    for _ in range(10):
        o = rng.uniform(0, 10, 2)
        c = rng.uniform(0, 10, (4, 2))
        rad = rng.uniform(0.2, 1.0, 4)
        ang = np.linspace(-np.pi, np.pi, 64, endpoint=False)
        ours = raycast.cast_discs(jnp.asarray(o, jnp.float32), jnp.asarray(ang, jnp.float32),
                                  jnp.asarray(c, jnp.float32), jnp.asarray(rad, jnp.float32),
                                  jnp.ones(4, bool), 6.0)
        ref = numpy_ref.raycast_discs(o, ang, c, rad, 6.0)
        np.testing.assert_allclose(np.asarray(ours), ref, atol=1e-4)
    off = raycast.cast_discs(jnp.zeros(2), jnp.zeros(1), jnp.ones((1, 2)), jnp.ones(1),
                             jnp.zeros(1, bool), 6.0)
    assert float(off[0]) == 6.0


def test_body_distance_matches_brute_force(cfg, bank):
    rng = np.random.default_rng(3)
    G = cfg.grid_size
    for _ in range(30):
        w = int(rng.integers(bank.n_worlds))
        occ = np.asarray(bank.occ[w])
        p = rng.uniform(0.3, cfg.arena_size - 0.3, 2)
        ref = numpy_ref.body_distance(occ, cfg.cell_size, p)
        ours = float(raycast.body_distance(bank.occ.reshape(-1), w * G * G, G, cfg.cell_size,
                                           jnp.asarray(p, jnp.float32), 4))
        if ref < 4 * cfg.cell_size:
            assert abs(ours - ref) < 1e-4
        else:
            assert ours >= 4 * cfg.cell_size - 1e-4


def test_fixed_step_peer_is_close(cfg, bank):
    rng = np.random.default_rng(4)
    G = cfg.grid_size
    ang = jnp.asarray(lidar.beam_angles(120), jnp.float32)
    w, p, th = _poses(bank, 10, rng)
    errs = []
    for i in range(len(w)):
        r = raycast.cast_fixed_step(bank.occ.reshape(-1), int(w[i]) * G * G, G, cfg.cell_size,
                                    jnp.asarray(p[i], jnp.float32), th[i] + ang, 6.0)
        a = np.asarray(jnp.asarray(th[i], jnp.float32) + ang, np.float64)
        errs.append(np.abs(np.asarray(r) - numpy_ref.raycast_aw(
            np.asarray(bank.occ[w[i]]), cfg.cell_size, p[i], a, 6.0)))
    assert np.median(np.concatenate(errs)) <= 0.05 + 1e-6
