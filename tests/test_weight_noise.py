"""scripts/weight_noise.py perturb: each floating array moved by scale x its own std, elementwise
Gaussian; scale 0 is the identity; integer and scalar leaves stay."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "scripts"))

import weight_noise  # noqa: E402


def test_perturb_scales_with_each_arrays_std():
    import jax
    import jax.numpy as jnp

    params = {"w": 3.0 * jax.random.normal(jax.random.PRNGKey(1), (400, 300)),
              "b": 0.01 * jax.random.normal(jax.random.PRNGKey(2), (20000,)),
              "n": jnp.arange(5), "s": jnp.float32(2.0)}
    same = weight_noise.perturb(params, jax.random.PRNGKey(0), 0.0)
    assert all(np.array_equal(np.asarray(same[k]), np.asarray(params[k])) for k in params)
    p = weight_noise.perturb(params, jax.random.PRNGKey(0), 0.05)
    for k in ("w", "b"):
        rel = float(jnp.std(p[k] - params[k]) / jnp.std(params[k]))
        assert abs(rel - 0.05) < 0.002, (k, rel)
        assert abs(float(jnp.mean(p[k] - params[k]))) < 0.05 * float(jnp.std(params[k])) * 0.05
    assert np.array_equal(np.asarray(p["n"]), np.arange(5)) and float(p["s"]) == 2.0
    q = weight_noise.perturb(params, jax.random.PRNGKey(1), 0.05)
    assert not np.array_equal(np.asarray(p["w"]), np.asarray(q["w"]))  # the key draws


def test_relative_diff_reads_the_perturbation_back():
    import jax

    params = {"w": jax.random.normal(jax.random.PRNGKey(1), (300, 300)), "n": jax.numpy.arange(3)}
    p = weight_noise.perturb(params, jax.random.PRNGKey(0), 0.05)
    (r,) = weight_noise.relative_diff(params, p)
    assert abs(r - 0.05) < 0.002
