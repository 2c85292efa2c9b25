#!/usr/bin/env python
"""Compute per LAMPS iteration: compile time and median wall time of one epoch, per seed count.

    python benchmarks/iteration_time.py --env ant --algo lamps --seeds 1 5
    python benchmarks/iteration_time.py --env halfcheetah --seeds 1 2 --epochs 2 --set num_sac_updates_per_step=5

For each seed count: build the states (vmapped init), compile the vmapped epoch separately
(``lower().compile()``, timed apart), run ``--warmup`` epochs, then time ``--epochs`` epochs and
report the median. Writes one JSON per (env, algo, seeds, device) under ``benchmarks/results/``.
``--devices N`` spreads each seed count over N local devices (:mod:`lazyrl.run.sharding`; every seed
count must be a multiple of N); the JSON records ``devices``.
Early epochs are timed (rollout length 1 for most envs, a small model dataset); later epochs cost
more as the model-training data and the rollout length grow.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import floor  # noqa: E402  (benchmarks/floor.py: the unit operations of an epoch)
from common import commit, device_name, exploration_for, peak_memory, write_result  # noqa: E402


def bench(config, seeds: int, exploration, epochs: int, warmup: int, devices: int = 1,
          with_floor: bool = True) -> dict:
  """Init, compile and ``warmup + epochs`` epochs of ``seeds`` seeds."""
  from lazyrl.run import runner, sharding
  mesh = sharding.seed_mesh(devices, seeds)
  keys = sharding.shard_seeds(runner.seed_keys(range(seeds)), mesh)
  t0 = time.perf_counter()
  states = sharding.shard_seeds(runner.init_seeds(config, keys, exploration), mesh)
  jax.block_until_ready(states)
  init_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  compiled = runner.compile_epoch(config, states, mesh)
  compile_s = time.perf_counter() - t0
  times = []
  returns = []
  counts = []
  for i in range(warmup + epochs):
    t0 = time.perf_counter()
    states, metrics = compiled(states)
    jax.block_until_ready(metrics)
    dt = time.perf_counter() - t0
    if i >= warmup:
      times.append(dt)
      counts.append(floor.epoch_counts(config, metrics))
    returns.append(float(np.mean(metrics["eval_return"])))
    print(f"[bench] seeds={seeds} epoch {i}: {dt:.3f}s", file=sys.stderr, flush=True)
  out = {"seeds": seeds, "epoch_s": float(np.median(times)), "epoch_times_s": times,
         "compile_s": compile_s, "init_s": init_s, "peak_memory_bytes": peak_memory(devices), "devices": devices,
         "eval_returns": returns, "epoch_counts": counts, "floor_s": None, "epoch_over_floor": None}
  if with_floor:  # the unit operations, timed on the same device right after (benchmarks/floor.py)
    del compiled
    try:
      units = floor.measure_units(config, states, reps=5)
    except Exception as e:  # noqa: BLE001  (a floor that does not fit beside the state keeps the epoch's numbers)
      if not is_out_of_memory(e):
        raise
      print(f"[bench] seeds={seeds}: the floor ran out of device memory ({first_line(e, 200)})",
            file=sys.stderr, flush=True)
      out.update(floor_out_of_memory=True, floor_error=first_line(e, 500))
      return out
    floors = [floor.floor_seconds(units, c) for c in counts]
    out.update(units=units, floor_s=float(np.median([f for f, _ in floors])),
               floor_parts_s=floors[int(np.argsort([f for f, _ in floors])[len(floors) // 2])][1],
               epoch_over_floor=float(np.median([t / f for t, (f, _) in zip(times, floors)])))
    print(f"[bench] seeds={seeds} floor {out['floor_s']:.3f}s, epoch/floor {out['epoch_over_floor']:.2f}",
          file=sys.stderr, flush=True)
  return out


def first_line(e: BaseException, limit: int) -> str:
  """The error's first line, cut at ``limit`` characters (XLA's messages run on for pages)."""
  return str(e).splitlines()[0][:limit]


def is_out_of_memory(e: BaseException) -> bool:
  """True for XLA's RESOURCE_EXHAUSTED (a seed count whose state or temporaries do not fit)."""
  if isinstance(e, MemoryError):
    return True
  return isinstance(e, jax.errors.JaxRuntimeError) and (
      "RESOURCE_EXHAUSTED" in str(e) or "out of memory" in str(e).lower())


