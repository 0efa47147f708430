"""CTSAC at the paper's size (III-B, Fig. 5) for a GPU: embedding 1024, 2 encoder + 2 decoder
blocks, 8 heads, T = 10, periodic-review curriculum. Numbers from the paper carry their section;
the rest are the original code's values (SPEC 6) or ours, marked."""

from ctsac_jax.config import AgentConfig, Config, CurriculumConfig, TrainConfig
from envs.config import EnvConfig


def get_config() -> Config:
    return Config(
        name="ctsac",
        # (ours) 384 training worlds in the bank; the paper's reward (eq. 2-7): no progress
        # term. Start-goal distances and the goal-distance observation are ours (envs/worlds.py
        # LEVELS, EnvConfig.goal_dist_scale and goal_dist_clip): the paper gives neither.
        env=EnvConfig(worlds_per_level=64, lambda_progress=0.0),
        agent=AgentConfig(
            network="transformer", history=10, embed=1024, heads=8, enc_layers=2, dec_layers=2,
            ff_mult=4, dropout=0.1,
            lr=5e-4,  # III-B
            gamma=0.98,  # III-B
            batch_size=256,  # III-B
            temperature="eq8", alpha0=1.0, alpha_decay=1e-6,  # eq. 8
            compute_dtype="bfloat16",  # (ours) matrix products in bf16 on the GPU
        ),
        curriculum=CurriculumConfig(mode="review", window=100, min_episodes=30, beta=0.8,
                                    stop_rate=0.95,  # Algorithm 1 / eq. 9, original code
                                    # (ours, issue 17) Algorithm 1's rule with a sound
                                    # estimate: each fresh window of the stage's levels tested
                                    # once, exact binomial test, <= 1% chance per stage that
                                    # success at or below beta passes (curriculum.py)
                                    estimate="bound", false_pass=0.01, newest_level=False),
        train=TrainConfig(
            num_envs=256,  # (ours) robots; acting costs a Transformer pass per robot and step
            replay_capacity=262_144,  # paper 1e5, scaled with the robots (ours)
            update_every=2,  # III-B: one update round every 2 environment iterations
            grad_steps=1,
            learning_starts=2560,  # original code
            total_env_steps=20_000_000, max_minutes=28.0, chunk_rounds=100, checkpoint_every=5,
        ),
    )
