#!/usr/bin/env bash
# usage (repo root):  bash benchmarks/gpu_experts_epochs.sh     (results under $OUT, default runs)
#
# One pass over a GPU host: train the five experts at a scaled budget (tools/train_experts_gpu.sh
# OUT EXPERT_SCALE), then time one LAMPS epoch per BENCH_SPECS entry ENV:SEEDS
# (benchmarks/iteration_time.py, exploration data drawn at random).
# Environment: OUT (runs), EXPERT_SCALE (0.62, the factor on each expert's budget), EXPERT_HARD_S
# (300, the wall-clock limit of each training process), BENCH_SPECS (default
# "ant:1 ant:5 halfcheetah:1 halfcheetah:5"), PER_RUN_S (58, the limit of each timed epoch's process).
# Results: $OUT/experts.tar and $OUT/log.txt (the experts), $OUT/bench/iteration_*.json (the epochs).
# On a GPU host with wheels in .whl/ (see tools/README.md) it installs them first (tools/device_site.sh).
set -u
. "$(dirname "$0")/../tools/device_site.sh"
OUT=${OUT:-runs}; mkdir -p "$OUT/bench"
LAZYRL_EXPERT_HARD_SECONDS=${EXPERT_HARD_S:-300} bash tools/train_experts_gpu.sh "$OUT" "${EXPERT_SCALE:-0.62}" > "$OUT/experts_stdout.txt" 2>&1
tail -15 "$OUT/log.txt"
for spec in ${BENCH_SPECS:-ant:1 ant:5 halfcheetah:1 halfcheetah:5}; do
  set -- ${spec/:/ }
  timeout ${PER_RUN_S:-58} python3 benchmarks/iteration_time.py --env $1 --algo lamps --seeds $2 \
    --epochs 1 --warmup 0 --exploration random --out "$OUT/bench" 2>&1 | grep -v -i "warp\|warn" | tail -3
done
ls -la "$OUT" "$OUT/bench"
