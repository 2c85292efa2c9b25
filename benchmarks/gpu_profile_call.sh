#!/usr/bin/env bash
# usage (repo root):  bash benchmarks/gpu_profile_call.sh      (long: run it under tools/detached.sh)
#
# The GPU profile of the epoch's units (benchmarks/profile_units.py): hopper and ant at 1 and 5
# seeds, D at an early (4000 rows) and a full (150000 rows) size, then the 5-seed hopper units
# again under each XLA command-buffer setting of CMDBUF_VARIANTS. Results: $OUT/profile/*.json and
# $OUT/profile/log.txt. Environment: OUT (default runs), PROFILE_ENVS ("hopper ant"),
# CMDBUF_VARIANTS (names of the variants below to run; default "off while").
set -u
. "$(dirname "$0")/../tools/device_site.sh"
export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.95} PYTHONUNBUFFERED=1
OUT=${OUT:-runs}; D=$OUT/profile; mkdir -p "$D"; LOG=$D/log.txt
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$LOG" 2>&1
run() { echo "== $(date -u +%T) XLA_FLAGS='${XLA_FLAGS:-}' $*" >>"$LOG"
        python3 benchmarks/profile_units.py --out "$D" "$@" 2>&1 | grep --line-buffered -v -i "warp\|warn" >>"$LOG"; }
for env in ${PROFILE_ENVS:-hopper ant}; do
  units="sac_update model_step model_epoch fit"
  [ "$env" = hopper ] && units="$units env_step eval_step"
  run --env $env --seeds 1 5 --units $units
done
ALL=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN
for v in ${CMDBUF_VARIANTS:-off while}; do
  case $v in
    off) flags="--xla_gpu_enable_command_buffer=" ;;
    while) flags="--xla_gpu_enable_command_buffer=$ALL,WHILE,CONDITIONAL" ;;
    while1) flags="--xla_gpu_enable_command_buffer=$ALL,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1" ;;
  esac
  XLA_FLAGS="$flags" run --env hopper --seeds 5 --units sac_update model_step fit env_step --model-rows 150000 --tag cmdbuf_$v
done
grep -h "^\[profile\]" "$LOG"
