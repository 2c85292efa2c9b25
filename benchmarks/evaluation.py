"""The end-of-epoch evaluation (``lazyrl.engine.mbrl.evaluate``) timed alone, per env.

An epoch ends with ``num_eval_episodes`` mean-action episodes of ``episode_length`` steps per seed
(docs/algorithm.md §1.5 step 6), vmapped over episodes and seeds. It times that jitted, vmapped
call for each env with an untrained actor (its episodes end within a few steps, the case in which
the steps after an episode's end weigh most), compile apart, median of ``--repeats``, and writes
one JSON file in ``--out`` (default ``benchmarks/results/``).

    python benchmarks/evaluation.py --envs hopper ant inverted_double_pendulum --seeds 5 --episodes 5
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import sys
import time

import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))

from lazyrl.config import make_config, parse_override  # noqa: E402
from lazyrl.engine import mbrl  # noqa: E402
from lazyrl.envs import registry  # noqa: E402
from lazyrl.errors import LazyRLError  # noqa: E402
from common import commit as commit_id, device_name, write_rows_result  # noqa: E402


def measure(config, seeds: int, episodes: int, repeats: int) -> dict:
  keys = jax.random.split(jax.random.key(0), seeds)
  states = jax.jit(jax.vmap(lambda k: mbrl.init(config, k, None)))(keys)
  fn = jax.jit(jax.vmap(lambda s, k: mbrl.evaluate(config, s, k, episodes)["returns"]))
  t0 = time.perf_counter()
  compiled = fn.lower(states, keys).compile()
  compile_s = time.perf_counter() - t0
  returns = np.asarray(jax.block_until_ready(compiled(states, keys)))
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(states, keys))
    times.append(time.perf_counter() - t0)
  run_s = statistics.median(times)
  return dict(env=config.env, seeds=seeds, episodes=episodes, episode_length=config.episode_length,
              compile_s=round(compile_s, 3), run_s=round(run_s, 4), times_s=[round(t, 4) for t in times],
              mean_return=round(float(returns.mean()), 3))


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--envs", nargs="+", default=["hopper", "walker2d", "ant", "halfcheetah"],
                 choices=registry.env_names())
  p.add_argument("--seeds", type=int, default=5)
  p.add_argument("--episodes", type=int, default=5, help="episodes per seed (LAMPS's preset: 5)")
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                 help="config override of every env's config (e.g. mjx_solver=fast)")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="")
  args = p.parse_args(argv)
  if min(args.seeds, args.episodes, args.repeats) < 1:
    p.error("--seeds, --episodes and --repeats must be >= 1")
  try:
    overrides = dict(parse_override(s) for s in args.set)
    configs = [make_config(name, "mbpo", **overrides) for name in args.envs]
  except LazyRLError as e:
    p.error(str(e))
  rows = []
  for config in configs:
    row = measure(config, args.seeds, args.episodes, args.repeats)
    print(json.dumps(row), flush=True)
    rows.append(row)
  result = dict(benchmark="evaluation", device=device_name(), jax_version=jax.__version__,
                commit=commit_id(), date=datetime.date.today().isoformat(), host_cpus=os.cpu_count(),
                config=dict(envs=args.envs, seeds=args.seeds, episodes=args.episodes,
                            repeats=args.repeats, overrides=overrides, algo="mbpo",
                            actor="untrained (init)"),
                rows=rows,
                command=" ".join(["python", "benchmarks/evaluation.py"] + (argv if argv is not None else sys.argv[1:])))
  write_rows_result(args.out, "evaluation", args.tag, result)
  return 0


if __name__ == "__main__":
  sys.exit(main())
