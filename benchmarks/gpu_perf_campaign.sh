#!/usr/bin/env bash
# usage (repo root):  bash tools/detached.sh start perf bash benchmarks/gpu_perf_campaign.sh
#                     WAIT_S=560 bash tools/detached.sh collect perf     # (repeat until "finished")
#         or, in the foreground:  bash benchmarks/gpu_perf_campaign.sh
#
# The GPU measurements of LAMPS epochs in one go (benchmarks/gpu_bench_call.sh per part):
#   1. ant LAMPS epochs at 1, 2, 5, 10 seeds (floor at 1 and 5 seeds)       -> the seeds table
#   2. humanoid at 1 and 5 seeds (floor at both; 5 seeds with full buffers) -> the humanoid rows
#   3. ant at 20 seeds (recorded as out_of_memory where it does not fit)
#   4. ant at 1 and 5 seeds with matmul_precision=float32 (no floor)        -> what TF32 saves
#   5. floor.py's ablations of the SAC update, ant at 1 and 5 seeds           -> why 5 seeds cost 2.3x
#   6. the holdout score over filled slots (model_score_chunk 4096) vs all slots (0), ant 5 seeds,
#      one epoch each, no floor                                                -> before/after
#   7. floor units sac_update and model_step at bfloat16 matmuls, ant 1 and 5 seeds -> what bf16 could save
# It takes longer than a short remote command lasts: run it under tools/detached.sh.
# Results: $OUT/bench/iteration_*.json, floor_*_sac_parts.json and $OUT/bench/log.txt
# (benchmarks/gpu_bench_call.sh; its OUT applies). Environment: STEPS selects parts (default
# "1 2 3 4 5 6 7"), BENCH_HUMANOID the humanoid entry of part 2 (default humanoid:1,5), PER_ENV_S
# (1500) each env's limit, XLA_PYTHON_CLIENT_MEM_FRACTION (0.95).
set -u
cd "$(dirname "$0")/.."
. tools/device_site.sh
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.95} EPOCHS=1 WARMUP=0 PER_ENV_S=${PER_ENV_S:-1500}
for step in ${STEPS:-1 2 3 4 5 6 7}; do
  case $step in
    1) BENCH="ant:1,2,5,10" BENCH_SET="--floor-seeds 1 5" bash benchmarks/gpu_bench_call.sh ;;
    2) BENCH=${BENCH_HUMANOID:-humanoid:1,5} BENCH_SET="" bash benchmarks/gpu_bench_call.sh ;;
    3) BENCH="ant:20" BENCH_SET="--no-floor" bash benchmarks/gpu_bench_call.sh ;;
    4) BENCH="ant:1,5" BENCH_SET="--no-floor --set matmul_precision=float32" TAG=float32 bash benchmarks/gpu_bench_call.sh ;;
    5) BENCH="ant:1,5" BENCH_SCRIPT=floor TAG=sac_parts \
         BENCH_SET="--units sac_update sac_sample sac_critic sac_adam sac_polyak" bash benchmarks/gpu_bench_call.sh ;;
    6) for chunk in 0 4096; do
         BENCH="ant:5" BENCH_SET="--no-floor --set model_score_chunk=$chunk" TAG=chunk$chunk bash benchmarks/gpu_bench_call.sh
       done ;;
    7) BENCH="ant:1,5" BENCH_SCRIPT=floor TAG=bf16 \
         BENCH_SET="--units sac_update model_step --set matmul_precision=bfloat16" bash benchmarks/gpu_bench_call.sh ;;
  esac
done
