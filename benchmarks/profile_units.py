#!/usr/bin/env python
"""GPU profile of an epoch's units: kernels per iteration, GPU-busy time, gaps and top kernels.

    python benchmarks/profile_units.py --env hopper --seeds 1 5 --model-rows 4000 150000
    python benchmarks/profile_units.py --env ant --seeds 1 5 --units sac_update model_step

Each unit of ``benchmarks/floor.py`` (and ``fit``: the real ``model_fit.fit``, early stopping
replaced by a fixed ``--fit-epochs`` model epochs) runs in its compiled scan under
``jax.profiler.trace`` (a Perfetto JSON trace); the trace's GPU stream events are then summed:

* ``kernels_per_iteration``: GPU kernels (and memcpy/memset) per iteration of the unit;
* ``busy_per_iteration_us``: time the GPU streams were busy (union of their events);
* ``span_per_iteration_us``: first event's start to last event's end, per iteration;
* ``gap_fraction``: 1 − busy / span, the share of the unit's GPU time spent between kernels
  (launch latency and host work, not arithmetic);
* ``wall_per_iteration_us``: the same run timed on the host (after a warm-up, outside the trace);
* ``top_kernels``: the kernels that take the most time, with their count per iteration.

``--model-rows`` sets the rows of model data D (the size a real run reaches at a given epoch:
``1000 + 1000 + 2000·epoch`` for the deep presets, at most ``num_steps``); the units whose work
follows D (``model_epoch``, ``fit``) are profiled at each. Writes
``results/profile_<env>_<algo>_<N>seeds_<card>.json`` (a summary; the raw traces stay in a
temporary folder unless ``--keep-traces DIR``).
"""
from __future__ import annotations

import argparse
import dataclasses
import glob
import gzip
import json
import os
import shutil
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import floor  # noqa: E402
from common import commit, device_name, exploration_for, write_result  # noqa: E402

SIZE_UNITS = ("model_epoch", "fit")  # units whose work follows the rows of D


def with_model_rows(states, rows: int):
  """The states with ``rows`` rows of model data counted as held (clipped to the ring)."""
  md = states.model_data
  n = min(rows, md.data["obs"].shape[1])  # the vmapped ring: (seeds, storage, ...)
  storage = md.data["obs"].shape[1]
  return states.replace(model_data=md.replace(size=jnp.full_like(md.size, n),
                                               ptr=jnp.full_like(md.ptr, n % storage)))


def fit_program(config, states, model_epochs: int):
  """The real ``model_fit.fit`` of every seed (vmapped) with exactly ``model_epochs`` model epochs."""
  from lazyrl.engine import model_fit
  from lazyrl.util.jax_utils import matmul_precision
  fixed = dataclasses.replace(config, num_epochs_train_model=model_epochs, patience=10 ** 9)
  seeds = int(states.env_steps.shape[0])

  def run(states, model, key):
    with matmul_precision(config):
      return jax.vmap(lambda m, d, k: model_fit.fit(fixed, m, d, k)[0])(
          model, states.model_data, jax.random.split(key, seeds))

  fresh = lambda: jax.tree.map(jnp.copy, states.model)
  compiled = jax.jit(run, donate_argnums=1).lower(states, fresh(), jax.random.key(0)).compile()
  return compiled, fresh, states, 1


def trace_events(trace_dir: str) -> tuple[list[dict], dict]:
  """The GPU stream events of the Perfetto trace in ``trace_dir`` and the names of its threads."""
  paths = glob.glob(os.path.join(trace_dir, "**", "*.trace.json.gz"), recursive=True)
  if not paths:
    raise RuntimeError(f"no *.trace.json.gz under {trace_dir}")
  with gzip.open(max(paths, key=os.path.getmtime), "rt") as f:
    trace = json.load(f)
  events = trace["traceEvents"] if isinstance(trace, dict) else trace
  procs, threads = {}, {}
  for e in events:
    if e.get("ph") == "M" and e.get("name") == "process_name":
      procs[e["pid"]] = e["args"]["name"]
    elif e.get("ph") == "M" and e.get("name") == "thread_name":
      threads[(e["pid"], e["tid"])] = e["args"]["name"]
  gpu = {p for p, n in procs.items() if "gpu" in n.lower() or "/device:" in n.lower()}
  # On a GPU process, the stream threads hold kernels and copies; other threads ("XLA Ops",
  # "XLA Modules") repeat them as ops and modules.
  streams = {k for k, n in threads.items() if k[0] in gpu and "stream" in n.lower()}
  if not streams:  # another naming: every thread of the GPU processes
    streams = {k for k in threads if k[0] in gpu}
  kept = [e for e in events if e.get("ph") == "X" and (e.get("pid"), e.get("tid")) in streams]
  names = {"processes": sorted(set(procs.values())),
           "stream_threads": sorted({threads[k] for k in streams})}
  return kept, names


