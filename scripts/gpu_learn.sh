#!/usr/bin/env bash
# One device call: isolated update times, the GPU default trained from the command's start,
# its policy evaluated on the six test worlds, and the files a doc cites copied to OUTDIR.
# Usage (repo root, on the device machine): bash scripts/gpu_learn.sh OUTDIR MINUTES [overrides]
# env: BENCH='NAME:B1,B2 ...' update times; PAR='--set k=v' the sharded path's overhead
set -u
OUT=${1:-out}; MIN=${2:-5}; shift 2 || true
mkdir -p "$OUT"
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
filt() { grep -v "^W\|^E\|^I\|it/s\]\|warp"; }
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  python -c "import jax, flax, optax; print('jax', jax.__version__, 'flax', flax.__version__, 'optax', optax.__version__)"
  date -u +%Y-%m-%dT%H:%MZ; } | tee "$OUT/gpu.txt"
if [ -n "${BENCH:-}" ]; then
  timeout ${BENCH_S:-150} python -m ctsac_jax.bench train --configs $BENCH --json "$OUT/bench_train.json" 2>&1 | filt
fi
if [ -n "${PAR:-}" ]; then  # the sharded path's overhead on one device (issue 12)
  timeout ${PAR_S:-200} python -m ctsac_jax.bench parallel --config ctsac_gpu --devices 1 \
    --json "$OUT/bench_parallel.json" $PAR 2>&1 | filt
fi
timeout $(python -c "print(int($MIN*60+60))") python -m ctsac_jax.train --config configs/ctsac_gpu.py \
  train.run_dir=/tmp/runs train.max_minutes=$MIN train.checkpoint_every=100000 "$@" 2>&1 | filt | tail -40
RUN=$(ls -d /tmp/runs/* | head -1)
python -m ctsac_jax.policy_io "$RUN" /tmp/policy 2>&1 | filt
tar czf "$OUT/policy.tgz" -C /tmp policy
cp "$RUN"/metrics.jsonl "$RUN"/summary.json "$RUN"/curves.png "$OUT"/ 2>/dev/null
timeout ${EVAL_S:-150} python -m ctsac_jax.evaluate /tmp/policy --runs ${RUNS:-100} --out /tmp/eval 2>&1 | filt | tail -14
cp /tmp/eval/results.json "$OUT"/ 2>/dev/null
