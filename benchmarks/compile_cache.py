"""What JAX's persistent compilation cache (``train.py --compile-cache``) saves a second process.

Runs the phases of a training process twice, each time in a fresh Python process sharing one new,
empty cache directory: imports, the default dataset, tracing and compiling the vmapped ``init``,
running it, tracing and compiling the epoch (``lamps_step_seeds``), running it. The first process
fills the cache, the second reads it. Writes ``--out``/``compile_cache_<device>[_TAG].json``.

    python benchmarks/compile_cache.py --env hopper --seeds 2 --set epoch_length=50
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PHASES = ("imports", "dataset", "trace_init", "compile_init", "run_init", "trace_epoch", "compile_epoch",
          "run_epoch")


def child(env: str, algo: str, seeds: int, overrides: list[str], cache: str) -> dict[str, float]:
  """One process's phases (seconds); run as ``compile_cache.py --child``."""
  times, t = {}, time.perf_counter()

  def mark(name):
    nonlocal t
    now = time.perf_counter()
    times[name], t = round(now - t, 3), now

  import jax
  sys.path.insert(0, os.path.join(HERE, "..", "src"))
  from lazyrl.util.cache import enable_compilation_cache
  enable_compilation_cache(cache)
  import lazyrl
  from lazyrl import config as cfg
  from lazyrl.engine import mbrl
  mark("imports")
  config = cfg.make_config(env, algo, **dict(cfg.parse_override(s) for s in overrides))
  ex = lazyrl.load_exploration(env, env=env) if config.uses_exploration else None
  mark("dataset")
  keys = jax.random.split(jax.random.key(0), seeds)
  lowered = jax.jit(jax.vmap(lambda k: lazyrl.init(config, k, ex))).lower(keys)
  mark("trace_init")
  compiled = lowered.compile()
  mark("compile_init")
  states = jax.block_until_ready(compiled(keys))
  mark("run_init")
  lowered = jax.jit(lambda s: mbrl.lamps_step_seeds(config, s)).lower(states)
  mark("trace_epoch")
  compiled = lowered.compile()
  mark("compile_epoch")
  jax.block_until_ready(compiled(states))
  mark("run_epoch")
  from iteration_time import device_name  # pylint: disable=import-outside-toplevel
  times["device"] = device_name()
  return times


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  p.add_argument("--env", default="hopper")
  p.add_argument("--algo", default="lamps")
  p.add_argument("--seeds", type=int, default=1)
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="")
  p.add_argument("--child", metavar="CACHE_DIR", help=argparse.SUPPRESS)
  args = p.parse_args(argv)
  if args.child:
    print("RESULT " + json.dumps(child(args.env, args.algo, args.seeds, args.set, args.child)), flush=True)
    return 0
  if args.seeds < 1:
    p.error("--seeds must be >= 1")
  from iteration_time import commit, write_result  # pylint: disable=import-outside-toplevel
  runs = []
  with tempfile.TemporaryDirectory(prefix="lazyrl-compile-cache-") as cache:
    for i in range(2):
      cmd = [sys.executable, os.path.abspath(__file__), "--child", cache, "--env", args.env, "--algo", args.algo,
             "--seeds", str(args.seeds)] + [x for s in args.set for x in ("--set", s)]
      env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
      out = subprocess.run(cmd, capture_output=True, text=True, env=env)
      line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
      if out.returncode != 0 or not line:
        print(f"compile_cache.py: error: process {i + 1} failed: {out.stderr.strip().splitlines()[-1:]}",
              file=sys.stderr)
        return 2
      runs.append(json.loads(line[0][len("RESULT "):]))
      print(f"[compile_cache] process {i + 1} ({'empty' if i == 0 else 'filled'} cache): "
            + ", ".join(f"{k} {runs[-1][k]:.1f}s" for k in PHASES), file=sys.stderr, flush=True)
  device = runs[0].pop("device")
  runs[1].pop("device")
  result = dict(benchmark="compile_cache", device=device, env=args.env, algo=args.algo, seeds=args.seeds,
                overrides=args.set, first=runs[0], second=runs[1],
                saved_s={k: round(runs[0][k] - runs[1][k], 3) for k in PHASES},
                commit=commit(), date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                command=" ".join(["python", "benchmarks/compile_cache.py"] + (argv if argv is not None else sys.argv[1:])))
  import jax  # pylint: disable=import-outside-toplevel
  result["jax_version"] = jax.__version__
  dev = "cpu" if device == "cpu" else "gpu"
  path = write_result(args.out, f"compile_cache_{dev}{('_' + args.tag) if args.tag else ''}.json", result)
  print(json.dumps(dict(path=path, compile_saved_s=round(result["saved_s"]["compile_init"]
                                                           + result["saved_s"]["compile_epoch"], 1))))
  return 0


if __name__ == "__main__":
  sys.exit(main())
