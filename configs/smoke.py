"""Seconds-to-minutes configuration for tests and CI (ours): the CPU config's learning settings
on an easy level 1 (goals 1-2.5 m away), a one-world-per-level bank, short chunks."""

import dataclasses

from cpu import get_config as cpu


def get_config():
    c = cpu()
    return c.replace(
        name="smoke",
        env=dataclasses.replace(c.env, worlds_per_level=1, pairs_per_world=16,
                                goal_distance=(1.0, 2.5)),
        agent=dataclasses.replace(c.agent, history=2),
        curriculum=dataclasses.replace(c.curriculum, window=50, min_episodes=20),
        # Short chunks and an early start, so the tests' runs share one compiled chunk.
        train=dataclasses.replace(c.train, replay_capacity=16 * 500, learning_starts=64,
                                  total_env_steps=16 * 2 * 200, max_minutes=0.0,
                                  chunk_rounds=5, checkpoint_every=10),
    )
