#!/usr/bin/env bash
# Issue 19 on one device call: where the SAC update's time goes, and what changes it.
# bash scripts/gpu_profile.sh OUT
set -u
OUT=${1:-.out/profile}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
H=/tmp/hlo; mkdir -p $H
{ nvidia-smi --query-gpu=name,clocks.sm,clocks.mem,driver_version --format=csv
  python -c "import jax, flax, optax; print('jax', jax.__version__, 'flax', flax.__version__, 'optax', optax.__version__)"
  date -u +%Y-%m-%dT%H:%MZ; } > "$OUT/gpu.txt"; cat "$OUT/gpu.txt"
P="python scripts/profile_update.py --config ctsac_gpu --out $H"
run() { local name=$1; shift; echo "== $name"; timeout ${T:-150} "$@" --json "$OUT/$name.json" 2>&1 | tee -a "$OUT/log.txt" | grep -v "^   " | cut -c1-400; }
T=200 run base $P --batches 1024 4096 --attn-micro
T=150 run fused_flat $P --batches 1024 4096 16384 --no-parts --set agent.attention=fused agent.optimizer=flat
T=60 run fused $P --batches 4096 --no-parts --set agent.attention=fused
T=60 run flat $P --batches 4096 --no-parts --set agent.optimizer=flat
# XLA_FLAGS="--xla_gpu_enable_command_buffer=" T=60 run nocmdbuf $P --batches 4096 --no-parts
grep -A13 "profile_s" "$OUT/log.txt" | head -120 | cut -c1-140
tar czf "$OUT/hlo.tgz" -C $H . ; ls -la "$OUT"
