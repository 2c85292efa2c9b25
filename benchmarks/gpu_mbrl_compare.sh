#!/usr/bin/env bash
# usage (repo root):  bash benchmarks/gpu_mbrl_compare.sh      (long: run it under tools/detached.sh)
#
# benchmarks/mbrl_lib_compare.py on a GPU host without a package index: lazyrl's wheels from .whl/
# (tools/device_site.sh), mbrl-lib 0.2.0's from .whl-mbrl/ (fetched elsewhere with
# fetch-mbrl-wheels.sh) into .site-mbrl/, which only mbrl-lib's process sees; the image's torch.
# Environment: ENV (halfcheetah), SEEDS ("1 5"), SOLVERS ("brax"), OUT (runs).
# Results: $OUT/mbrl/*.json and log.txt.
set -u
. "$(dirname "$0")/../tools/device_site.sh"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-0.9}
OUT=${OUT:-runs}; D=$OUT/mbrl; mkdir -p "$D"; LOG=$D/log.txt
[ -d .site-mbrl/mbrl ] || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir \
  --target .site-mbrl .whl-mbrl/*.whl 2>&1 | tail -2
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$LOG" 2>&1
python3 benchmarks/mbrl_lib_compare.py --env ${ENV:-halfcheetah} --seeds ${SEEDS:-1 5} --solvers ${SOLVERS:-brax} \
  --mbrl-path .site-mbrl --out "$D" 2>&1 | grep --line-buffered -v -i "warp\|warn" >>"$LOG"
tail -n 20 "$LOG"
