#!/usr/bin/env python
"""XLA's buffer assignment of the compiled multi-seed epoch: state, temporaries, buffer copies.

    python benchmarks/memory.py --env ant --seeds 5
    python benchmarks/memory.py --env ant --seeds 1 --set sac_hidden_size=64 --set model_hidden_size=32

Compiles ``runner.epoch_seeds`` on abstract states (``jax.eval_shape``: nothing is allocated) and
prints ``compiled.memory_analysis()``: argument (state) bytes and temporary bytes, plus the number
of ``copy`` ops in the optimized HLO whose shape holds the rollout buffer's row count (whole-buffer
copies; see benchmarks/README.md, "Memory"). Compile time only: runs on any backend.
"""
from __future__ import annotations

import os
import sys

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402


def _bytes(tree) -> int:
  return int(sum(np.prod(l.shape) * l.dtype.itemsize for l in jax.tree.leaves(tree)
                 if not jax.dtypes.issubdtype(l.dtype, jax.dtypes.prng_key)))


def main(argv=None) -> int:
  from lazyrl import config as cfg
  from lazyrl.run import runner
  from lazyrl.config import ALGOS
  from lazyrl.envs.registry import env_names
  from lazyrl.errors import LazyRLError
  from lazyrl.run.cli import ArgumentParser, int_at_least
  p = ArgumentParser(prog="memory.py", description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, choices=env_names())
  p.add_argument("--algo", default="lamps", choices=ALGOS)
  p.add_argument("--seeds", type=int_at_least("--seeds", 1), default=5)
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  args = p.parse_args(argv)
  try:
    config = cfg.make_config(args.env, args.algo, **dict(cfg.parse_override(s) for s in args.set))
    exploration, _ = common.exploration_for(config, "random")
  except LazyRLError as e:
    print(f"memory.py: error: {e}", file=sys.stderr)
    return 2
  states = jax.eval_shape(lambda k: runner.init_seeds(config, k, exploration),
                          runner.seed_keys(range(args.seeds)))
  compiled = runner.epoch_seeds.lower(config, states).compile()
  m = compiled.memory_analysis()
  rows = states.rollouts.data["obs"].shape[1]
  copies = sum(1 for line in compiled.as_text().split("\n")
               if f",{rows}" in line and " copy(" in line)
  gb = 1e9
  print(f"{args.env} {args.algo} {args.seeds} seeds: state {_bytes(states) / gb:.2f} GB (rollout buffer "
        f"{_bytes(states.rollouts.data) / gb:.2f} GB, {rows} rows); arguments "
        f"{m.argument_size_in_bytes / gb:.2f} GB, temporaries {m.temp_size_in_bytes / gb:.2f} GB; "
        f"whole-buffer copy ops {copies}; commit {common.commit()}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
