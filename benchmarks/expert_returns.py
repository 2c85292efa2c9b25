#!/usr/bin/env python
"""Re-evaluates every shipped expert and writes the returns to benchmarks/results/expert_returns.json.

  python benchmarks/expert_returns.py                       # 10 deterministic episodes per expert
  python benchmarks/expert_returns.py --episodes 20 --envs ant hopper
  python benchmarks/expert_returns.py --datasets            # also build/load the default datasets

Each expert is run for ``--episodes`` full episodes (≤ 1000 steps, stopped at the first true
termination) with its mean action, on the MJX backend, by lazyrl's own jitted, vmapped evaluator
(``lazyrl.datasets.experts.evaluate``), independent of the Brax evaluator that scored it during training.
The JSON records the device, jax/brax versions, git commit and date, and, per env, the re-evaluated
return next to the return recorded in the expert's ``expert.json``. With ``--datasets`` it also
loads the env's default exploration dataset (building and caching it on first use) and records the
dataset's mean episode return (stochastic expert), i.e. the "Exploration" line of the paper's Fig. 3.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if os.path.join(ROOT, "src") not in sys.path:
  sys.path.insert(0, os.path.join(ROOT, "src"))


def _commit() -> str:
  try:
    out = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True,
                         check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", ROOT, "status", "--porcelain"], capture_output=True,
                           text=True, check=True).stdout.strip()
    return out + ("+uncommitted" if dirty else "")
  except (OSError, subprocess.CalledProcessError):
    return "unknown"


def main(argv=None) -> int:
  from lazyrl.datasets import experts  # pylint: disable=import-outside-toplevel
  from lazyrl.errors import LazyRLError  # pylint: disable=import-outside-toplevel

  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--episodes", type=int, default=10)
  p.add_argument("--envs", nargs="*", default=None, help="default: every shipped expert")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--datasets", action="store_true", help="also load/build the default datasets")
  p.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results", "expert_returns.json"))
  args = p.parse_args(argv)
  if args.episodes < 1:
    print("expert_returns.py: error: --episodes must be >= 1", file=sys.stderr)
    return 2
  envs = args.envs or list(experts.shipped_experts())
  unknown = [e for e in envs if e not in experts.EXPERT_ENVS]
  if unknown:
    print(f"expert_returns.py: error: no expert recipe for {unknown}; choices: "
          f"{', '.join(experts.EXPERT_ENVS)}", file=sys.stderr)
    return 2
  import jax  # pylint: disable=import-outside-toplevel
  from lazyrl.datasets import by_name  # pylint: disable=import-outside-toplevel
  from lazyrl.datasets import format as exploration  # pylint: disable=import-outside-toplevel

  results = {}
  commit = _commit()
  date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
  try:
    for env in envs:
      ex = experts.load_expert(env)
      t0 = time.time()
      ev = experts.evaluate(ex, episodes=args.episodes, seed=args.seed, deterministic=True)
      rec = ex.evaluation
      tr = ex.description.get("training", {})
      row = dict(return_mean=round(ev["return_mean"], 2), return_std=round(ev["return_std"], 2),
                 episodes=ev["episodes"], returns=ev["returns"], lengths=ev["lengths"],
                 seconds_with_compile=round(time.time() - t0, 1),
                 recorded_return_mean=rec.get("return_mean"), recorded_return_std=rec.get("return_std"),
                 recorded_episodes=rec.get("episodes"), recorded_device=rec.get("device"),
                 training_steps=tr.get("steps"), training_minutes=tr.get("minutes"),
                 training_device=tr.get("device"), expert_sha256=ex.checksum,
                 commit=commit, date=date)  # per row: a partial run (--envs) keeps older rows
      print(f"{env:12s} return {ev['return_mean']:9.1f} ± {ev['return_std']:7.1f} over "
            f"{ev['episodes']} episodes (recorded: {rec.get('return_mean', float('nan')):.1f} ± "
            f"{rec.get('return_std', float('nan')):.1f} over {rec.get('episodes')})", flush=True)
      if args.datasets:
        t0 = time.time()
        path = by_name.default_dataset_path(env)
        _, meta = exploration.read_exploration_file(path, env)
        home = os.path.expanduser("~")  # the JSON names no machine's home folder
        shown = "~" + path[len(home):] if path.startswith(home + os.sep) else path
        row.update(dataset_path=shown, dataset_samples=meta["count"],
                   dataset_mean_episode_return=round(meta["dataset_mean_episode_return"], 2),
                   dataset_episodes=meta["dataset_episodes"], dataset_checksum=meta["checksum"],
                   dataset_seconds=round(time.time() - t0, 1))
        print(f"{env:12s} dataset {meta['count']} transitions, mean episode return "
              f"{meta['dataset_mean_episode_return']:.1f} over {meta['dataset_episodes']} episodes",
              flush=True)
      results[env] = row
  except LazyRLError as e:
    print(f"expert_returns.py: error: {e}", file=sys.stderr)
    return 2
  import brax  # pylint: disable=import-outside-toplevel
  report = dict(device=experts.device_name(), jax_version=jax.__version__,
                brax_version=brax.__version__, commit=commit, date=date,
                episodes=args.episodes, deterministic=True, backend="mjx", seed=args.seed,
                results=results)
  os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
  old = {}
  if os.path.exists(args.out):
    try:
      with open(args.out) as f:
        old = json.load(f).get("results", {})
    except (OSError, json.JSONDecodeError):
      old = {}
  if args.envs:  # keep the other envs' rows of an earlier full run
    report["results"] = {**old, **results}
  tmp = args.out + ".tmp"
  with open(tmp, "w") as f:
    json.dump(report, f, indent=1, sort_keys=True)
    f.write("\n")
  os.replace(tmp, args.out)
  print(f"wrote {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
