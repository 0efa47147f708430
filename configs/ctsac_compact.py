"""Compact CTSAC for a GPU (ours): the paper's architecture at embedding 128 with many robots,
and the changes that made it learn in minutes (see docs/BENCHMARKS.md, CPU learning runs):
the learned temperature instead of eq. 8 (with the paper's alpha0 = 1 the entropy bonus keeps
the policy near uniform), a faster V-target update, and lambda4 = 2 (the original 0.2 leaves
the goal pull too weak to learn homing within minutes)."""

import dataclasses

from ctsac import get_config as paper


def get_config():
    c = paper()
    return c.replace(
        name="ctsac_compact",
        env=dataclasses.replace(c.env, lambda4=2.0),
        agent=dataclasses.replace(c.agent, embed=128, heads=8, compute_dtype="float32",
                                  temperature="learned", alpha0=0.2, tau=0.05, target_every=1,
                                  policy_every=1),
        train=dataclasses.replace(c.train, num_envs=1024, replay_capacity=1_048_576,
                                  grad_steps=4, total_env_steps=200_000_000, max_minutes=9.0,
                                  chunk_rounds=25, checkpoint_every=1000),
    )
