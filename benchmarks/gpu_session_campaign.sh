#!/usr/bin/env bash
# One device call for this session: train the five experts (scaled budget), then time LAMPS epochs.
# usage (device machine, repo root): bash benchmarks/gpu_session_campaign.sh   (results under $OUT)
set -u
. "$(dirname "$0")/../scripts/device_site.sh"
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT/bench"
LAZYRL_EXPERT_HARD_SECONDS=${EXPERT_HARD_S:-300} bash scripts/train_experts_gpu.sh "$OUT" "${EXPERT_SCALE:-0.62}" > "$OUT/experts_stdout.txt" 2>&1
tail -15 "$OUT/log.txt"
for spec in ${BENCH_SPECS:-ant:1 ant:5 halfcheetah:1 halfcheetah:5}; do
  set -- ${spec/:/ }
  timeout ${PER_RUN_S:-58} python3 benchmarks/iteration_time.py --env $1 --algo lamps --seeds $2 \
    --epochs 1 --warmup 0 --exploration random --out "$OUT/bench" 2>&1 | grep -v -i "warp\|warn" | tail -3
done
ls -la "$OUT" "$OUT/bench"
