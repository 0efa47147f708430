"""Seconds-long configuration for tests and CI (ours): tiny networks, an easy level 1 with
goals 1-2.5 m away, few robots."""

from ctsac_jax.config import AgentConfig, Config, CurriculumConfig, TrainConfig
from envs.config import EnvConfig


def get_config() -> Config:
    return Config(
        name="smoke",
        env=EnvConfig(worlds_per_level=1, pairs_per_world=16, goal_distance=(1.0, 2.5)),
        agent=AgentConfig(network="transformer", history=2, embed=16, heads=2, enc_layers=1,
                          dec_layers=1, dropout=0.0, batch_size=64),
        curriculum=CurriculumConfig(mode="review", window=50, min_episodes=20),
        train=TrainConfig(num_envs=16, replay_capacity=16 * 500, learning_starts=512,
                          total_env_steps=16 * 2 * 200, chunk_rounds=25, checkpoint_every=4),
    )
