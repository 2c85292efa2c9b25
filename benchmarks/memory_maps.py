#!/usr/bin/env python
"""How many memory mappings (``/proc/self/maps`` entries) one compiled epoch program holds on CPU.

    python benchmarks/memory_maps.py                       # tiny test config, halfcheetah, LAMPS
    python benchmarks/memory_maps.py --env ant --paper     # the paper config

XLA:CPU links each program through LLVM ORC, which maps its sections separately
(llvm/llvm-project#63236); Linux caps a process at ``vm.max_map_count`` (65530 by default), so the
count says how many programs one process can keep compiled (README, "Many configs in one CPU
process"; tests/conftest.py). Prints the counts before and after ``lower().compile()``, after a run,
and after ``jax.clear_caches()``. Linux only.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", default="halfcheetah")
  p.add_argument("--algo", default="lamps")
  p.add_argument("--paper", action="store_true", help="the paper config instead of the tests' tiny one")
  args = p.parse_args(argv)
  if not os.path.exists("/proc/self/maps"):
    print("memory_maps.py: error: needs Linux's /proc/self/maps", file=sys.stderr)
    return 2
  os.environ.setdefault("JAX_PLATFORMS", "cpu")
  sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests"))
  import jax  # pylint: disable=import-outside-toplevel
  import lazyrl  # pylint: disable=import-outside-toplevel
  from engine_helpers import exploration, memory_maps, tiny_config  # pylint: disable=import-outside-toplevel
  try:
    config = lazyrl.make_config(args.env, args.algo) if args.paper else tiny_config(args.env, args.algo)
  except lazyrl.LazyRLError as e:
    print(f"memory_maps.py: error: {e}", file=sys.stderr)
    return 2
  ex = exploration(args.env, n=config.nu_size) if config.uses_exploration else None
  state = lazyrl.init(config, jax.random.key(0), ex)
  counts = {"before_compile": memory_maps()}
  compiled = jax.jit(lazyrl.lamps_step, static_argnums=0).lower(config, state).compile()
  counts["after_compile"] = memory_maps()
  jax.block_until_ready(compiled(state))
  counts["after_run"] = memory_maps()
  del compiled
  jax.clear_caches()
  gc.collect()
  counts["after_clear_caches"] = memory_maps()
  print({"env": args.env, "algo": args.algo, "config": "paper" if args.paper else "tiny",
         "xla_flags": os.environ.get("XLA_FLAGS", ""), **counts,
         "held_by_the_program": counts["after_compile"] - counts["before_compile"]})
  return 0


if __name__ == "__main__":
  sys.exit(main())
