#!/usr/bin/env bash
# usage (repo root):  BUDGET_MIN=8 bash tools/pointmaze_runs.sh
#   under tools/detached.sh:  BUDGET_MIN=24 bash tools/detached.sh start pm bash tools/pointmaze_runs.sh,
#                             then  bash tools/detached.sh collect pm  (until "finished")
#   on a CPU:  SEEDS=3 BUDGET_MIN=45 TRAIN_FLAGS="--set sac_hidden_size=128 ..." bash tools/pointmaze_runs.sh
#
# LAMPS vs MBPO-SysID on pointmaze with 10000 and 50000 exploration samples: two
# `train.py --algo lamps mbpo-sysid` processes (one per sample size, the two algorithms interleaved
# epoch by epoch in each) sharing one GPU (or the CPU's cores) for a wall-clock budget.
# Results: $OUT/pointmaze.tar with pointmaze/pointmaze-<samples>/{pointmaze-<algo>/{config.json,
# metrics.csv,curve.png},compare.md,compare.png,log.txt} (tools/interleaved_call.sh does the work;
# its environment variables apply: OUT, WORK, SEEDS, BUDGET_MIN, TRAIN_FLAGS; ALGOS and NAME may
# be set too).
ENVS="pointmaze:pointmaze:10000 pointmaze:pointmaze:50000" ALGOS=${ALGOS:-"lamps mbpo-sysid"} METRICS="success_rate eval_return" \
  NAME=${NAME:-pointmaze} exec bash "$(dirname "$0")/interleaved_call.sh"
