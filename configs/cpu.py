"""CTSAC sized for a 2-core CPU (ours): a small Transformer (embedding 32, 1 + 1 blocks, T 4)
and 32 robots, so that `python -m ctsac_jax.train` learns level 1 within minutes."""

from ctsac_jax.config import AgentConfig, Config, CurriculumConfig, TrainConfig
from envs.config import EnvConfig


def get_config() -> Config:
    return Config(
        name="ctsac_cpu",
        env=EnvConfig(worlds_per_level=8),
        agent=AgentConfig(network="transformer", history=4, embed=32, heads=4, enc_layers=1,
                          dec_layers=1, dropout=0.0, batch_size=128),
        curriculum=CurriculumConfig(mode="review"),
        train=TrainConfig(num_envs=32, replay_capacity=64_000, learning_starts=2560,
                          total_env_steps=50_000_000, max_minutes=8.0, chunk_rounds=50,
                          checkpoint_every=10),
    )
