#!/usr/bin/env bash
# One device call: LAMPS vs MBPO-SysID on pointmaze, 5 seeds each, with 10000 and 50000 exploration
# samples (issue #5), the four runs sharing one GPU for a fixed wall-clock budget.
# usage (device machine, repo root): BUDGET_S=500 bash scripts/pointmaze_gpu_call.sh
# Results: $OUT/pointmaze/<algo>-<samples>/{config.json,metrics.csv,curve.png,stdout.txt}.
# Each run trains until the budget ends (SIGINT at BUDGET_S); metrics.csv holds every finished epoch.
set -u
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target .site .whl/*.whl 2>&1 | tail -2
export PYTHONPATH=$PWD/.site:$PWD/src XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM_FRACTION:-0.2} PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; RUNS=/tmp/pointmaze-runs; mkdir -p "$OUT/pointmaze" "$RUNS"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader > "$OUT/pointmaze/device.txt" 2>&1
PIDS=()
for algo in lamps mbpo-sysid; do
  for n in 10000 50000; do
    name=$algo-$n
    timeout -s INT ${BUDGET_S:-500} python3 scripts/train.py --env pointmaze --algo $algo --seeds ${SEEDS:-5} \
      --exploration pointmaze:$n --out "$RUNS/$name" ${TRAIN_FLAGS:---checkpoint-every 10} > "$RUNS/$name.stdout.txt" 2>&1 &
    PIDS+=($!)
  done
done
for p in "${PIDS[@]}"; do wait "$p"; done
for d in "$RUNS"/*/; do
  name=$(basename "$d"); mkdir -p "$OUT/pointmaze/$name"
  cp "$d"/config.json "$d"/metrics.csv "$d"/curve.png "$OUT/pointmaze/$name/" 2>/dev/null
  tr '\r' '\n' < "$RUNS/$name.stdout.txt" | grep -v -i "warp\|warn" | tail -40 > "$OUT/pointmaze/$name/stdout.txt"
  echo "$name: $(($(wc -l < "$d/metrics.csv") - 1)) rows"; tail -2 "$OUT/pointmaze/$name/stdout.txt"
done
