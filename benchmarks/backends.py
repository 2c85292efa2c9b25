"""Real env steps per second of each Brax physics backend (``Config.backend``), per env and batch.

The small tasks (docs/small_tasks.md) run one env per seed, vmapped (5 seeds: batch 5; LAMPS's 5
evaluation episodes per seed: batch 25), so the step's cost at small batches is what an epoch pays
on a CPU. For each env, backend and ``--batch`` it times a jitted ``lax.scan`` of ``--steps`` env
steps under uniform random actions (``mjx_solver.time_rollout``; compile timed apart; median of
``--repeats``). One JSON file per run in ``--out`` (default ``benchmarks/results/``).

    python benchmarks/backends.py --envs inverted_double_pendulum reacher pusher --batch 1 5 25
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import sys

import jax

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))

from lazyrl.envs import registry  # noqa: E402
from common import commit as commit_id, device_name, write_rows_result  # noqa: E402
from mjx_solver import time_rollout  # noqa: E402


def measure(name: str, backend: str, batch: int, steps: int, repeats: int) -> dict:
  compile_s, run_s, _ = time_rollout(registry.make_env(name, backend), batch, steps, repeats)
  return dict(env=name, backend=backend, batch=batch, steps=steps, compile_s=round(compile_s, 3),
              run_s=round(run_s, 5), ms_per_step=round(1000 * run_s / steps, 3),
              env_steps_per_s=round(batch * steps / run_s, 1))


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--envs", nargs="+", default=["inverted_double_pendulum", "reacher", "pusher"],
                 choices=registry.env_names())
  p.add_argument("--backends", nargs="+", default=["mjx", "generalized"])
  p.add_argument("--batch", type=int, nargs="+", default=[1, 5, 25])
  p.add_argument("--steps", type=int, default=50, help="env steps per timed scan (default 50)")
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="")
  args = p.parse_args(argv)
  for name in args.envs:
    bad = sorted(set(args.backends) - set(registry.get_env_spec(name).backends))
    if bad:
      p.error(f"backend {bad[0]!r} is not available for env {name!r}; valid choices: "
              f"{', '.join(registry.get_env_spec(name).backends)}")
  if min(args.batch) < 1 or args.steps < 1 or args.repeats < 1:
    p.error("--batch, --steps and --repeats must be >= 1")
  rows = []
  for name in args.envs:
    for backend in args.backends:
      for batch in args.batch:
        row = measure(name, backend, batch, args.steps, args.repeats)
        print(json.dumps(row), flush=True)
        rows.append(row)
  result = dict(benchmark="backends", device=device_name(), jax_version=jax.__version__,
                commit=commit_id(), date=datetime.date.today().isoformat(), host_cpus=os.cpu_count(),
                config=dict(envs=args.envs, backends=args.backends, batch=args.batch, steps=args.steps,
                            repeats=args.repeats), rows=rows,
                command=" ".join(["python", "benchmarks/backends.py"] + (argv if argv is not None else sys.argv[1:])))
  write_rows_result(args.out, "backends", args.tag, result)
  return 0


if __name__ == "__main__":
  sys.exit(main())
