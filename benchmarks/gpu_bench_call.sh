#!/usr/bin/env bash
# usage (repo root):  BENCH="ant:1,5 halfcheetah:1,5" bash benchmarks/gpu_bench_call.sh
#
# Iteration time + floor of LAMPS epochs (paper config), per env and seed counts (BENCH entries
# ENV:SEEDS,SEEDS...). BENCH_SCRIPT=floor runs benchmarks/floor.py instead (the units alone, e.g.
# with BENCH_SET="--units sac_update sac_sample"). Environment: BENCH_SET, TAG (extra flags, the
# file-name tag), ALGO (lamps), EPOCHS (1), WARMUP (1), OUT (default runs), PER_ENV_S (280),
# LAZYRL_COMMIT (the commit the JSONs record; default: git's HEAD, marked -dirty when src/ or
# benchmarks/ differ from it).
# Results: $OUT/bench/*.json and $OUT/bench/log.txt. Each env runs in its own process with a
# wall-clock limit (PER_ENV_S, 280 s), so one slow env cannot take the others' time.
# On a GPU host with wheels in .whl/ (see tools/README.md) it installs them first (tools/device_site.sh).
set -u
. "$(dirname "$0")/../tools/device_site.sh"
OUT=${OUT:-runs}; mkdir -p "$OUT/bench"; LOG=$OUT/bench/log.txt
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$LOG" 2>&1
for spec in ${BENCH:-ant:1,5 halfcheetah:1,5}; do
  env=${spec%%:*}; seeds=${spec#*:}; seeds=${seeds//,/ }
  echo "== $(date -u +%T) $env seeds $seeds ${BENCH_SET:-}" >>"$LOG"
  if [ "${BENCH_SCRIPT:-iteration_time}" = floor ]; then CMD="benchmarks/floor.py"
  else CMD="benchmarks/iteration_time.py --algo ${ALGO:-lamps} --epochs ${EPOCHS:-1} --warmup ${WARMUP:-1}"; fi
  timeout ${PER_ENV_S:-280} python3 $CMD --env $env --seeds $seeds \
    --exploration random --out "$OUT/bench" ${BENCH_SET:-} ${TAG:+--tag $TAG} 2>&1 \
    | grep --line-buffered -v -i "warp\|warn" >>"$LOG"
done
grep -h "^{" "$LOG"
