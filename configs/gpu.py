"""The CPU default at 32 times the robots and the batch (ours), what `python -m
ctsac_jax.train` runs on an accelerator: configs/cpu.py with 512 robots (128 of them the
demonstrator's), batches of 4,096 windows, one update a round (the CPU default's replay ratio,
8), replay and learning start scaled with the robots, detour pairs in levels 4-6
(env.detour_share 0.5) and 10 minutes.

At 512 robots (docs/BENCHMARKS.md, "GPU on 2026-12-24, 15:59"; docs/LEVEL3.md section 36), on
the same H200, code and seeds 1-3 as the 128 robots below, in 6 minutes: level 6 0.02-0.04
higher over the same wall clock (0.933-0.936 over seconds 200-360 against 0.911-0.914), all six
stages passed by seeds 3 and 2 at 282 and 306 s (at 128: seed 3 at 324 s), the last policies
0.96, 0.63 and 0.80 on the test worlds over 100 runs (at 128: 0.95, 0.64, 0.75). Per env step
it trains level 6 lower (0.805-0.813 over env steps 921,600-3,990,400): it takes about 2.8
times the env steps a second with 0.7 times the updates.

At 128 robots (configs/gpu.py until 2026-12-24 16:40 UTC):

Measured on an H200 (docs/BENCHMARKS.md, "GPU on 2026-12-24, 12:59"; docs/LEVEL3.md section
35), three seeds vmapped in one program, timed from the command's start with compile (88-100 s)
included: all six stages passed under the sound decision by seeds 6, 4 and 3 at 136, 157 and
324 s; seeds 1, 2 and 5 not within 6, 6 and 8.3 minutes (stage-6 windows at a median of
0.94-0.955). Level 6 over env steps 921,600-3,990,400: 0.870-0.882 against 0.791-0.809 for
the CPU default's 16 robots on the same card and seeds. configs/ctsac_gpu.py (1,024 robots,
batch 4,096, the compact critics) reached stage 2 in 5 minutes there (2026-12-19); it stays
by name."""

import dataclasses

from cpu import get_config as cpu

import ours

ROBOTS = 512


def get_config():
    c = cpu()
    return c.replace(
        name="ctsac_gpu_scaled",
        env=dataclasses.replace(c.env, detour_share=0.5),
        # the fused attention and the flat AdamW: the same numerics, faster on a GPU
        # (tests/test_update_numerics.py), as the measured runs had them
        agent=dataclasses.replace(c.agent, batch_size=32 * c.agent.batch_size, attention="fused",
                                  optimizer="flat"),
        train=dataclasses.replace(c.train, num_envs=ROBOTS, expert_robots=ours.expert_robots(ROBOTS),
                                  replay_capacity=2_048_000, learning_starts=81_920,
                                  max_minutes=10.0,
                                  # the whole state, replay included, is written at once: on
                                  # the H100 of 2026-12-24 (128 robots, replay 512k) a chunk
                                  # took 0.17 s and one that checkpointed 1.09 s, a third of
                                  # the training loop at every 10 chunks; the buffer here is
                                  # four times that (docs/runs/gpu_h100_20261224_train)
                                  checkpoint_every=100),
    )
