"""CTSAC for one GPU, tuned for wall-clock (ours): what `python -m ctsac_jax.train` ran on an
accelerator until 2026-12-24 (now configs/gpu.py, which passed all six stages where this
reached stage 2: docs/BENCHMARKS.md). The paper's method (Transformer actor over the T = 10 step history, periodic-review
curriculum, SAC with V, V target and twin Q) at embedding 128, with the changes that the fast
massively parallel off-policy learners share and that measured best here (docs/BENCHMARKS.md,
"Learning at scale"); each departure from the paper is marked (ours):
- critics (ours): V, Q1, Q2 read the T-step window as one vector through LayerNorm MLPs, not
  Transformers (an actor update costs one Transformer pass; the critics' six passes are cheap);
- many robots, large batches, several updates per iteration (ours): 1,024 robots, 4,096
  windows a batch, 4 updates per iteration (replay ratio 16, paper: 256 x 1 per 2 iterations);
- temperature (ours): learned, from 0.1 (eq. 8's alpha0 = 1 keeps the policy near uniform);
- reward, observation and demonstrator (ours, configs/ours.py through ctsac_compact, measured
  on the CPU, docs/LEVEL3.md): lambda4 = 0.2 with the wander term bounded to 40 steps (crashing
  never pays: `python -m ctsac_jax.reward_audit`), progress 5 per metre along the free path,
  segment means and the last action in the observation, 256 of the 1,024 robots driven by the
  privileged path follower and its action the actor's regression target (agent.bc_weight 2).
  Until 2026-12-18: lambda4 = 2 and the straight-line progress term (GPU runs at ccf13c3:
  stage 6 in 4.6 min, no test world navigated but T3: ../shared/gpu_runs/README.md);
- no dropout (ours), V target every update with tau 0.05 (ours); lr 5e-4 as III-B;
- curriculum (ours, issue 17): windows of 1,024 episodes (one per robot), each tested once with
  the exact binomial test of curriculum.py (false_pass 0.01, as configs/ctsac.py), and the
  stage's newest level must pass that test on its own as well as the window of all its levels.
- validation (ours, issue 17): every 40 chunks (about 75 s of training at the 1.9 s a chunk
  took on an H100) the policy runs 8 times on each of 16 procedural worlds of levels 4-6 (long
  goals, never training worlds) and on the six test worlds (record only), 1,000 steps: one
  rollout of 176 robots; RUN/best keeps the best on validation (ctsac_jax/validation.py). Cost
  (an estimate, not measured here): evaluate's 6 x 100 runs of 1,000 steps took 10-20 s on the
  H100 with their compile (../shared/gpu_runs), so one pass <= about 2 s and the compile about
  10 s: about 7 passes and one compile in 10 minutes, about 4% of the wall-clock.
"""

import dataclasses

from ctsac_compact import get_config as compact


def get_config():
    c = compact()
    return c.replace(
        name="ctsac_gpu",
        env=dataclasses.replace(c.env, worlds_per_level=32),  # configs/ours.py via compact
        agent=dataclasses.replace(
            c.agent, embed=128, heads=8, enc_layers=2, dec_layers=2, history=10, dropout=0.0,
            critic_network="history_mlp", critic_hidden=(512, 512), batch_size=4096, lr=5e-4,
            temperature="learned", alpha0=0.1, tau=0.05, target_every=1, policy_every=1,
            compute_dtype="float32"),
        curriculum=dataclasses.replace(c.curriculum, window=1024, estimate="bound",
                                       false_pass=0.01, newest_level=True),  # (ours)
        train=dataclasses.replace(
            c.train, num_envs=1024, replay_capacity=1024 * 1000, update_every=1, grad_steps=4,
            learning_starts=1024 * 16, total_env_steps=500_000_000, max_minutes=10.0,
            chunk_rounds=50, checkpoint_every=20,
            val_every=40, val_episodes=8, val_worlds=16),  # (ours) validation, see above
    )
