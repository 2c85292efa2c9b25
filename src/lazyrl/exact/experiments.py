"""One entry point per exact domain: run both algorithms over a batch of seeds, return a JSON-ready dict.

Layout of the result (docs/algorithm.md §2.9, Part 3, §4.2):
``{"domain", "seeds", "samples", "series": {"ALGO/METRIC": [[per-iteration values] per seed]},
"expert": {...}, "config": {...}}``; index 0 of every series is before the first fit.
``samples`` counts real-world samples: 100 per iteration (helicopter, LDS) or the learner's 3
transitions per iteration (WideTree, as the original plot).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import numpy as np

from lazyrl.exact import helicopter, lds, widetree
from lazyrl.exact.control import IlqrConfig

DOMAINS = ("helicopter", "widetree", "lds")
DEFAULT_ITERATIONS = {"helicopter": 20, "widetree": 100, "lds": 50}
ALGOS = {"helicopter": helicopter.ALGOS, "widetree": widetree.ALGOS, "lds": lds.ALGOS}
SAMPLES_PER_ITERATION = {"helicopter": 100, "widetree": 3, "lds": 100}


def _keys(seeds):
  return jax.numpy.stack([jax.random.PRNGKey(int(s)) for s in seeds])


def _tolist(a):
  return np.asarray(a, dtype=float).tolist()


def make_config(domain: str, algo: str, iterations: int, options: dict):
  """The frozen config of one (domain, algorithm); ``options`` holds the domain's extra switches."""
  if domain == "helicopter":
    ilqr_cfg = IlqrConfig(linearization=options.get("linearization", "fd"),
                          standard_form=options.get("standard_controller", False))
    return helicopter.HelicopterConfig(algo=algo, num_iterations=iterations, ilqr=ilqr_cfg,
                                       correct_rotation=options.get("correct_rotation", False),
                                       optimizer=options.get("optimizer", "lbfgs"))
  if domain == "lds":
    return lds.LdsConfig(algo=algo, num_iterations=iterations, optimizer=options.get("optimizer", "lbfgs"))
  if domain == "widetree":
    return widetree.WideTreeConfig(algo=algo, num_iterations=iterations)
  raise ValueError(f"domain must be one of {DOMAINS}, got {domain!r}")


def run_domain(domain: str, seeds, iterations: int | None = None, options: dict | None = None,
               progress: Callable | None = None) -> dict:
  """Run every algorithm of ``domain`` on all ``seeds`` (one vmapped computation per algorithm).

  ``progress(label, total)`` may return a tqdm-like bar (``update(n)``, ``close()``), advanced once
  per finished iteration.
  """
  options = options or {}
  iterations = DEFAULT_ITERATIONS[domain] if iterations is None else iterations
  keys = _keys(seeds)
  series, expert, configs = {}, {}, {}
  for algo in ALGOS[domain]:
    cfg = make_config(domain, algo, iterations, options)
    configs[algo] = dataclasses.asdict(cfg)
    bar = progress(f"{domain}/{algo}", iterations) if progress else None
    cb = (lambda i, bar=bar: bar.update(1)) if bar is not None else None
    if domain == "helicopter":
      out, best, expert_calls = jax.block_until_ready(helicopter.run(cfg, keys, cb))
      if algo == "sysid":  # identical in both runs (same keys): keep the SysID run's, as the paper
        expert = {"real_cost": float(np.mean(best)), "real_cost_per_seed": _tolist(best),
                  "lqr_calls": int(expert_calls)}
    elif domain == "lds":
      out, best = jax.block_until_ready(lds.run(cfg, keys, cb))
      expert = {"real_cost": float(np.mean(best))}
    else:
      out = jax.block_until_ready(widetree.run(cfg, keys, cb))
      expert = {"real_cost": round(1 - widetree.wt.SUCCESS_PROB, 12)}
    if bar is not None:
      bar.close()
    for metric, values in out.items():
      series[f"{algo}/{metric}"] = _tolist(values)
  samples = [i * SAMPLES_PER_ITERATION[domain] for i in range(iterations + 1)]
  return {"domain": domain, "seeds": [int(s) for s in seeds], "samples": samples, "series": series,
          "expert": expert, "config": configs}
