#!/usr/bin/env python
"""From ``python scripts/train.py ...`` to its first epoch, with a cold and with a warm compilation cache.

    python benchmarks/start_time.py --env hopper --seeds 5 --set mjx_solver=fast
    python benchmarks/start_time.py --env ant --seeds 5 --runs 3

Runs ``scripts/train.py --env ENV --seeds N --epochs 1`` (the progress bar and TensorBoard on, as
a user runs it) ``--runs`` times in fresh processes that share one new compilation cache: the
first starts cold, the others find the first's programs. The exploration datasets ν are made
(and cached, as train.py caches them) by this process first, so no timed run rolls them out. The first epoch starts when train.py
prints ``lazyrl: compiled ...``; each run's ``to_first_epoch_s`` is the time from starting the
process to that line. Also the epoch's own ``wall_s`` (metrics.csv) and the whole process.
Writes ``results/start_time_<env>_<algo>_<N>seeds_<card>[_<tag>].json``.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
READY = "lazyrl: compiled "


def one_start(argv: list[str], out_dir: str) -> dict:
  """One train.py process: seconds to its first epoch, its epoch's wall_s and its total."""
  cmd = [sys.executable, os.path.join(ROOT, "scripts", "train.py")] + argv + ["--out", out_dir]
  t0 = time.perf_counter()
  proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, cwd=ROOT)
  ready, tail = None, []
  for line in proc.stderr:
    if ready is None and line.startswith(READY):
      ready = time.perf_counter() - t0
    tail = (tail + [line.rstrip()])[-5:]
  code = proc.wait()
  total = time.perf_counter() - t0
  if code != 0 or ready is None:
    raise RuntimeError(f"train.py exited with {code} (first epoch seen: {ready is not None}): {' | '.join(tail)}")
  with open(os.path.join(out_dir, "metrics.csv"), newline="") as f:
    wall = max(float(r["wall_s"]) for r in csv.DictReader(f))
  return {"to_first_epoch_s": ready, "epoch_wall_s": wall, "process_s": total}


def main(argv=None) -> int:
  sys.path.insert(0, HERE)
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True)
  p.add_argument("--algo", default="lamps")
  p.add_argument("--seeds", type=int, default=5)
  p.add_argument("--runs", type=int, default=2, help="processes sharing one new cache (default 2: cold, warm)")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--exploration", default=None, help="train.py's --exploration (default: its own)")
  p.add_argument("--tag", default="")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  if args.seeds < 1 or args.runs < 1:
    print("start_time.py: error: --seeds and --runs must be >= 1", file=sys.stderr)
    return 2
  from common import commit, write_result  # pylint: disable=import-outside-toplevel
  work = tempfile.mkdtemp(prefix="lazyrl-start-")
  base = ["--env", args.env, "--algo", args.algo, "--seeds", str(args.seeds), "--epochs", "1",
          "--compile-cache", os.path.join(work, "cache")] + [x for s in args.set for x in ("--set", s)]
  if args.exploration:
    base += ["--exploration", args.exploration]
  from lazyrl import config as cfg  # pylint: disable=import-outside-toplevel
  from lazyrl.errors import LazyRLError  # pylint: disable=import-outside-toplevel
  from lazyrl.run import launch  # pylint: disable=import-outside-toplevel
  try:
    overrides = dict(cfg.parse_override(s) for s in args.set)
    plan = launch.new_runs(args.env, [args.algo], range(args.seeds), overrides, out=os.path.join(work, "nu"))
    launch.load_dataset(plan, args.exploration)  # ν made and cached before the timed runs
  except LazyRLError as e:
    print(f"start_time.py: error: {e}", file=sys.stderr)
    return 2
  runs = []
  for i in range(args.runs):
    r = one_start(base, os.path.join(work, f"run{i}"))
    r["cache"] = "cold" if i == 0 else "warm"
    runs.append(r)
    print(f"[start] run {i} ({r['cache']} cache): first epoch after {r['to_first_epoch_s']:.1f}s, "
          f"epoch {r['epoch_wall_s']:.1f}s", file=sys.stderr, flush=True)
  import jax  # pylint: disable=import-outside-toplevel
  dev = jax.devices()[0]
  device = "cpu" if dev.platform == "cpu" else dev.device_kind
  card = "cpu" if device == "cpu" else (device.split()[1].lower() if len(device.split()) > 1 else device.lower())
  result = {"env": args.env, "algo": args.algo, "seeds": args.seeds, "runs": runs,
            "to_first_epoch_s": runs[0]["to_first_epoch_s"],
            "to_first_epoch_warm_s": min((r["to_first_epoch_s"] for r in runs[1:]), default=None),
            "overrides": args.set, "device": device, "card": card, "commit": commit(),
            "date": datetime.date.today().isoformat(), "xla_flags": os.environ.get("XLA_FLAGS", "")}
  name = f"start_time_{args.env}_{args.algo}_{args.seeds}seeds_{card}{('_' + args.tag) if args.tag else ''}.json"
  write_result(args.out, name, result)
  print(json.dumps({k: result[k] for k in ("env", "seeds", "to_first_epoch_s", "to_first_epoch_warm_s", "card")}))
  return 0


if __name__ == "__main__":
  sys.exit(main())
