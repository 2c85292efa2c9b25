#!/usr/bin/env bash
# usage (repo root):  PROCS=5 SEEDS_EACH=1 bash benchmarks/gpu_mps_call.sh
#        MPS=0 PROCS=5 ... (the same processes time-sliced, without MPS)
#
# Several runs sharing one GPU: PROCS processes of benchmarks/run_time.py (SEEDS_EACH seeds vmapped
# in each) compile side by side, wait for one another, then time the same epochs at the same time
# (run_time.py --sync-together). With MPS=1 (the default) they are clients of one CUDA MPS server
# (nvidia-cuda-mps-control), so their kernels can run on the card at once; without it the driver
# time-slices them. Each process's JSON records its epoch times and the wall span of its timed
# epochs; the span from the first start to the last end, against one process's span alone (a
# RUNS entry of gpu_run_time_call.sh), is what sharing the card buys. Environment: ENV (hopper),
# ALGO (lamps), EPOCHS_AT ("0 75 149"), SET ("--set mjx_solver=fast"), OUT (runs).
# Results: $OUT/mps/*.json and log.txt.
set -u
. "$(dirname "$0")/../tools/device_site.sh"
export PYTHONUNBUFFERED=1
OUT=${OUT:-runs}; D=$OUT/mps; mkdir -p "$D"; LOG=$D/log.txt
PROCS=${PROCS:-5}; SEEDS_EACH=${SEEDS_EACH:-1}; MPS=${MPS:-1}
SYNC=$(mktemp -d)
export XLA_PYTHON_CLIENT_MEM_FRACTION=$(python3 -c "print(round(0.9 / $PROCS, 2))")
nvidia-smi --query-gpu=name,memory.total,driver_version,compute_mode --format=csv,noheader >>"$LOG" 2>&1
mode=time-sliced
if [ "$MPS" = 1 ]; then
  if command -v nvidia-cuda-mps-control >/dev/null; then
    export CUDA_MPS_PIPE_DIRECTORY=$(mktemp -d) CUDA_MPS_LOG_DIRECTORY=$(mktemp -d)
    if nvidia-cuda-mps-control -d >>"$LOG" 2>&1; then mode=mps; else echo "MPS server did not start" >>"$LOG"; fi
  else
    echo "nvidia-cuda-mps-control not found: time-sliced" >>"$LOG"
  fi
fi
tag=${TAG:-${mode}${PROCS}x${SEEDS_EACH}}
echo "== $(date -u +%T) $PROCS processes x $SEEDS_EACH seeds, $mode" >>"$LOG"
for i in $(seq 1 "$PROCS"); do
  ( python3 benchmarks/run_time.py --env ${ENV:-hopper} --algo ${ALGO:-lamps} --seeds "$SEEDS_EACH" \
      --epochs-at ${EPOCHS_AT:-0 75 149} ${SET:---set mjx_solver=fast} --tag "${tag}_p$i" --out "$D" \
      --sync-dir "$SYNC" --sync-count "$PROCS" --sync-together 2>&1 \
      | grep --line-buffered -v -i "warp\|warn" | sed -u "s/^/[p$i] /" >>"$LOG"
    [ "${PIPESTATUS[0]}" = 0 ] || touch "$SYNC/ready.gone.p$i" ) &  # a process that died counts
done
wait
[ "$mode" = mps ] && echo quit | nvidia-cuda-mps-control
python3 - "$D" "$tag" <<'EOF' | tee -a "$LOG"
import glob, json, sys
rs = [json.load(open(f)) for f in sorted(glob.glob(f"{sys.argv[1]}/run_time_*_{sys.argv[2]}_p*.json"))]
if rs:
  lo, hi = min(r["timed_span"][0] for r in rs), max(r["timed_span"][1] for r in rs)
  print(json.dumps({"tag": sys.argv[2], "processes": len(rs), "seeds_each": rs[0]["seeds"],
                    "timed_wall_s": hi - lo, "epoch_s": [r["epoch_s"] for r in rs]}))
EOF
