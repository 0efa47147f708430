"""CTSAC sized for a 2-core CPU (ours), what `python -m ctsac_jax.train` runs there: the paper's
Transformer actor at embedding 16 (1 + 1 blocks, 2 heads, T = 3), 16 robots, and the learning
settings of configs/ctsac_gpu.py scaled down (LayerNorm history-MLP critics, learned
temperature, faster V-target update, lambda4 = 2, the progress term 5 per metre, one update of
128 windows per iteration: replay ratio 8). Measured on this machine: docs/BENCHMARKS.md, "The
default command" (the progress term, two seeds, 2026-12-16: stage 3 after 189k-216k env steps
instead of 272k-286k; level 3 stays at 0.3-0.55 with or without it)."""

from ctsac_jax.config import AgentConfig, Config, CurriculumConfig, TrainConfig
from envs.config import EnvConfig


def get_config() -> Config:
    return Config(
        name="ctsac_cpu",
        env=EnvConfig(worlds_per_level=8, lambda4=2.0, lambda_progress=5.0),
        agent=AgentConfig(network="transformer", history=3, embed=16, heads=2, enc_layers=1,
                          dec_layers=1, dropout=0.0, critic_network="history_mlp",
                          critic_hidden=(256, 256), batch_size=128, lr=1e-3,
                          temperature="learned", alpha0=0.1, tau=0.05, target_every=1,
                          policy_every=1),
        curriculum=CurriculumConfig(mode="review"),
        train=TrainConfig(num_envs=16, replay_capacity=64_000, update_every=1, grad_steps=1,
                          learning_starts=2560, total_env_steps=50_000_000, max_minutes=9.0,
                          chunk_rounds=100, checkpoint_every=10,
                          # validation off: one pass (16 + 6 worlds x 4 runs x 1000 steps)
                          # took 9-10 s on these 2 cores (8 chunks of 1.2 s), its bank and
                          # compile about 25 s more: a large share of a 9-minute run
                          val_every=0),
    )
