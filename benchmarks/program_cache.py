"""Tracing with and without the programs of an earlier process (``lazyrl.run.program_cache``).

Two fresh processes share a new programs folder: each gets the state's shapes (the init's trace)
and traces and lowers the epoch as ``train.py`` does, without compiling. The first traces and
writes the files; the second reads them.

    python benchmarks/program_cache.py --env hopper --seeds 5 --set mjx_solver=fast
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


def child(env: str, algo: str, seeds: int, overrides: list[str], folder: str) -> dict[str, float]:
  t0 = time.perf_counter()
  from common import exploration_for
  from lazyrl import config as cfg
  from lazyrl.run import program_cache, programs
  imports = time.perf_counter() - t0
  program_cache.set_directory(folder)
  config = cfg.make_config(env, algo, **dict(cfg.parse_override(s) for s in overrides))
  ex, _ = exploration_for(config, "random")
  t0 = time.perf_counter()
  like = programs.state_shapes(config, range(seeds), ex)
  init_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  programs.cached_epoch(config, like)[1].trace(like).lower()  # what compile_epoch lowers, not compiled
  return {"imports": imports, "trace_init": init_s, "trace_epoch": time.perf_counter() - t0}


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", default="hopper")
  p.add_argument("--algo", default="lamps")
  p.add_argument("--seeds", type=int, default=5)
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--child", default=None, help=argparse.SUPPRESS)
  args = p.parse_args(argv)
  if args.child:
    print(json.dumps(child(args.env, args.algo, args.seeds, args.set, args.child)))
    return 0
  if args.seeds < 1:
    print("program_cache.py: error: --seeds must be >= 1", file=sys.stderr)
    return 2
  from lazyrl import config as cfg
  from lazyrl.errors import LazyRLError
  try:
    config = cfg.make_config(args.env, args.algo, **dict(cfg.parse_override(s) for s in args.set))
  except LazyRLError as e:
    print(f"program_cache.py: error: {e}", file=sys.stderr)
    return 2
  folder = tempfile.mkdtemp(prefix="lazyrl-programs-")
  cmd = [sys.executable, os.path.abspath(__file__), "--env", args.env, "--algo", args.algo, "--seeds",
         str(args.seeds), "--child", folder] + [a for s in args.set for a in ("--set", s)]
  runs = []
  for label in ("traced", "from_files"):
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE)
    if r.returncode != 0:
      print(f"program_cache.py: error: the {label} process failed:\n{r.stderr[-2000:]}", file=sys.stderr)
      return 1
    runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    print(f"[program_cache] {label}: " + ", ".join(f"{k} {v:.2f}s" for k, v in runs[-1].items()), file=sys.stderr)
  from common import commit, device_name, write_result
  import floor
  dev = device_name()
  result = {"env": args.env, "algo": args.algo, "seeds": args.seeds, "overrides": args.set,
            "config": config.to_dict(),
            "traced": runs[0], "from_files": runs[1], "files": sorted(os.listdir(folder)),
            "device": dev, "card": floor.device_slug(dev), "commit": commit(),
            "date": datetime.date.today().isoformat()}
  print(write_result(args.out, f"program_cache_{args.env}_{args.algo}_{args.seeds}seeds_{floor.device_slug(dev)}.json",
                     result))
  return 0


if __name__ == "__main__":
  sys.exit(main())