def main(argv=None) -> int:
  from lazyrl import config as cfg
  from lazyrl.run import sharding
  from lazyrl.config import ALGOS
  from lazyrl.envs.registry import env_names
  from lazyrl.errors import LazyRLError

  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, choices=env_names())
  p.add_argument("--algo", default="lamps", choices=ALGOS)
  p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
  p.add_argument("--epochs", type=int, default=3, help="timed epochs per seed count (median reported)")
  p.add_argument("--warmup", type=int, default=1, help="untimed epochs after compilation")
  p.add_argument("--devices", type=int, default=1, help="local devices to spread the seeds over (default 1)")
  p.add_argument("--exploration", default="default", help="'default' (shipped, else random), 'random' or a path")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="", help="suffix for the result file name")
  p.add_argument("--no-floor", action="store_true", help="skip the unit-operation floor (benchmarks/floor.py)")
  p.add_argument("--floor-seeds", type=int, nargs="+", metavar="N",
                 help="measure the floor only for these seed counts (default: every one)")
  args = p.parse_args(argv)
  if any(s < 1 for s in args.seeds + (args.floor_seeds or [])) or args.epochs < 1 or args.warmup < 0:
    print("iteration_time.py: error: --seeds values, --floor-seeds values and --epochs must be >= 1, --warmup >= 0",
          file=sys.stderr)
    return 2
  try:
    overrides = dict(cfg.parse_override(s) for s in args.set)
    config = cfg.make_config(args.env, args.algo, **overrides)
    exploration, source = exploration_for(config, args.exploration)
    for seeds in args.seeds:
      sharding.device_count(args.devices, seeds)
  except LazyRLError as e:
    print(f"iteration_time.py: error: {e}", file=sys.stderr)
    return 2
  dev = device_name()
  os.makedirs(args.out, exist_ok=True)
  for seeds in args.seeds:
    with_floor = not args.no_floor and (args.floor_seeds is None or seeds in args.floor_seeds)
    try:
      r = bench(config, seeds, exploration, args.epochs, args.warmup, args.devices, with_floor)
    except Exception as e:  # noqa: BLE001  (only an out-of-memory is recorded; the rest propagates)
      if not is_out_of_memory(e):
        raise
      print(f"[bench] seeds={seeds}: out of device memory ({first_line(e, 200)})",
            file=sys.stderr, flush=True)
      r = {"seeds": seeds, "epoch_s": None, "floor_s": None, "epoch_over_floor": None, "compile_s": None,
           "peak_memory_bytes": None, "devices": args.devices, "out_of_memory": True,
           "error": first_line(e, 500)}
    r.update(device=dev, env=args.env, algo=args.algo, jax_version=jax.__version__,
             commit=commit(), date=datetime.date.today().isoformat(), overrides=args.set,
             exploration=source, host=platform.node(), cpu_count=os.cpu_count(),
             xla_flags=os.environ.get("XLA_FLAGS", ""),
             epoch_length=config.epoch_length, sac_updates_per_epoch=config.epoch_length * config.num_sac_updates_per_step)
    slug = floor.device_slug(dev) + (f"x{args.devices}" if args.devices > 1 else "")
    name = f"iteration_{args.env}_{args.algo}_{seeds}seeds_{slug}{('_' + args.tag) if args.tag else ''}.json"
    write_result(args.out, name, r)
    print(json.dumps({k: r[k] for k in ("device", "devices", "env", "algo", "seeds", "epoch_s", "floor_s",
                                        "epoch_over_floor", "compile_s", "peak_memory_bytes")}))
  return 0


if __name__ == "__main__":
  sys.exit(main())
