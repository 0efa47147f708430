"""Random replay windows for the agent tests: the keys and shapes Trainer's sampler gives, and
a small SAC config beside windows with the demonstrator's labels."""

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


def small_sac_and_labelled_batch(T=3, D=36, B=32, label_shape=None, **agent):
    """A small SAC AgentConfig (fields in `agent` added) and random_batch(B, T, D, seed=3) with
    uniform labels of shape (B,) + label_shape (default (T, 2): the demonstrator's action at
    each step; the trainer's sampler gives T + 1 rows, wider ones with agent.critic_priv)."""
    from ctsac_jax.config import AgentConfig

    base = AgentConfig(network="transformer", history=T, embed=16, heads=2, enc_layers=1,
                       dec_layers=1, dropout=0.0, critic_network="history_mlp",
                       critic_hidden=(32, 32), temperature="learned", alpha0=0.1, **agent)
    batch = random_batch(B, T, D, seed=3)
    shape = (B,) + tuple(label_shape or (T, 2))
    batch["label"] = jnp.asarray(np.random.default_rng(4).uniform(-1, 1, shape), jnp.float32)
    return base, batch
