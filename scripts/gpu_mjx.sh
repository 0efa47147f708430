#!/usr/bin/env bash
# One device call: the MJX sim-to-sim evaluation of a policy, then MJX vs kinematic throughput.
# The GPU machine lacks mujoco: fetch its wheels here once (Python 3.12, x86-64, 37 MB) and
# carry .whl (ignored by git) with the device call; gpu_round.sh installs them:
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
#     --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
#     --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .whl \
#     mujoco==3.17.0 mujoco-mjx==3.17.0 glfw pyopengl websockets trimesh
# Usage (repo root, mujoco and mujoco-mjx 3.17.0 importable, e.g. from carried wheels):
#   bash scripts/gpu_mjx.sh OUTDIR POLICY_DIR
# Writes to OUTDIR (6 files): run.log, results.json, results.md (with the side-by-side table),
# sim2sim.png, trajectories.png, bench_mjx.json.
# Sizes and time limits (seconds) can be overridden; the defaults fit about 6 minutes:
#   RUNS=100 MAX_STEPS=1000 FRICTION=0.3,1.0 MOTOR_LIMIT=0.02,1.5 T_EVAL=200
#   MJX_ROBOTS="256 1024 4096" MJX_STEPS=20 T_BENCH=140
# The evaluation goes first: its table is the figure the issue asks for; the benchmark writes
# its JSON after every row, so a timeout keeps the counts it reached.
set -u
OUT=${1:?usage: bash scripts/gpu_mjx.sh OUTDIR POLICY_DIR}
POLICY=${2:?usage: bash scripts/gpu_mjx.sh OUTDIR POLICY_DIR}
RUNS=${RUNS:-100} MAX_STEPS=${MAX_STEPS:-1000} T_EVAL=${T_EVAL:-200}
FRICTION=${FRICTION:-0.3,1.0} MOTOR_LIMIT=${MOTOR_LIMIT:-0.02,1.5}
MJX_ROBOTS=${MJX_ROBOTS:-"256 1024 4096"} MJX_STEPS=${MJX_STEPS:-20} T_BENCH=${T_BENCH:-140}
mkdir -p "$OUT"
LOG="$OUT/run.log"
export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jaxcache}
# XLA's C++ log lines (W/E/I followed by a date) and MJX's "warp absent" notices are noise here.
quiet() { grep -v -E "^[WEI][0-9]{4} |^Failed to import (mujoco_)?warp"; }
{
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null \
    || echo "no nvidia-smi"
  python -c "import jax, mujoco; from mujoco import mjx; print('jax', jax.__version__, \
'mujoco', mujoco.__version__, jax.devices())" 2>&1 | quiet
  date -u +%Y-%m-%dT%H:%MZ
  echo "policy $POLICY runs $RUNS max_steps $MAX_STEPS friction $FRICTION motor_limit $MOTOR_LIMIT"
} | tee "$LOG"
EV=$(mktemp -d /tmp/sim2sim.XXXX)
echo "== sim-to-sim evaluation (limit ${T_EVAL}s)" | tee -a "$LOG"
timeout "$T_EVAL" python -m ctsac_jax.evaluate "$POLICY" --sim mjx --runs "$RUNS" \
  --max-steps "$MAX_STEPS" --friction "$FRICTION" --motor-limit "$MOTOR_LIMIT" --out "$EV" \
  2>&1 | quiet | tee -a "$LOG"
echo "evaluate exit ${PIPESTATUS[0]} (124 = timed out)" | tee -a "$LOG"
for f in results.json results.md sim2sim.png trajectories.png; do
  [ -f "$EV/$f" ] && cp "$EV/$f" "$OUT/"
done
echo "== bench mjx, robots $MJX_ROBOTS (limit ${T_BENCH}s)" | tee -a "$LOG"
# shellcheck disable=SC2086  # the robot counts are separate arguments
timeout "$T_BENCH" python -m ctsac_jax.bench mjx --robots $MJX_ROBOTS --steps "$MJX_STEPS" \
  --json "$OUT/bench_mjx.json" 2>&1 | quiet | tee -a "$LOG"
echo "bench exit ${PIPESTATUS[0]} (124 = timed out)" | tee -a "$LOG"
ls -la "$OUT" | tee -a "$LOG"
