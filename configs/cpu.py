"""CTSAC sized for a 2-core CPU (ours), what `python -m ctsac_jax.train` runs there: the paper's
Transformer architecture at embedding 16 (1 + 1 blocks, 2 heads, T = 3), 16 robots, two updates
per round, and the learning settings of configs/ctsac_compact.py (learned temperature, faster
V-target update, lambda4 = 2). Measured on this machine: level 1 passes the curriculum's 0.8
success window after about 6 minutes (docs/BENCHMARKS.md)."""

from ctsac_jax.config import AgentConfig, Config, CurriculumConfig, TrainConfig
from envs.config import EnvConfig


def get_config() -> Config:
    return Config(
        name="ctsac_cpu",
        env=EnvConfig(worlds_per_level=8, lambda4=2.0),
        agent=AgentConfig(network="transformer", history=3, embed=16, heads=2, enc_layers=1,
                          dec_layers=1, dropout=0.0, batch_size=64, temperature="learned",
                          alpha0=0.2, tau=0.05, target_every=1, policy_every=1),
        curriculum=CurriculumConfig(mode="review"),
        train=TrainConfig(num_envs=16, replay_capacity=32_000, grad_steps=2,
                          learning_starts=2560, total_env_steps=50_000_000, max_minutes=9.0,
                          chunk_rounds=50, checkpoint_every=10),
    )
