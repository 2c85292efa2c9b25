"""The Pallas layers of ``levers/pallas_ensemble.patch`` against XLA's, at an env's real shapes.

For the dynamics ensemble (``ensemble_size × seeds`` nets of ``model_num_layers`` SiLU layers of
``model_hidden_size``, a 256-row minibatch) and for the twin critics (``2 × seeds`` nets of two
ReLU layers of ``sac_hidden_size`` on ``[obs, action]``), one gradient step of a squared loss
through the MLP (forward, backward and an SGD update, so that each iteration depends on the last)
is timed in a compiled ``fori_loop``: XLA's einsum layers, then the Pallas layers under each
``--tiles`` setting (block, k_block, warps, stages). The median over ``--reps`` runs, per
iteration, and the ratio to XLA in the same process. The kernels are
``lazyrl.engine.pallas_ensemble``, which only a tree with the patch applied has
(``benchmarks/gpu_pallas_call.sh`` makes one).

    python benchmarks/pallas_layers.py --env hopper --seeds 1 5
"""
from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def xla_mlp(params, x, act):
  import jax
  import jax.numpy as jnp
  f = {"silu": jax.nn.silu, "relu": jax.nn.relu}[act]
  h = x
  for p in params[:-1]:
    h = f(jnp.einsum("ebi,eio->ebo", h, p["w"]) + p["b"])
  return jnp.einsum("ebi,eio->ebo", h, params[-1]["w"]) + params[-1]["b"]


def shapes(config, spec, seeds: int) -> dict[str, tuple[int, list[int], str]]:
  """unit -> (nets, layer sizes, activation) at ``seeds`` seeds."""
  d_in = spec.observation_size + spec.action_size
  model = [d_in] + [config.model_hidden_size] * config.model_num_layers + [2 * (spec.observation_size + 1)]
  critic = [d_in, config.sac_hidden_size, config.sac_hidden_size, 1]
  return {"model": (config.ensemble_size * seeds, model, "silu"), "critic": (2 * seeds, critic, "relu")}


def make_step(mlp, iters: int):
  """A jitted ``run(params, x, y) -> params`` of ``iters`` gradient steps through ``mlp(params, x)``."""
  import jax
  import jax.numpy as jnp

  def loss(params, x, y):
    return jnp.mean((mlp(params, x) - y) ** 2)

  grad = jax.grad(loss)

  def run(params, x, y):
    def body(_, p):
      return jax.tree.map(lambda a, g: a - 1e-6 * g, p, grad(p, x, y))
    return jax.lax.fori_loop(0, iters, body, params)

  return jax.jit(run)


def time_step(run, args, reps: int, iters: int) -> dict:
  import jax
  t0 = time.perf_counter()
  compiled = run.lower(*args).compile()
  compile_s = time.perf_counter() - t0
  jax.block_until_ready(compiled(*args))  # warm-up
  times = []
  for _ in range(reps):
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    times.append((time.perf_counter() - t0) / iters)
  return {"us": 1e6 * statistics.median(times), "compile_s": compile_s}


def main(argv=None) -> int:
  from lazyrl.envs.registry import env_names
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", default="hopper", choices=env_names())
  p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
  p.add_argument("--rows", type=int, default=256, help="minibatch rows (default 256)")
  p.add_argument("--tiles", nargs="+", default=["64,32,4,2", "64,64,4,2", "32,32,4,2", "128,32,8,2"],
                 metavar="B,K,W,S", help="block, k_block, warps, stages of each Pallas variant")
  p.add_argument("--iters", type=int, default=200)
  p.add_argument("--reps", type=int, default=5)
  p.add_argument("--interpret", action="store_true", help="run the kernels in Python (a CPU check)")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  try:
    tiles = [tuple(int(v) for v in t.split(",")) for t in args.tiles]
    assert all(len(t) == 4 and min(t) > 0 for t in tiles)
  except (ValueError, AssertionError):
    print(f"pallas_layers.py: error: --tiles takes B,K,W,S (four positive integers), got {args.tiles}",
          file=sys.stderr)
    return 2
  if min(args.seeds) < 1 or args.iters < 1 or args.reps < 1 or args.rows < 1:
    print("pallas_layers.py: error: --seeds, --rows, --iters and --reps must be >= 1", file=sys.stderr)
    return 2
  try:
    from lazyrl.engine import pallas_ensemble as pe
  except ImportError:
    print("pallas_layers.py: error: lazyrl.engine.pallas_ensemble is missing: run it on a tree with "
          "benchmarks/levers/pallas_ensemble.patch applied (benchmarks/gpu_pallas_call.sh does)",
          file=sys.stderr)
    return 2
  import jax
  import jax.numpy as jnp
  from common import commit, device_name, write_result
  import floor
  from lazyrl import config as cfg
  from lazyrl.envs.registry import get_env_spec

  config = cfg.make_config(args.env, "lamps")
  spec = get_env_spec(args.env)
  rows = []
  for seeds in args.seeds:
    for unit, (nets, sizes, act) in shapes(config, spec, seeds).items():
      keys = jax.random.split(jax.random.key(seeds), len(sizes) + 1)
      params = [{"w": jax.random.normal(k, (nets, i, o)) / jnp.sqrt(i), "b": jnp.zeros((nets, 1, o))}
                for k, (i, o) in zip(keys, zip(sizes[:-1], sizes[1:]))]
      x = jax.random.normal(keys[-1], (nets, args.rows, sizes[0]))
      y = jnp.zeros((nets, args.rows, sizes[-1]))
      base = time_step(make_step(lambda p, x, act=act: xla_mlp(p, x, act), args.iters), (params, x, y),
                       args.reps, args.iters)
      row = {"unit": unit, "seeds": seeds, "nets": nets, "sizes": sizes, "act": act, "xla_us": base["us"],
             "xla_compile_s": base["compile_s"], "pallas": []}
      for t in tiles:
        tl = pe.Tiles(*t)
        mlp = lambda p, x, act=act, tl=tl: pe.mlp(p, x, act, tl, interpret=args.interpret)
        try:
          got = time_step(make_step(mlp, args.iters), (params, x, y), args.reps, args.iters)
          got.update(tiles=list(t), vs_xla=got["us"] / base["us"])
        except Exception as e:  # a tile setting Triton rejects is recorded, not fatal
          got = {"tiles": list(t), "error": f"{type(e).__name__}: {str(e)[:300]}"}
        row["pallas"].append(got)
        print(f"[pallas_layers] {unit} seeds={seeds} xla {base['us']:.1f} us, tiles {t}: "
              + (f"{got['us']:.1f} us ({got['vs_xla']:.2f}x)" if "us" in got else got["error"][:120]),
              file=sys.stderr, flush=True)
      rows.append(row)
  dev = device_name()
  result = {"env": args.env, "rows_per_batch": args.rows, "iters": args.iters, "reps": args.reps,
            "interpret": args.interpret, "results": rows, "device": dev, "card": floor.device_slug(dev),
            "jax_version": jax.__version__, "commit": commit(), "date": datetime.date.today().isoformat(),
            "config": {k: getattr(config, k) for k in ("ensemble_size", "model_hidden_size",
                                                       "model_num_layers", "sac_hidden_size")}}
  path = write_result(args.out, f"pallas_layers_{args.env}_{floor.device_slug(dev)}.json", result)
  print(path)
  return 0


if __name__ == "__main__":
  sys.exit(main())
