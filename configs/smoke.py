"""Seconds-to-minutes configuration for tests and CI (ours): the CPU config's learning settings
on an easy level 1 (goals 1-2.5 m away), a one-world-per-level bank, short chunks."""

import dataclasses

from cpu import get_config as cpu


def get_config():
    c = cpu()
    return c.replace(
        name="smoke",
        # (no path fields, no demonstrator and so no privileged critic: building a bank's fields
        # and driving its robots would cost each of the tests' many short runs seconds;
        # tests/test_expert.py and tests/test_privileged.py run them)
        # (the progress memory off: level 1's goals are 1-2.5 m away, and the tests' stored
        # numerics, tests/test_sweep.py's vmapped-equals-sequential included, predate it;
        # tests/test_env.py and tests/test_export.py test the memory itself)
        env=dataclasses.replace(c.env, worlds_per_level=1, pairs_per_world=16,
                                goal_distance=(1.0, 2.5), progress_path=False,
                                obs_progress_memory=False),
        agent=dataclasses.replace(c.agent, history=2, embed=16, heads=2, bc_weight=0.0,
                                  critic_priv="none"),
        curriculum=dataclasses.replace(c.curriculum, window=50, min_episodes=20),
        # Short chunks and an early start, so the tests' runs share one compiled chunk.
        train=dataclasses.replace(c.train, replay_capacity=16 * 500, learning_starts=64,
                                  expert_robots=0,
                                  total_env_steps=16 * 2 * 200, max_minutes=0.0,
                                  chunk_rounds=5, checkpoint_every=10),
    )
