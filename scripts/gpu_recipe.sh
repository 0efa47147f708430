#!/usr/bin/env bash
# One device call for issues 17 and 19: the SAC update before and after this round's changes
# on this card (one after the other), a vmapped sweep of the GPU default (every agent timed
# from the command's start, compile included), then every agent's policy on the six test
# worlds and on the held-out maps (maps/heldout, never trained on).
# Usage (repo root): bash scripts/gpu_recipe.sh OUTDIR MINUTES [sweep overrides, e.g.
#   agent.gamma=0.98,0.99 --seeds 2]
# Files back (8): log.txt, bench_before.json, bench_after.json, sweep.json, curves.png,
# eval_test.json, eval_maps.json, policies.tgz. Settings: CONFIG (ctsac_gpu), BATCH_BEFORE,
# BATCH_AFTER, BENCH_S, RUNS, MAP_RUNS, EVAL_S (a tiny CPU check: CONFIG=smoke); BENCH=0 skips
# the two update benchmarks (scripts/gpu_update.sh measures them) and trains with the fused
# attention and flat optimiser (same numerics, tests/test_update_numerics.py).
set -u
OUT=${1:?usage: bash scripts/gpu_recipe.sh OUTDIR MINUTES [overrides]}; MIN=${2:-4}; shift 2
mkdir -p "$OUT"
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
LOG="$OUT/log.txt"
quiet() { grep -v -E "^[WEI][0-9]{4} |warp|it/s\]" | cut -c1-300; }
T0=$(date +%s)
{ nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm --format=csv,noheader
  python -c "import jax, flax, optax; print('jax', jax.__version__, 'flax', flax.__version__, 'optax', optax.__version__)"
  date -u +%Y-%m-%dT%H:%MZ; git log --oneline -1 2>/dev/null; } 2>&1 | tee "$LOG"
step() { echo "== $* ($(( $(date +%s) - T0 )) s)" | tee -a "$LOG"; }
if [ "${BENCH:-1}" != 0 ]; then
step "update before: einsum attention, optax.adamw per array"
timeout ${BENCH_S:-90} python -m ctsac_jax.bench train --configs ${CONFIG:-ctsac_gpu}:${BATCH_BEFORE:-4096} \
  --set agent.attention=einsum agent.optimizer=tree --json "$OUT/bench_before.json" 2>&1 | quiet | tee -a "$LOG"
step "update after: fused attention, flat AdamW"
timeout ${BENCH_S:-90} python -m ctsac_jax.bench train --configs ${CONFIG:-ctsac_gpu}:${BATCH_AFTER:-1024,4096,16384} \
  --set agent.attention=fused agent.optimizer=flat --json "$OUT/bench_after.json" 2>&1 | quiet | tee -a "$LOG"
# The sweep takes the faster update at batch 4,096 (same numerics, tests/test_update_numerics.py).
FAST=$(python - "$OUT" <<'PY'
import json, sys
rows = []
for f in ("bench_before.json", "bench_after.json"):
    try:
        rows += json.load(open(f"{sys.argv[1]}/{f}"))["updates"]
    except Exception:
        pass
rows = [r for r in rows if r["batch"] == max(r["batch"] for r in rows if r["batch"] <= 4096)] if rows else []
best = min(rows, key=lambda r: r["ms_per_update"]) if rows else dict(attention="fused", optimizer="flat")
print(f"agent.attention={best['attention']} agent.optimizer={best['optimizer']}")
PY
)
else
FAST="agent.attention=fused agent.optimizer=flat"
fi
step "sweep ($MIN min): $FAST $*"
T_SWEEP=${SWEEP_S:-$(python -c "print(int($MIN*60+120))")}
# A warm machine keeps /tmp between calls: a sweep into an old /tmp/sweep would not checkpoint
# below the old newest step and the evaluations would score the old policies (2026-12-19).
rm -rf /tmp/sweep /tmp/eval_test /tmp/eval_maps
timeout $T_SWEEP python -m ctsac_jax.sweep --config ${CONFIG:-ctsac_gpu} --minutes "$MIN" --out /tmp/sweep $FAST "$@" \
  2>&1 | quiet | tee -a "$LOG" | tail -25
if ! ls -d /tmp/sweep/agent_*/checkpoints/* >/dev/null 2>&1; then
  step "sweep failed: no agent checkpoint, nothing to evaluate"; exit 1; fi
cp /tmp/sweep/sweep.json /tmp/sweep/curves.png "$OUT"/ 2>/dev/null
AGENTS=$(ls -d /tmp/sweep/agent_* 2>/dev/null)
step "evaluate on the six test worlds"
timeout ${EVAL_S:-150} python -m ctsac_jax.evaluate $AGENTS --runs ${RUNS:-50} --out /tmp/eval_test \
  2>&1 | quiet | tail -20 | tee -a "$LOG"
cp /tmp/eval_test/results.json "$OUT/eval_test.json" 2>/dev/null
step "evaluate on the held-out maps"
timeout ${EVAL_S:-150} python -m ctsac_jax.evaluate $AGENTS --maps maps/heldout --runs ${MAP_RUNS:-5} \
  --out /tmp/eval_maps 2>&1 | quiet | tail -24 | tee -a "$LOG"
cp /tmp/eval_maps/results.json "$OUT/eval_maps.json" 2>/dev/null
for d in $AGENTS; do rm -rf "$d"/tb; done
tar czf "$OUT/policies.tgz" -C /tmp sweep 2>/dev/null
step "done"; ls -la "$OUT" | tee -a "$LOG"
