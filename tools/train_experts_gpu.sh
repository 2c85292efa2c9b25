#!/usr/bin/env bash
# usage (repo root):  bash tools/train_experts_gpu.sh OUTDIR [SCALE]
#
# Trains the five shipped experts on one GPU with Brax's trainers (make_exploration.py's default per
# env, lazyrl.datasets.expert_training.DEFAULT_TRAINER: SAC for hopper and walker2d, PPO for the
# others; LAZYRL_EXPERT_EXTRA="--trainer ppo" forces one).
#
# All five trainings run at once, as five processes sharing the GPU (each gets 17% of its memory):
# their XLA compiles overlap on the host's cores and their small MJX kernels interleave on the GPU.
# LAZYRL_EXPERT_SEQUENTIAL=1 trains them one after another instead, each alone on the GPU (75% of
# its memory; sharing the GPU can crash halfcheetah's and walker2d's trainings in Brax's
# evaluator); run it under tools/detached.sh when the sum of the budgets outlasts the connection
# to the host.
# Each stops at its own wall-clock budget (minutes below, times SCALE), at the first evaluation after
# which another epoch would overrun it; every evaluation (128 deterministic episodes, Brax's
# evaluator) checkpoints the policy, so a run cut short still leaves its latest expert. A training
# process still running LAZYRL_EXPERT_GRACE_SECONDS (150) after its budget is stopped (SIGINT);
# LAZYRL_EXPERT_HARD_SECONDS, if set, is instead the one limit of every process run at once.
# OUTDIR receives log.txt (all progress) and experts.tar (<env>/policy.msgpack + expert.json),
# refreshed every 20 s while training runs.
# Environment: LAZYRL_EXPERT_ENVS (the envs, default all five), LAZYRL_EXPERT_WORK (the work folder,
# default ${TMPDIR:-/tmp}/lazyrl-experts), LAZYRL_EXPERT_SEQUENTIAL, LAZYRL_EXPERT_GRACE_SECONDS,
# LAZYRL_EXPERT_HARD_SECONDS, LAZYRL_EXPERT_EXTRA (more make_exploration.py flags),
# XLA_PYTHON_CLIENT_MEM_FRACTION (overrides the memory shares above).
# On a GPU host with wheels in .whl/ (see tools/README.md) it installs them first (tools/device_site.sh).
set -uo pipefail
[ $# -ge 1 ] || { echo "train_experts_gpu.sh: error: usage: train_experts_gpu.sh OUTDIR [SCALE]" >&2; exit 2; }
. "$(dirname "$0")/device_site.sh"
OUTDIR=$1
SCALE=${2:-1.0}
WORK=${LAZYRL_EXPERT_WORK:-${TMPDIR:-/tmp}/lazyrl-experts}
ENVS=${LAZYRL_EXPERT_ENVS:-"humanoid ant halfcheetah walker2d hopper"}
declare -A MINUTES=([humanoid]=7.4 [ant]=7.0 [halfcheetah]=6.6 [walker2d]=6.4 [hopper]=6.0)
mkdir -p "$OUTDIR" "$WORK"
# Train from a frozen copy of the package whose __init__ imports nothing: the trainings need only
# lazyrl.datasets.expert_training and the layers below it (config, envs, util, errors), and edits
# of the checkout while they run do not reach them.
SNAP=$WORK/.src
rm -rf "$SNAP" && mkdir -p "$SNAP" && cp -r src/lazyrl "$SNAP/lazyrl"
echo '"""lazyrl (frozen copy for the expert campaign)."""' >"$SNAP/lazyrl/__init__.py"
export PYTHONPATH="$SNAP${PYTHONPATH:+:$PYTHONPATH}"
LOG="$OUTDIR/log.txt"
SEQUENTIAL=${LAZYRL_EXPERT_SEQUENTIAL:-0}
GRACE=${LAZYRL_EXPERT_GRACE_SECONDS:-150}
if [ "$SEQUENTIAL" = 1 ]; then DEFAULT_FRACTION=0.75; else DEFAULT_FRACTION=0.17; fi
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$DEFAULT_FRACTION}

{
  echo "== $(date -u +%FT%TZ) campaign start: envs=[$ENVS] scale=$SCALE sequential=$SEQUENTIAL"
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1 || true
  python3 -c "import jax, brax, mujoco; print('jax', jax.__version__, 'brax', brax.__version__, 'mujoco', mujoco.__version__, jax.devices())" 2>&1 | grep -v -i warp
  python3 -m pip list 2>/dev/null | grep -i -E '^(tensorstore|protobuf|msgpack|scipy) ' || true
} >>"$LOG" 2>&1

pack() {  # atomic refresh of OUTDIR/experts.tar
  tar -C "$WORK" --exclude=./.src -cf "$OUTDIR/.experts.tar.tmp" . 2>/dev/null && mv -f "$OUTDIR/.experts.tar.tmp" "$OUTDIR/experts.tar"
}
( while sleep 20; do pack; done ) >/dev/null 2>&1 &  # holds none of the caller's pipes
PACKER=$!

train_one() {  # train_one ENV MINUTES HARD_SECONDS: one Brax training, its lines tagged [ENV]
  timeout -s INT "$3" python3 scripts/make_exploration.py --env "$1" --train-only --expert-out "$WORK/$1" \
    --minutes "$2" --seed 0 --overwrite ${LAZYRL_EXPERT_EXTRA:-} 2>&1 \
    | grep --line-buffered -v -i -E 'warp|warnings.warn|not actively being maintained|deprecat' \
    | sed -u "/^\[$1\]/! s/^/[$1] /"
}
tail -n +1 -f "$LOG" --pid=$$ &
TAILER=$!
PIDS=()
for env in $ENVS; do
  m=$(python3 -c "print(round(${MINUTES[$env]} * $SCALE, 3))")
  if [ "$SEQUENTIAL" = 1 ]; then
    echo "== $(date -u +%FT%TZ) $env: $m minutes alone" >>"$LOG"
    train_one "$env" "$m" "$(python3 -c "print(int($m * 60 + $GRACE))")" >>"$LOG"
  else
    train_one "$env" "$m" "${LAZYRL_EXPERT_HARD_SECONDS:-$(python3 -c "print(int($m * 60 + $GRACE))")}" >>"$LOG" &
    PIDS+=($!)
  fi
done
for p in ${PIDS[@]+"${PIDS[@]}"}; do wait "$p"; done
kill "$PACKER" 2>/dev/null
pack
echo "== $(date -u +%FT%TZ) campaign done" >>"$LOG"
sleep 1
kill "$TAILER" 2>/dev/null
ls -la "$WORK"/* >>"$LOG" 2>&1
exit 0
