#!/usr/bin/env bash
# One device call: iteration time + floor of LAMPS epochs (paper config), per env and seed counts.
# usage (device machine, repo root): BENCH="ant:1,5 halfcheetah:1,5" bash benchmarks/gpu_bench_call.sh
# BENCH_SCRIPT=floor runs benchmarks/floor.py instead (the units alone, e.g. with
# BENCH_SET="--units sac_update sac_sample"); BENCH_SET, TAG: extra flags, file-name tag.
# Results: $OUT/bench/*.json and $OUT/bench/log.txt. Each env runs in its own process with a
# wall-clock limit (PER_ENV_S), so one slow env cannot take the others' time.
set -u
. "$(dirname "$0")/../scripts/device_site.sh"
export LAZYRL_COMMIT=${LAZYRL_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null || echo unknown)}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT/bench"; LOG=$OUT/bench/log.txt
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
