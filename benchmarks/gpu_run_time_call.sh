#!/usr/bin/env bash
# usage (repo root):  RUNS="new:src:5 base:.bench/base/src:5" ENV=hopper bash benchmarks/gpu_run_time_call.sh
#        RUNS="tf32:src:5 bf16:src:5:matmul_precision=bfloat16 cublas:src:5::--xla_gpu_enable_triton_gemm=false" ...
#
# benchmarks/run_time.py for several tag:source-tree:seeds[:set[:xla-flags]] entries of RUNS on one
# GPU host: the processes start together (their inits and compiles overlap on the host's cores)
# and then time their epochs one at a time (run_time.py --sync-dir), so a before/after pair is
# measured on one card in one go. Their to_first_epoch_s overlap one another's compiles: measure it
# alone (RUNS with one entry). An entry's set is one --set value; its xla-flags are XLA_FLAGS for
# that process, several joined by '+'. A source tree `levers/A,B` is this tree's src/ with the
# patches benchmarks/levers/A.patch and B.patch applied (a lever measured against its base in one go). Environment: ENV (hopper), ALGO (lamps), EPOCHS_AT ("0 75 149"),
# SET (extra --set flags for every entry, default "--set mjx_solver=fast"), OUT (runs).
# Results: $OUT/run_time/*.json and log.txt.
set -u
. "$(dirname "$0")/../tools/device_site.sh"
export PYTHONUNBUFFERED=1
OUT=${OUT:-runs}; D=$OUT/run_time; mkdir -p "$D"; LOG=$D/log.txt
SYNC=$(mktemp -d); n=$(echo ${RUNS} | wc -w)
export XLA_PYTHON_CLIENT_MEM_FRACTION=$(python3 -c "print(round(0.9 / $n, 2))")
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$LOG" 2>&1
for r in $RUNS; do
  IFS=: read -r tag src seeds extra xla <<<"$r"
  path=$PWD/$src
  if [[ $src == levers/* ]]; then
    tree=$(mktemp -d); cp -r src "$tree/src"; path=$tree/src
    for one in $(tr , ' ' <<<"${src#levers/}"); do
      patch -s -p1 -d "$tree" < benchmarks/levers/$one.patch || { echo "lever $one does not apply" >>"$LOG"; exit 1; }
    done
  fi
  ( xla=${xla//+/ }
    echo "== $(date -u +%T) $tag src=$src seeds=$seeds ${extra:+--set $extra} ${xla:+XLA_FLAGS='$xla'}" >>"$LOG"
    XLA_FLAGS="${xla:-${XLA_FLAGS:-}}" PYTHONPATH=$path:${PYTHONPATH:-} python3 benchmarks/run_time.py --env ${ENV:-hopper} --algo ${ALGO:-lamps} \
      --seeds $seeds --epochs-at ${EPOCHS_AT:-0 75 149} ${SET:---set mjx_solver=fast} ${extra:+--set $extra} \
      --tag $tag --out "$D" --sync-dir $SYNC --sync-count $n 2>&1 | grep --line-buffered -v -i "warp\|warn" \
      | sed -u "s/^/[$tag] /" >>"$LOG"
    # a process that died before its timing (killed, or a lever that does not load) still counts
    [ "${PIPESTATUS[0]}" = 0 ] || touch "$SYNC/ready.gone.$tag" ) &
done
wait
grep -h "run_time\]\|^\[.*\] {" "$LOG"
