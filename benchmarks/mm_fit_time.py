#!/usr/bin/env python
"""Wall time of one model fit: LAMPS (NLL) against LAMPS-MM (NLL + value-moment loss).

    python benchmarks/mm_fit_time.py --env halfcheetah --rows 4096 --model-epochs 2
    python benchmarks/mm_fit_time.py --env halfcheetah --set mm_value_sampling=one --tag one

The LAMPS-MM model fit (``lazyrl.engine.mm``) is what makes its epoch dearer than LAMPS's.
This times ``model_fit.fit`` alone, jitted, on one seed: a data ring of ``--rows`` random
transitions, exactly ``--model-epochs`` model epochs (``num_epochs_train_model`` = patience cap),
with all K slots of the value ring filled (as from epoch K on), once without and once with the
value-moment loss, in the same run. Compile time is reported apart; run times are medians over
``--reps``. It runs on code before the value targets were computed once per fit (``make_value_
moment_loss`` without a ``key``), so one script measures both sides of that change.
Writes ``benchmarks/results/mm_fit_<env>_<device>[_tag].json``.
"""
from __future__ import annotations

import inspect
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def build(config, rows: int, seed: int = 0):
  """(model, data ring, networks, termination, full value ring) for ``config``'s env."""
  from lazyrl.engine import mbrl, mm
  from lazyrl.engine import replay
  from lazyrl.engine import model_fit

  comps = mbrl.components(config)
  spec, networks = comps.spec, comps.networks
  o, a = spec.observation_size, spec.action_size
  rng = np.random.default_rng(seed)
  data = replay.add_batch(replay.init(rows, replay.transition_spec(o, a)), dict(
      obs=rng.normal(size=(rows, o)), action=rng.uniform(-1, 1, (rows, a)),
      reward=rng.normal(size=rows), next_obs=rng.normal(size=(rows, o)), done=np.zeros(rows, bool)))
  key = jax.random.key(seed)
  model = model_fit.init_model(config, key, o, a)
  actor, critic = networks.init(jax.random.fold_in(key, 1))
  ring = mm.init_ring(config.mm_num_values, actor, critic)
  for i in range(config.mm_num_values):
    actor, critic = networks.init(jax.random.fold_in(key, 2 + i))
    ring = mm.push(ring, jnp.int32(i), actor, critic, jnp.float32(0.1))
  return model, data, networks, spec.termination, ring


def per_fit_targets() -> bool:
  """Whether the installed code computes V_k(s') once per fit (``make_value_moment_loss(..., key)``)."""
  from lazyrl.engine import mm
  return "key" in inspect.signature(mm.make_value_moment_loss).parameters


def value_moment_loss(config, networks, termination, ring, data, key):
  """``mm.make_value_moment_loss`` of the installed code (with or without its per-fit key)."""
  from lazyrl.engine import mm
  if per_fit_targets():
    return mm.make_value_moment_loss(config, networks, termination, ring, data, jax.random.fold_in(key, 1))
  return mm.make_value_moment_loss(config, networks, termination, ring, data)


def time_fit(config, model, data, ring, extra_fn, reps: int) -> dict:
  """Median seconds of one jitted fit (data and ring are arguments, not constants to fold)."""
  from lazyrl.engine import model_fit

  def fit(model, data, ring, key):
    extra = None if extra_fn is None else extra_fn(ring, data, key)
    out, metrics = model_fit.fit(config, model, data, key, extra_loss=extra)
    return out.params, metrics

  t0 = time.perf_counter()
  compiled = jax.jit(fit).lower(model, data, ring, jax.random.key(0)).compile()
  compile_s = time.perf_counter() - t0
  _, metrics = jax.block_until_ready(compiled(model, data, ring, jax.random.key(1)))  # warm-up
  times = []
  for r in range(reps):
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(model, data, ring, jax.random.key(2 + r)))
    times.append(time.perf_counter() - t0)
  m = jax.device_get(metrics)
  return {"fit_s": float(np.median(times)), "times_s": times, "compile_s": compile_s,
          "model_epochs": int(m["model_train_epochs"])}


def main(argv=None) -> int:
  from lazyrl import config as cfg
  from lazyrl.envs.registry import env_names
  from lazyrl.errors import LazyRLError
  import common  # pylint: disable=import-outside-toplevel

  from lazyrl.run.cli import ArgumentParser, int_at_least
  p = ArgumentParser(prog="mm_fit_time.py", description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, choices=env_names())
  p.add_argument("--rows", type=int_at_least("--rows", 2), default=4096, help="transitions in the data ring")
  p.add_argument("--model-epochs", type=int_at_least("--model-epochs", 1), default=2,
                 help="model epochs per fit (exactly)")
  p.add_argument("--reps", type=int_at_least("--reps", 1), default=3, help="timed fits (median reported)")
  p.add_argument("--tag", default="", help="suffix for the result file name")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  try:
    fields = dict(cfg.parse_override(s) for s in args.set)  # --model-epochs fixes the epochs
    fields |= dict(num_epochs_train_model=args.model_epochs, patience=args.model_epochs + 1)
    config = cfg.make_config(args.env, "lamps-mm", **fields)
  except LazyRLError as e:
    print(f"mm_fit_time.py: error: {e}", file=sys.stderr)
    return 2
  if not config.uses_mm_loss:
    print("mm_fit_time.py: error: mm_weight must be > 0 (the value-moment loss is what is timed)",
          file=sys.stderr)
    return 2
  model, data, networks, termination, ring = build(config, args.rows)
  lamps = time_fit(config, model, data, ring, None, args.reps)
  print(f"[mm_fit] lamps: {lamps['fit_s']:.3f} s/fit (compile {lamps['compile_s']:.1f} s)", file=sys.stderr)
  mm = time_fit(config, model, data, ring,
                lambda r, d, k: value_moment_loss(config, networks, termination, r, d, k), args.reps)
  print(f"[mm_fit] lamps-mm: {mm['fit_s']:.3f} s/fit (compile {mm['compile_s']:.1f} s)", file=sys.stderr)
  dev = common.device_name()
  from floor import device_slug  # pylint: disable=import-outside-toplevel
  r = {"device": dev, "env": args.env, "algo": "lamps-mm", "seeds": 1, "rows": args.rows,
       "model_epochs": args.model_epochs, "overrides": args.set, "lamps": lamps, "lamps_mm": mm,
       "mm_over_lamps": mm["fit_s"] / lamps["fit_s"],
       "per_fit_value_targets": per_fit_targets(),
       "jax_version": jax.__version__, "commit": common.commit(),
       "date": time.strftime("%Y-%m-%d")}
  name = f"mm_fit_{args.env}_{device_slug(dev)}{('_' + args.tag) if args.tag else ''}.json"
  common.write_result(args.out, name, r)
  print(json.dumps({k: r[k] for k in ("env", "rows", "mm_over_lamps")} | {
      "lamps_fit_s": lamps["fit_s"], "lamps_mm_fit_s": mm["fit_s"]}))
  return 0


if __name__ == "__main__":
  sys.exit(main())
