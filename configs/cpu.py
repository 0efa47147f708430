"""CTSAC sized for a 2-core CPU (ours), what `python -m ctsac_jax.train` runs there: the paper's
Transformer actor at embedding 32 (1 + 1 blocks, 4 heads, T = 3), 16 robots, LayerNorm
history-MLP critics, learned temperature, faster V-target update, one update of 128 windows
per iteration (replay ratio 8), and the learning changes of configs/ours.py: the reward that
passes the audit (lambda4 = 0.2, the wander term bounded to 40 steps, progress 5 per metre
along the free path), segment means and the last action in the observation, and the
privileged demonstrator (4 of the 16 robots, its action the actor's regression target at
weight 2), and 3-step returns (agent.n_step = 3, time-out aware: sac.n_step_target).
Measured on this machine (docs/LEVEL3.md, 2026-12-18): level 3 passed under the sound decision
(stage 4) in 9 minutes; before these changes level 3 stayed at 0.3-0.55. With 3-step returns
(section 8) stage 4 came at 301k and 370k env steps in two seeds, against 776k and 606k with
one-step targets. The progress memory (env.obs_progress_memory: the distance beyond the
episode's closest approach to the goal and the time since it; section 20, 2026-12-20): stage 4
at 284,800 and 289,600 env steps (seeds 1 and 2, 9-minute runs) where the same machine
without it had not passed level 3 in 435,200 (seed 1) and passed it at 361,600 (seed 2).
The curriculum's window of 200 (section 23, 2026-12-21): stage 4 at 249,600 and 284,800 env
steps in the same seeds' 9-minute runs (323 s and 440 s). The asymmetric critic
(agent.critic_priv="state", section 32, 2026-12-22: the critics read the demonstrator's action,
the free path's length to the goal and the room around the robot; the actor and the exported
policy do not): on host 66aed2e9a2b4, where the default without it ended seeds 1 and 3 in stage
3 (305,600 and 385,600 env steps), stage 4 at 275,200 and 382,400."""

from ctsac_jax.config import AgentConfig, Config, CurriculumConfig, TrainConfig
from envs.config import EnvConfig

import ours


def get_config() -> Config:
    return Config(
        name="ctsac_cpu",
        env=ours.env(EnvConfig(worlds_per_level=8, obs_progress_memory=True)),
        agent=ours.agent(AgentConfig(network="transformer", history=3, embed=32, heads=4,
                                     enc_layers=1, dec_layers=1, dropout=0.0,
                                     critic_network="history_mlp", critic_hidden=(256, 256),
                                     batch_size=128, lr=1e-3, temperature="learned",
                                     alpha0=0.1, tau=0.05, target_every=1, policy_every=1,
                                     n_step=3, critic_priv="state")),
        # (docs/LEVEL3.md section 23) window 200, not the original code's 100: at 100 the sound
        # test's bar (91 of 100 at a stage's first test, 96 at its fortieth) passes a stage
        # whose episodes succeed at 0.87 within 2,000 of them with probability 0.42 and leaves
        # it unpassed after 100,000 with 0.49; at 200 (175 of 200, then 184) 0.90 and 0.003,
        # while a stage at 0.8 still passes with <= 1 % (scripts/stage_lottery.py). stop_rate
        # 0.9, not the paper's 0.95: at window 100 the test could not show 0.95 at all
        # (0.95^100 > 0.005); at 200 it needs 198 of 200 for 0.95, 191 for 0.9.
        curriculum=CurriculumConfig(mode="review", window=200, stop_rate=0.9),
        train=TrainConfig(num_envs=16, replay_capacity=64_000, update_every=1, grad_steps=1,
                          learning_starts=2560, total_env_steps=50_000_000, max_minutes=9.0,
                          chunk_rounds=100, checkpoint_every=10, expert_robots=ours.expert_robots(16),
                          # validation off: one pass (16 + 6 worlds x 4 runs x 1000 steps)
                          # took 9-10 s on these 2 cores (8 chunks of 1.2 s), its bank and
                          # compile about 25 s more: a large share of a 9-minute run
                          val_every=0),
    )
