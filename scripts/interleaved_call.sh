#!/usr/bin/env bash
# One device call of `train.py --algo A B C` (several algorithms interleaved in one process, same
# epochs for each) for a wall-clock budget, then the side-by-side table and plot: the campaign behind
# results/lamps-mm/ (issue #8).
#
# usage (device machine, repo root): ENV=halfcheetah ALGOS="lamps lamps-mm mbpo-sysid" NAME=lamps-mm-halfcheetah \
#          BUDGET_MIN=8.8 TRAIN_FLAGS="--set mjx_solver=fast" bash scripts/interleaved_call.sh
#   SEEDS (5), OUT (/tmp/out), WORK (/tmp/interleaved)
# Results: one file, $OUT/$NAME.tar, holding $NAME/<env>-<algo>/{config.json,metrics.csv,curve.png},
# $NAME/compare.{md,png}, $NAME/log.txt and $NAME/device.txt (card, commit, command). No checkpoints.
set -u
. "$(dirname "$0")/device_site.sh"
export PYTHONUNBUFFERED=1
NAME=${NAME:?set NAME}; ENV=${ENV:?set ENV}; ALGOS=${ALGOS:-"lamps lamps-mm mbpo-sysid"}
OUT=${OUT:-/tmp/out}; WORK=${WORK:-/tmp/interleaved}; RES=$WORK/$NAME
rm -rf "$RES"; mkdir -p "$RES" "$OUT"
CMD="python3 scripts/train.py --env $ENV --algo $ALGOS --seeds ${SEEDS:-5} --out $RES --budget-minutes ${BUDGET_MIN:-8.5} --checkpoint-every 100000 ${TRAIN_FLAGS:-}"
{ nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || lscpu | grep "Model name"
  echo "commit ${LAZYRL_COMMIT:-$(git rev-parse --short HEAD 2>/dev/null || echo unknown)}"; echo "start $(date -u +%FT%TZ)"; echo "$CMD"; } > "$RES/device.txt"
# a hard stop a minute after the budget (SIGINT: train.py exits between epochs, metrics.csv kept)
timeout -s INT -k 20 $(python3 -c "print(int(60 * ${BUDGET_MIN:-8.5}) + 60)") $CMD 2>&1 \
  | sed -u 's/\r/\n/g' | grep --line-buffered -v -i "warp\|warn" > "$RES/log.txt"
echo "end $(date -u +%FT%TZ)" >> "$RES/device.txt"
python3 scripts/compare_runs.py "$RES"/$ENV-* --metric eval_return --out "$RES" --title "$ENV, ${SEEDS:-5} seeds" 2>&1 | grep -v -i "warp" | tail -20
tar -C "$WORK" -cf "$OUT/$NAME.tar" "$NAME" && echo "packed: $OUT/$NAME.tar"
grep -E "lazyrl:|stopping|error|done" "$RES/log.txt" | tail -6; grep "epoch/s" "$RES/log.txt" | tail -1
