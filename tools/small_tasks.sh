#!/usr/bin/env bash
# usage (repo root):  bash tools/small_tasks.sh run TASK [FIRST_SEED [SEEDS [ALGO]]]
#                     bash tools/small_tasks.sh compare TASK
#   e.g. two processes on a 2-core CPU:  bash tools/small_tasks.sh run reacher 0 3 &
#                                        bash tools/small_tasks.sh run reacher 3 2; wait
#                                        bash tools/small_tasks.sh compare reacher
#   or one process per algorithm (a GPU host, a many-core CPU):
#       for a in lamps mbpo-sysid mbpo-sysid-2x mbpo; do bash tools/small_tasks.sh run pusher 0 5 $a & done; wait
#
# The small-task comparison (docs/small_tasks.md, results/small-tasks/): LAMPS, MBPO-SysID,
# MBPO-SysID 2x and MBPO on TASK (inverted_double_pendulum, reacher or pusher), each to the task's
# num_steps, interleaved epoch by epoch in one train.py process, at the sizes in SIZES below (the
# same for all four algorithms; MBPO-SysID 2x doubles the rollouts and updates given, as always),
# pusher on the generalized backend (backend_of).
# `run` trains seeds FIRST_SEED..FIRST_SEED+SEEDS-1 (default 0 and 5) into $RUNS/TASK/seeds-A-B; run
# again with the same arguments, it resumes that folder from its last checkpoint. Given one ALGO, it
# trains only that one, into $RUNS/TASK/seeds-A-B/TASK-ALGO as the interleaved run lays it out (log
# seeds-A-B.ALGO.log), so that one process per algorithm can share the seeds' folder. `compare` copies
# every seeds-* folder's runs (config.json, metrics.csv, curve.png) and log to
# $RESULTS/TASK/seeds-A-B/ and merges them (scripts/compare_runs.py: one entry per algorithm, the
# union of the seeds) into $RESULTS/TASK/compare.md and compare.png.
# Environment: RUNS (default runs/small-tasks), RESULTS (default results/small-tasks), FLAGS (more
# train.py flags, e.g. --budget-minutes 100 to stop before an epoch that would end later); XLA_FLAGS,
# when set, is written into the log beside the command.
set -u
. "$(dirname "$0")/device_site.sh"   # a GPU host without a package index: .whl/ -> .site/
PY=python; command -v python >/dev/null || PY=python3
SIZES="--set sac_hidden_size=128 --set num_sac_updates_per_step=5 --set effective_model_rollouts_per_step=100 --set model_hidden_size=64 --set num_epochs_train_model=5"
# pusher on Brax's generalized backend: MJX's pusher step is 10-100x slower on a CPU at these
# batches (benchmarks/results/backends_cpu_pusher.json, docs/small_tasks.md).
backend_of() { [ "$1" = pusher ] && echo "--backend generalized"; }
ALGOS="lamps mbpo-sysid mbpo-sysid-2x mbpo"
TASKS="inverted_double_pendulum reacher pusher"
RUNS=${RUNS:-runs/small-tasks}; RESULTS=${RESULTS:-results/small-tasks}
die() { echo "small_tasks.sh: error: $*" >&2; exit 2; }
[ $# -ge 2 ] || die "usage: small_tasks.sh run TASK [FIRST_SEED [SEEDS [ALGO]]] | compare TASK"
verb=$1; task=$2
case " $TASKS " in *" $task "*) ;; *) die "unknown task '$task' (valid: ${TASKS// /, })" ;; esac
case $verb in
  run)
    first=${3:-0}; n=${4:-5}; shift $(($# < 4 ? $# : 4)); algos=${*:-$ALGOS}
    [[ $first =~ ^[0-9]+$ && $n =~ ^[1-9][0-9]*$ ]] || die "FIRST_SEED must be >= 0 and SEEDS >= 1, got '$first' '$n'"
    for a in $algos; do
      case " $ALGOS " in *" $a "*) ;; *) die "unknown algorithm '$a' (valid: ${ALGOS// /, })" ;; esac
    done
    dir=$RUNS/$task/seeds-$first-$((first + n - 1)); mkdir -p "$RUNS/$task" || exit 1
    set -- $algos; log=$dir.log; out=$dir; check=$dir/$task-$1/config.json
    if [ $# -eq 1 ] && [ "$algos" != "$ALGOS" ]; then log=$dir.$1.log; out=$dir/$task-$1; fi
    if [ -f "$check" ]; then
      CMD="$PY scripts/train.py --resume $out --no-progress ${FLAGS:-}"
    else
      CMD="$PY scripts/train.py --env $task --algo $algos --seed $first --seeds $n --out $out $(backend_of "$task") $SIZES --no-progress ${FLAGS:-}"
    fi
    echo "$(date -u +%FT%TZ) commit ${LAZYRL_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null || echo unknown)}: ${XLA_FLAGS:+XLA_FLAGS=$XLA_FLAGS }$CMD" >> "$log"
    export PYTHONUNBUFFERED=1
    $CMD 2>&1 | grep --line-buffered -v -i "warp" >> "$log"
    rc=${PIPESTATUS[0]}; echo "$(date -u +%FT%TZ) rc $rc" >> "$log"; exit "$rc" ;;
  compare)
    parts=("$RUNS/$task"/seeds-*/)
    [ -d "${parts[0]}" ] || die "no runs of $task under $RUNS/$task (run: small_tasks.sh run $task)"
    for part in "${parts[@]}"; do
      name=$(basename "$part"); mkdir -p "$RESULTS/$task/$name"
      cp "$RUNS/$task/$name.log" "$RESULTS/$task/$name/log.txt" 2>/dev/null
      for l in "$RUNS/$task/$name".*.log; do  # one log per algorithm: log.ALGO.txt
        [ -f "$l" ] && { b=${l##*/}; b=${b#"$name."}; cp "$l" "$RESULTS/$task/$name/log.${b%.log}.txt"; }
      done
      for run in "$part"$task-*/; do
        dest=$RESULTS/$task/$name/$(basename "$run"); mkdir -p "$dest"
        cp "$run"config.json "$run"metrics.csv "$dest"/ && cp "$run"curve.png "$dest"/ 2>/dev/null
      done
    done
    exec $PY scripts/compare_runs.py "$RESULTS/$task"/seeds-*/$task-* --out "$RESULTS/$task" --title "$task, 4 algorithms" ;;
  *) die "unknown verb '$verb' (valid: run, compare)" ;;
esac
