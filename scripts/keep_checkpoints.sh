#!/usr/bin/env bash
# Keeps every checkpoint a running training run writes (the run keeps only its last two) as
# a policy folder SNAPS/pCHUNK (config.json + checkpoints/CHUNK), for evaluating a run's
# policies at short intervals (docs/LEVEL3.md section 19). Stops when SNAPS/stop exists.
# Usage: bash scripts/keep_checkpoints.sh RUN_DIR SNAPS &
# A run started with train.snapshot_every=K writes such folders itself (RUN/snapshots/cNNNNNN,
# the policy alone, no training state); this script serves runs started without it.
set -u
RUN=${1:?usage: keep_checkpoints.sh RUN_DIR SNAPS}; SNAPS=${2:?usage: keep_checkpoints.sh RUN_DIR SNAPS}
mkdir -p "$SNAPS"
while [ ! -f "$SNAPS/stop" ]; do
  for c in $(ls "$RUN/checkpoints" 2>/dev/null | grep -E '^[0-9]+$'); do
    if [ ! -d "$SNAPS/p$c" ]; then
      sleep 1  # orbax renames a finished checkpoint into place; give the copy a moment
      mkdir -p "$SNAPS/p$c/checkpoints" && cp "$RUN/config.json" "$SNAPS/p$c/" \
        && cp -r "$RUN/checkpoints/$c" "$SNAPS/p$c/checkpoints/" 2>/dev/null || rm -rf "$SNAPS/p$c"
    fi
  done
  sleep 3
done
