"""Compact CTSAC for a GPU (ours): the paper's architecture at embedding 128, many robots."""

import dataclasses

from ctsac import get_config as paper


def get_config():
    c = paper()
    return c.replace(
        name="ctsac_compact",
        agent=dataclasses.replace(c.agent, embed=128, heads=8, compute_dtype="float32"),
        train=dataclasses.replace(c.train, num_envs=2048, replay_capacity=1_048_576,
                                  grad_steps=4, total_env_steps=200_000_000, max_minutes=9.0,
                                  chunk_rounds=50),
    )