def summarise(events: list[dict], iterations: int, top: int = 12) -> dict:
  """Counts, busy time (union of intervals), span and the top kernels of ``events``."""
  if not events:
    return {"kernels_per_iteration": 0}
  spans = sorted((float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0))) for e in events)
  busy, end = 0.0, -1e30
  for a, b in spans:
    if b <= end:
      continue
    busy += b - max(a, end)
    end = b
  span = max(b for _, b in spans) - spans[0][0]
  by_name: dict[str, list[float]] = {}
  for e in events:
    by_name.setdefault(e["name"], []).append(float(e.get("dur", 0)))
  total = sum(sum(v) for v in by_name.values())
  rows = sorted(by_name.items(), key=lambda kv: -sum(kv[1]))[:top]
  return {"kernels_per_iteration": len(events) / iterations,
          "busy_per_iteration_us": busy / iterations, "span_per_iteration_us": span / iterations,
          "gap_fraction": 1.0 - busy / span if span > 0 else 0.0,
          "top_kernels": [{"name": n[:120], "per_iteration": len(v) / iterations,
                           "mean_us": float(np.mean(v)), "share": sum(v) / total} for n, v in rows]}


def profile_one(compiled, fresh, unit_states, iters: int, trace_dir: str, reps: int = 3) -> dict:
  walls = floor.time_program(compiled, fresh, unit_states, reps)
  carry = jax.block_until_ready(fresh())
  with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
    jax.block_until_ready(compiled(unit_states, carry, jax.random.key(9)))
  events, names = trace_events(trace_dir)
  out = summarise(events, iters)
  out.update(wall_per_iteration_us=1e6 * float(np.median(walls)) / iters, iterations=iters,
             trace_threads=names["stream_threads"], trace_processes=names["processes"])
  return out


def main(argv=None) -> int:
  from lazyrl import config as cfg
  from lazyrl.config import ALGOS
  from lazyrl.envs.registry import env_names
  from lazyrl.errors import LazyRLError
  from lazyrl.run import runner

  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, choices=env_names())
  p.add_argument("--algo", default="lamps", choices=ALGOS)
  p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
  p.add_argument("--units", nargs="+", default=["sac_update", "model_step", "model_epoch", "fit"],
                 choices=floor.UNITS + floor.MM_UNITS + floor.SAC_PARTS + ("fit",))
  p.add_argument("--model-rows", type=int, nargs="+", default=[4000, 150000],
                 help="rows of model data D for the units whose work follows it (default 4000 150000)")
  p.add_argument("--iterations", type=int, default=50, help="scan iterations per traced unit (default 50)")
  p.add_argument("--fit-epochs", type=int, default=2, help="model epochs of the traced fit (default 2)")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--tag", default="")
  p.add_argument("--keep-traces", default="", metavar="DIR", help="keep the raw traces under DIR")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  if any(s < 1 for s in args.seeds) or args.iterations < 1 or args.fit_epochs < 1 or \
     any(r < 1 for r in args.model_rows):
    print("profile_units.py: error: --seeds, --model-rows, --iterations and --fit-epochs must be >= 1",
          file=sys.stderr)
    return 2
  try:
    config = cfg.make_config(args.env, args.algo, **dict(cfg.parse_override(s) for s in args.set))
    exploration, source = exploration_for(config, "random")
  except LazyRLError as e:
    print(f"profile_units.py: error: {e}", file=sys.stderr)
    return 2
  dev = device_name()
  root = args.keep_traces or tempfile.mkdtemp(prefix="lazyrl-profile-")
  for seeds in args.seeds:
    states = runner.init_seeds(config, runner.seed_keys(range(seeds)), exploration)
    result = {"device": dev, "env": args.env, "algo": args.algo, "seeds": seeds, "overrides": args.set,
              "jax_version": jax.__version__, "commit": commit(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "config": config.to_dict(), "units": {}}
    for name in args.units:
      for rows in (args.model_rows if name in SIZE_UNITS else [None]):
        st = states if rows is None else with_model_rows(states, rows)
        t0 = time.perf_counter()
        if name == "fit":
          program = fit_program(config, st, args.fit_epochs)
        else:
          program = floor.unit_program(config, floor.prepare_states(st), name,
                                       iters=min(args.iterations, 10) if name == "model_epoch" else args.iterations)
        compile_s = time.perf_counter() - t0
        label = name if rows is None else f"{name}@{rows}"
        r = profile_one(*program, trace_dir=os.path.join(root, f"{seeds}_{label}"))
        r["compile_s"] = compile_s
        if name == "fit":
          r["model_epochs"] = args.fit_epochs
        result["units"][label] = r
        print(f"[profile] seeds={seeds} {label}: wall {r['wall_per_iteration_us']:.1f} us/it, "
              f"{r['kernels_per_iteration']:.1f} kernels/it, busy {r.get('busy_per_iteration_us', 0):.1f} us, "
              f"gaps {100 * r.get('gap_fraction', 0):.0f}%", file=sys.stderr, flush=True)
        del program
    name = (f"profile_{args.env}_{args.algo}_{seeds}seeds_{floor.device_slug(dev)}"
            f"{('_' + args.tag) if args.tag else ''}.json")
    write_result(args.out, name, result)
  if not args.keep_traces:
    shutil.rmtree(root, ignore_errors=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
