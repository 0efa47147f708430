#!/usr/bin/env bash
# One device call: update timings, a compact CTSAC run, and its evaluation on the test worlds.
# Usage: bash scripts/gpu_train.sh OUTDIR TRAIN_MINUTES
set -u
OUT=${1:-out}; MIN=${2:-4.5}
mkdir -p "$OUT"
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name --format=csv,noheader; date -u +%Y-%m-%dT%H:%MZ
timeout 80 python -m ctsac_jax.bench train --sizes compact:128 --batches 256 2>&1 | grep "^{" | tee "$OUT/updates.jsonl"
timeout 70 python -m ctsac_jax.bench train --sizes paper:1024 --batches 256 2>&1 | grep "^{" | tee -a "$OUT/updates.jsonl"
timeout $(python -c "print(int($MIN*60+40))") python -m ctsac_jax.train --config configs/ctsac_compact.py \
  train.run_dir=/tmp/runs train.max_minutes=$MIN 2>&1 | grep -v "^W\|^E\|^I\|it/s\]" | tail -25
RUN=$(ls -d /tmp/runs/* | head -1)
cp "$RUN"/metrics.jsonl "$RUN"/summary.json "$RUN"/curves.png "$OUT"/ 2>/dev/null
timeout 60 python -m ctsac_jax.evaluate "$RUN" --runs 50 --out /tmp/eval 2>&1 | tail -12
cp /tmp/eval/results.json /tmp/eval/sr_set.png "$OUT"/ 2>/dev/null
