"""Random replay windows for the agent tests: the keys and shapes Trainer's sampler gives."""

import jax.numpy as jnp
import numpy as np


def random_batch(B, T, D, seed=0, first_p=0.1):
    """B windows of T steps (T + 1 observations of D numbers); first_p: episode starts."""
    rng = np.random.default_rng(seed)
    return dict(obs=jnp.asarray(rng.uniform(size=(B, T + 1, D)), jnp.float32),
                first=jnp.asarray(rng.uniform(size=(B, T + 1)) < first_p),
                action=jnp.asarray(rng.uniform(-1, 1, (B, T, 2)), jnp.float32),
                reward=jnp.asarray(rng.normal(size=(B, T)), jnp.float32),
                term=jnp.asarray(rng.uniform(size=(B, T)) < 0.1),
                trunc=jnp.asarray(rng.uniform(size=(B, T)) < 0.05))
