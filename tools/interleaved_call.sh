#!/usr/bin/env bash
# usage (repo root):  ENVS="ENV[:EXPLORATION] ..." NAME=NAME [ALGOS="A B ..."] [BUDGET_MIN=M] \
#                       [SEEDS=N] [TRAIN_FLAGS="..."] [METRICS="m ..."] bash tools/interleaved_call.sh
#   e.g. ENVS="halfcheetah hopper" ALGOS="lamps lamps-mm mbpo-sysid" NAME=lamps-mm BUDGET_MIN=8.3 \
#          TRAIN_FLAGS="--set mjx_solver=fast" bash tools/interleaved_call.sh
#
# `train.py --algo A B C` (several algorithms interleaved in one process, the same epochs for each)
# per env for a wall-clock budget, then the side-by-side table and plot per env (compare_runs.py).
# An ENVS entry is ENV or ENV:EXPLORATION (train.py's --exploration, e.g. pointmaze:pointmaze:50000;
# its folder is then ENV-<samples>). Environment: ALGOS ("lamps lamps-mm mbpo-sysid"), SEEDS (5),
# BUDGET_MIN (8.5; each train.py gets SIGINT a minute after it), OUT (where $NAME.tar goes, default
# runs), WORK (the runs' folder, default ${TMPDIR:-/tmp}/lazyrl-interleaved), METRICS (the compared
# metrics.csv columns, default eval_return), TRAIN_FLAGS (more train.py flags), LAZYRL_COMMIT (the
# commit recorded in device.txt, default git's HEAD).
# With several ENVS, one process per entry runs at the same time (each gets 0.9/len(ENVS) of the GPU's
# memory; they are time-sliced on the card, their compiles overlap on the host's cores).
# Results: one file, $OUT/$NAME.tar, holding $NAME/device.txt (card, commit, commands) and per entry
# $NAME/<folder>/{<env>-<algo>/{config.json,metrics.csv,curve.png},compare.md,compare.png,log.txt}.
# No checkpoints are written (--checkpoint-every 100000).
# On a GPU host with wheels in .whl/ (see tools/README.md) it installs them first (tools/device_site.sh).
# A budget longer than the connection to the host lasts: run it under tools/detached.sh.
set -u
for v in NAME ENVS; do
  [ -n "${!v:-}" ] || { echo "interleaved_call.sh: error: set $v (usage: ENVS=\"ENV ...\" NAME=NAME bash tools/interleaved_call.sh)" >&2; exit 2; }
done
OUT=${OUT:-runs}; WORK=${WORK:-${TMPDIR:-/tmp}/lazyrl-interleaved}; RES=$WORK/$NAME
. "$(dirname "$0")/device_site.sh"
export PYTHONUNBUFFERED=1
ALGOS=${ALGOS:-"lamps lamps-mm mbpo-sysid"}
N=$(echo $ENVS | wc -w)
if [ "$N" -gt 1 ] && command -v nvidia-smi >/dev/null; then
  export XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-$(python3 -c "print(round(0.9 / $N, 2))")}
fi
rm -rf "$RES"; mkdir -p "$RES" "$OUT"
HARD=$(python3 -c "print(int(60 * ${BUDGET_MIN:-8.5}) + 60)")  # SIGINT a minute after the budget
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || lscpu | grep "Model name"
  echo "commit ${LAZYRL_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null || echo unknown)}"; echo "start $(date -u +%FT%TZ)"
  echo "XLA_PYTHON_CLIENT_MEM_FRACTION=${XLA_PYTHON_CLIENT_MEM_FRACTION:-}"; } > "$RES/device.txt"
folder() { local env=${1%%:*}; [ "$1" = "$env" ] && echo "$env" || echo "$env-${1##*:}"; }
PIDS=()
for entry in $ENVS; do
  env=${entry%%:*}; expl=""; [ "$entry" != "$env" ] && expl=${entry#*:}; dir=$RES/$(folder "$entry")
  mkdir -p "$dir"
  CMD="python3 scripts/train.py --env $env --algo $ALGOS --seeds ${SEEDS:-5} ${expl:+--exploration $expl} --out $dir --budget-minutes ${BUDGET_MIN:-8.5} --checkpoint-every 100000 ${TRAIN_FLAGS:-}"
  echo "$CMD" >> "$RES/device.txt"
  ( timeout -s INT -k 20 "$HARD" $CMD 2>&1 | sed -u 's/\r/\n/g' | grep --line-buffered -v -i "warp\|warn" > "$dir/log.txt" ) &
  PIDS+=($!)
done
for p in "${PIDS[@]}"; do wait "$p"; done
echo "end $(date -u +%FT%TZ)" >> "$RES/device.txt"
for entry in $ENVS; do
  env=${entry%%:*}; f=$(folder "$entry"); dir=$RES/$f
  python3 scripts/compare_runs.py "$dir"/$env-* $(for m in ${METRICS:-eval_return}; do echo --metric $m; done) --out "$dir" --title "$f, ${SEEDS:-5} seeds" 2>&1 \
    | grep -v -i "warp" | sed -n '3,8p'
  grep -E "lazyrl:|stopping|error|done" "$dir/log.txt" | tail -4; grep "epoch/s" "$dir/log.txt" | tail -1
done
tar -C "$WORK" -cf "$OUT/$NAME.tar" "$NAME" && echo "packed: $OUT/$NAME.tar"
