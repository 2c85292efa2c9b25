#!/usr/bin/env python3
"""Run several ``scripts/train.py`` jobs side by side on one machine until a deadline.

    python3 tools/parallel_runs.py --out DIR --deadline-min 22 \
        --job hopper-lamps-s2 "--env hopper --algo lamps --seed 2 --seeds 1" \
        --job hopper-mbpo-sysid-s2 "--env hopper --algo mbpo-sysid --seed 2 --seeds 1"

Each job is ``python3 scripts/train.py ARGS --out DIR/NAME --no-progress --checkpoint-every
100000`` with its output in ``DIR/NAME.log``. Jobs are listed in priority order. Every
``--poll-s`` seconds each job's finishing time is projected from its ``metrics.csv`` (epochs
left times the median of its last three epochs after epoch 0, times ``--margin``); while some job
is projected to miss the deadline, the lowest-priority such job is stopped, and the others are
given ``--settle-s`` seconds to speed up before the next decision. A job still running at the
deadline is stopped. A stopped job did not reach its run length: its metrics are kept for its
epoch times only. ``DIR/jobs.json`` says, per job, its command, epochs done and how it ended.

GPU memory: every job gets ``0.9 / len(jobs)`` of the card (``XLA_PYTHON_CLIENT_MEM_FRACTION``)
unless that variable is set.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import signal
import statistics
import subprocess
import sys
import time


def _parse(argv):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--out", required=True, help="results folder (one sub-folder and log per job)")
  p.add_argument("--deadline-min", type=float, required=True, help="minutes from now at which every job must be done")
  p.add_argument("--job", nargs=2, action="append", required=True, metavar=("NAME", "ARGS"),
                 help="a job: its folder name and train.py's arguments (with --epochs N), highest priority first")
  p.add_argument("--deadline-file", help="a file holding minutes (from the start) that replace --deadline-min "
                                          "while it runs; read at every poll")
  p.add_argument("--poll-s", type=float, default=20.0)
  p.add_argument("--settle-s", type=float, default=90.0)
  p.add_argument("--margin", type=float, default=1.1, help="factor on the projected remaining time")
  return p.parse_args(argv)


def _epochs_of(args: list[str]) -> int:
  if "--epochs" not in args:
    raise SystemExit("parallel_runs.py: error: every job needs --epochs N (the run length to reach)")
  return int(args[args.index("--epochs") + 1])


def _epoch_walls(folder: str) -> list[float]:
  """Wall seconds of each finished epoch (one value per epoch, from its first row)."""
  path = os.path.join(folder, "metrics.csv")
  if not os.path.exists(path):
    return []
  walls = {}
  with open(path) as f:
    for row in csv.DictReader(f):
      walls.setdefault(int(row["epoch"]), float(row["wall_s"]))
  return [walls[e] for e in sorted(walls)]


def main(argv=None) -> int:
  a = _parse(argv)
  os.makedirs(a.out, exist_ok=True)
  t0 = time.time()
  deadline = t0 + 60.0 * a.deadline_min
  env = dict(os.environ, PYTHONUNBUFFERED="1")
  env.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", str(round(0.9 / len(a.job), 2)))
  jobs = []
  for name, arg_text in a.job:
    args = shlex.split(arg_text)
    cmd = [sys.executable, "scripts/train.py", *args, "--out", os.path.join(a.out, name), "--no-progress",
           "--checkpoint-every", "100000"]
    log = open(os.path.join(a.out, f"{name}.log"), "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    jobs.append(dict(name=name, cmd=shlex.join(cmd), epochs=_epochs_of(args), proc=proc, log=log, ended=None))
  last_kill = 0.0

  def stop(job, why):
    os.killpg(job["proc"].pid, signal.SIGINT)
    try:
      job["proc"].wait(timeout=30)
    except subprocess.TimeoutExpired:
      os.killpg(job["proc"].pid, signal.SIGKILL)
      job["proc"].wait()
    job["ended"] = why
    print(f"{time.time() - t0:7.0f}s stopped {job['name']}: {why}", flush=True)

  while True:
    now = time.time()
    if a.deadline_file and os.path.exists(a.deadline_file):
      try:
        minutes = float(open(a.deadline_file).read())
        if minutes != a.deadline_min:
          print(f"{now - t0:7.0f}s deadline now {minutes} min", flush=True)
          a.deadline_min, deadline = minutes, t0 + 60.0 * minutes
      except ValueError:
        pass
    alive = []
    for job in jobs:
      if job["ended"] is None and job["proc"].poll() is not None:
        job["ended"] = f"exited rc {job['proc'].returncode}"
        print(f"{now - t0:7.0f}s {job['name']}: {job['ended']}", flush=True)
      if job["ended"] is None:
        alive.append(job)
    if not alive:
      break
    if now >= deadline:
      for job in alive:
        stop(job, "deadline")
      break
    late = []
    for job in alive:
      walls = _epoch_walls(os.path.join(a.out, job["name"]))
      job["done"] = len(walls)
      if len(walls) < 2:
        continue
      per_epoch = statistics.median(walls[1:][-3:])
      finish = now + a.margin * per_epoch * (job["epochs"] - len(walls))
      job["projected_min"] = round((finish - t0) / 60, 1)
      if finish > deadline:
        late.append(job)
    print(f"{now - t0:7.0f}s " + "  ".join(f"{j['name']} {j.get('done', 0)}/{j['epochs']}"
                                           f" (ends {j.get('projected_min', '?')} min)" for j in alive), flush=True)
    if late and now - last_kill >= a.settle_s:
      stop(late[-1], f"projected to end at {late[-1]['projected_min']} min, after the deadline "
                     f"({a.deadline_min} min)")
      last_kill = now
    time.sleep(a.poll_s)
  summary = [dict(name=j["name"], cmd=j["cmd"], epochs=j["epochs"],
                  epochs_done=len(_epoch_walls(os.path.join(a.out, j["name"]))), ended=j["ended"]) for j in jobs]
  with open(os.path.join(a.out, "jobs.json"), "w") as f:
    json.dump(summary, f, indent=1)
  for s in summary:
    print(f"{s['name']}: {s['epochs_done']}/{s['epochs']} epochs, {s['ended']}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
