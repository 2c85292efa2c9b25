#!/usr/bin/env bash
# usage (repo root):  ENVS="hopper ant" bash benchmarks/gpu_pallas_call.sh
#
# benchmarks/pallas_layers.py for each env of ENVS on a GPU host: the Pallas layers of
# benchmarks/levers/pallas_layers.patch against XLA's at the env's ensemble and critic shapes, in a
# copy of src/ with the patch applied. Environment: ENVS (hopper ant), SEEDS (1 5), TILES (the
# script's default tile settings), OUT (runs). Results: $OUT/pallas/*.json and log.txt.
set -u
. "$(dirname "$0")/../tools/device_site.sh"
export PYTHONUNBUFFERED=1
OUT=${OUT:-runs}; D=$OUT/pallas; mkdir -p "$D"; LOG=$D/log.txt
tree=$(mktemp -d); cp -r src "$tree/src"
patch -s -p1 -d "$tree" < benchmarks/levers/pallas_layers.patch || { echo "pallas_layers.patch does not apply" | tee -a "$LOG"; exit 1; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$LOG" 2>&1
for env in ${ENVS:-hopper ant}; do
  echo "== $(date -u +%T) $env" >>"$LOG"
  PYTHONPATH=$tree/src:${PYTHONPATH:-} python3 benchmarks/pallas_layers.py --env "$env" --seeds ${SEEDS:-1 5} \
    ${TILES:+--tiles $TILES} --out "$D" 2>&1 | grep --line-buffered -v -i "warp\|warn" >>"$LOG"
done
grep -h "pallas_layers\]" "$LOG"
