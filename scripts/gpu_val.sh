#!/usr/bin/env bash
# One device call (issue 24): K seeds of `python -m ctsac_jax.train` side by side on one card
# (separate processes, each allowed a share of its memory), with validation while training, so
# each run keeps RUN/best (the policy best on the validation worlds, never a test world); then
# the last and the best policy of every run on the six test worlds and on the held-out maps.
# Usage (repo root): bash scripts/gpu_val.sh OUTDIR MINUTES SEEDS [train overrides]
#   e.g. bash scripts/gpu_val.sh $OUT/val 5.5 "1 2 3" --config gpu train.val_every=100
# Files back: log.txt, train_SEED.log, eval_test.json, eval_maps.json, runs.tgz (the run
# folders: config.json, metrics.jsonl, best/, the checkpoints' policies). Settings: RUNS, MAP_RUNS,
# EVAL_S, MEM (each process's share of the card's memory, default 0.3).
set -u
OUT=${1:?usage: bash scripts/gpu_val.sh OUTDIR MINUTES SEEDS [overrides]}; MIN=$2; SEEDS=$3; shift 3
mkdir -p "$OUT"
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
export XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM:-0.3}
LOG="$OUT/log.txt"
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  python -c "import jax, flax, optax; print('jax', jax.__version__, 'flax', flax.__version__, 'optax', optax.__version__)"
  date -u +%Y-%m-%dT%H:%MZ; git log --oneline -1 2>/dev/null; } 2>&1 | tee "$LOG"
step() { echo "== $* ($(( $(date +%s) - T0 )) s)" | tee -a "$LOG"; }
rm -rf /tmp/valruns /tmp/eval_test /tmp/eval_maps
step "train seeds $SEEDS for $MIN min each, side by side: $*"
for s in $SEEDS; do
  timeout $(python -c "print(int($MIN*60+150))") python -m ctsac_jax.train --quiet "$@" \
    train.seed=$s train.max_minutes=$MIN train.run_dir=/tmp/valruns/seed$s > "$OUT/train_$s.log" 2>&1 &
done
wait
for s in $SEEDS; do tail -3 "$OUT/train_$s.log" | cut -c1-300 | tee -a "$LOG"; done
RUNS_=$(ls -d /tmp/valruns/seed*/* 2>/dev/null)
POL=""
for r in $RUNS_; do POL="$POL $r"; [ -d "$r/best" ] && POL="$POL $r/best"; done
step "evaluate on the six test worlds:$POL"
timeout ${EVAL_S:-150} python -m ctsac_jax.evaluate $POL --runs ${RUNS:-20} --out /tmp/eval_test \
  2>&1 | grep "overall" | tee -a "$LOG"
cp /tmp/eval_test/results.json "$OUT/eval_test.json" 2>/dev/null
step "evaluate on the held-out maps"
timeout ${EVAL_S:-150} python -m ctsac_jax.evaluate $POL --maps maps/heldout --runs ${MAP_RUNS:-2} \
  --out /tmp/eval_maps 2>&1 | grep "all maps" | tee -a "$LOG"
cp /tmp/eval_maps/results.json "$OUT/eval_maps.json" 2>/dev/null
for r in $RUNS_; do rm -rf "$r"/tb; done
# the policies, not the training states (the replay alone is 0.67 GB a run at 512 robots;
# at most 16 MiB a file comes back)
tar czf "$OUT/runs.tgz" --exclude='*/checkpoints/*/state' -C /tmp valruns 2>/dev/null
step "done"; ls -la "$OUT" | tee -a "$LOG"
