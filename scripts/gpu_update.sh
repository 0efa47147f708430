#!/usr/bin/env bash
# The smallest device call for issue 19: the SAC update before and after this round's changes
# on one card, one after the other (kernels per update from the profiler), then the training
# loop of the GPU default with the new update (robot-steps/s, shares). bash scripts/gpu_update.sh OUT
set -u
OUT=${1:?usage: bash scripts/gpu_update.sh OUTDIR}; mkdir -p "$OUT"
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
quiet() { grep -v -E "^[WEI][0-9]{4} |warp" | cut -c1-400; }
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  python -c "import jax; print('jax', jax.__version__)"; date -u +%Y-%m-%dT%H:%MZ; } 2>&1 | tee "$OUT/log.txt"
timeout ${T1:-70} python -m ctsac_jax.bench train --configs ctsac_gpu:${B:-1024,4096} \
  --set agent.attention=einsum agent.optimizer=tree --json "$OUT/bench_train_before.json" 2>&1 | quiet | tee -a "$OUT/log.txt"
timeout ${T2:-70} python -m ctsac_jax.bench train --configs ctsac_gpu:${B:-1024,4096} \
  --set agent.attention=fused agent.optimizer=flat --json "$OUT/bench_train_after.json" 2>&1 | quiet | tee -a "$OUT/log.txt"
timeout ${T3:-100} python -m ctsac_jax.bench loop --config ctsac_gpu \
  --set agent.attention=fused agent.optimizer=flat --json "$OUT/bench_loop.json" 2>&1 | quiet | tee -a "$OUT/log.txt"
