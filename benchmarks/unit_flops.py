"""Floating-point work of the epoch's unit operations, from XLA's cost analysis (no run needed).

For each env (paper config of ``--algo``), compiles each of ``floor.py``'s network units for one
seed on abstract states (``jax.eval_shape``: no buffer is allocated) and reads XLA's ``flops``
count. With ``--iteration-json FILE`` (an ``iteration_time.py`` result that has the floor), it also
gives the throughput each unit reached there: flops / measured time per iteration. Writes
``--out``/``unit_flops[_TAG].json``.

    python benchmarks/unit_flops.py --envs ant halfcheetah humanoid \\
        --iteration-json benchmarks/results/iteration_ant_lamps_1seeds_h200_floor.json
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import sys

import jax

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "src"))

import floor  # noqa: E402
from iteration_time import commit, exploration_for, write_result  # noqa: E402

UNITS = ("sac_update", "model_step", "model_epoch", "rollout_step")


def unit_flops(config, units=UNITS) -> dict[str, float]:
  """``{unit: flops of one iteration}`` for one seed of ``config``."""
  import lazyrl
  ex = exploration_for(config, "random")[0]  # only its shapes matter here
  state = jax.eval_shape(lambda k: lazyrl.init(config, k, ex), jax.random.key(0))
  fns = floor.unit_functions(config)
  out = {}
  for name in units:
    fn, pick, _ = fns[name]
    cost = jax.jit(fn).lower(state, jax.eval_shape(pick, state), jax.random.key(0)).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    out[name] = float(cost.get("flops", float("nan")))
  return out


def main(argv=None) -> int:
  from lazyrl import config as cfg
  from lazyrl.envs import registry
  p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  p.add_argument("--envs", nargs="+", default=["ant"], choices=registry.env_names())
  p.add_argument("--algo", default="lamps")
  p.add_argument("--iteration-json", help="iteration_time.py result with the floor (units' times)")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  p.add_argument("--tag", default="")
  args = p.parse_args(argv)
  measured = None
  if args.iteration_json:
    try:
      with open(args.iteration_json) as f:
        measured = json.load(f)
      measured["units"], measured["env"]  # noqa: B018  (must be a floor result)
    except (OSError, ValueError, KeyError, TypeError) as e:
      print(f"unit_flops.py: error: --iteration-json {args.iteration_json!r} is not an iteration_time.py "
            f"result with the floor ({type(e).__name__})", file=sys.stderr)
      return 2
  rows = []
  for env in args.envs:
    flops = unit_flops(cfg.make_config(env, args.algo))
    for unit, f in flops.items():
      row = dict(env=env, algo=args.algo, unit=unit, gflop=round(f / 1e9, 4))
      if measured and measured["env"] == env and unit in measured["units"]:
        t = measured["units"][unit]["per_iteration_s"]
        row.update(per_iteration_s=t, tflop_per_s=round(f / t / 1e12, 2), measured_on=measured["device"],
                   measured_seeds=measured.get("seeds"))
      rows.append(row)
      print(f"[unit_flops] {env:12s} {unit:13s} {row['gflop']:9.3f} GFLOP"
            + (f"  {row['tflop_per_s']:7.2f} TFLOP/s on {row['measured_on']}" if "tflop_per_s" in row else ""),
            file=sys.stderr, flush=True)
  result = dict(benchmark="unit_flops", jax_version=jax.__version__, commit=commit(),
                date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                compiled_on=jax.devices()[0].platform, iteration_json=args.iteration_json, rows=rows)
  path = write_result(args.out, f"unit_flops{('_' + args.tag) if args.tag else ''}.json", result)
  print(json.dumps(dict(path=path, rows=len(rows))))
  return 0


if __name__ == "__main__":
  sys.exit(main())
