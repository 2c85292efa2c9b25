"""Subprocess of ``test_sharding.py``: runs with 4 host CPU devices and prints one JSON line.

The device count must be fixed before JAX initialises (``conftest.py`` initialises it with one
device), so the test runs this file with ``--xla_force_host_platform_device_count=4``. Everything
here shares two compiled epochs (1 device, 4 devices) and two inits.
"""
from __future__ import annotations

import collections
import contextlib
import importlib.util
import io
import json
import logging
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import jax  # noqa: E402
import numpy as np  # noqa: E402

_cache = os.environ.get("LAZYRL_TEST_JAX_CACHE", os.path.expanduser("~/.cache/lazyrl/jax-test-cache"))
if _cache:
  jax.config.update("jax_compilation_cache_dir", _cache)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
jax.config.update("jax_log_compiles", True)  # counted below: one compilation per program

import lazyrl  # noqa: E402
from lazyrl.run import checkpoint, launch, program_cache, runner, sharding  # noqa: E402
from lazyrl.run import metrics_log as runlog  # noqa: E402

from engine_helpers import TINY, counting_traces, random_arrays  # noqa: E402

_spec = importlib.util.spec_from_file_location("train_script", os.path.join(HERE, "..", "scripts", "train.py"))
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)

OVERRIDES = TINY | dict(episode_length=15, epoch_length=20)
COLLECTIVES = ("all-reduce", "all-gather", "all-to-all", "collective-permute", "reduce-scatter")


class CompileCounter(logging.Handler):
  """Counts jax's "Compiling jit(NAME) ..." log lines by NAME."""

  def __init__(self):
    super().__init__()
    self.counts = collections.Counter()

  def emit(self, record):
    m = re.match(r"Compiling jit\(([^)]*)\)", record.getMessage())
    if m:
      self.counts[m.group(1)] += 1


def _bitwise_equal(x, y) -> bool:
  """Every leaf of ``x`` equals ``y``'s bit for bit (PRNG keys by their data)."""
  data = lambda a: np.asarray(jax.random.key_data(a) if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key) else a)  # noqa: E731
  return all(np.array_equal(data(a), data(b)) for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y)))


def cli(argv):
  err = io.StringIO()
  with contextlib.redirect_stderr(err):
    code = train_script.main(argv)
  return code, err.getvalue().strip().splitlines()


def main(work: str) -> dict:
  out = {"devices": jax.local_device_count()}
  # This job's own program cache (lazyrl.run.program_cache), new each time, so that the compile
  # counts below do not depend on what earlier processes of the same source kept.
  enable = launch.enable_cache

  def enable_here(options):
    chosen = enable(options)
    program_cache.set_directory(os.path.join(work, "programs"))
    return chosen

  launch.enable_cache = enable_here
  counter = CompileCounter()
  for name in ("jax._src.interpreters.pxla", "jax._src.dispatch"):
    logging.getLogger(name).addHandler(counter)
    logging.getLogger(name).propagate = False  # keep the log quiet
  out["err_multiple"] = cli(["--env", "pointmaze", "--seeds", "4", "--devices", "3"])
  out["err_default"] = cli(["--env", "pointmaze", "--seeds", "6"])
  ex_file = os.path.join(work, "pm.npz")
  lazyrl.save_exploration(ex_file, random_arrays("pointmaze"), {"env": "pointmaze", "source": "test"})
  sets = [x for k, v in OVERRIDES.items()
          for x in ("--set", f"{k}={json.dumps(list(v)) if isinstance(v, tuple) else v}")]
  base = ["--env", "pointmaze", "--seeds", "4", "--exploration", ex_file, "--no-progress"] + sets
  runs = {"one": base + ["--devices", "1", "--epochs", "2"],  # reference: all seeds on one device
          "four": base + ["--epochs", "2"],                    # default: all 4 local devices
          "cut": base + ["--devices", "4", "--epochs", "1"]}    # then resumed on 1 device
  for name, argv in runs.items():
    out[f"code_{name}"] = cli(argv + ["--out", os.path.join(work, name)])[0]
  out["code_resume"] = cli(["--resume", os.path.join(work, "cut"), "--devices", "1", "--epochs", "2",
                            "--exploration", ex_file, "--no-progress"])[0]
  for name in runs:
    out[f"rows_{name}"] = runlog.read_csv(os.path.join(work, name, "metrics.csv"))
  out["epoch_name"] = runner.epoch_seeds.__name__  # the one-device epoch's jit
  out["compiles"] = {k: v for k, v in counter.counts.items() if k in ("_epoch_shards", out["epoch_name"], "init")}

  # The state itself: the same compiled programs as the CLI runs (same config, same shardings).
  config = lazyrl.make_config("pointmaze", "lamps", **OVERRIDES)
  exploration = lazyrl.load_exploration(ex_file, env="pointmaze")
  mesh = sharding.seed_mesh(4, 4)
  with counting_traces() as traces:  # of the epoch's jits: the 4-device one and the one-device one
    states = sharding.shard_seeds(runner.init_seeds(config, sharding.shard_seeds(runner.seed_keys(range(4)), mesh),
                                                    exploration), mesh)
    text = sharding.epoch_on_mesh.lower(config, mesh, sharding.abstract_on(states, mesh)).compile().as_text()
    out["collectives"] = [c for c in COLLECTIVES if c in text]
    states, metrics = sharding.epoch_on_mesh(config, mesh, states)
  out["metrics_shapes"] = sorted({np.shape(v) for v in jax.device_get(metrics).values()})
  out["eval_return"] = np.asarray(metrics["eval_return"]).tolist()
  big = [x for x in jax.tree.leaves(states) if x.size > 0]
  out["leaf_devices"] = sorted({len(x.sharding.device_set) for x in big})
  out["leaf_shard_rows"] = sorted({s.data.shape[0] for x in big for s in x.addressable_shards})
  out["new_traces"] = traces[sharding.epoch_on_mesh.__name__] + traces[out["epoch_name"]]
  out["compiles_after"] = dict(counter.counts)

  # A checkpoint written on 4 devices restores onto a 2-device mesh and onto one device, bitwise.
  like = jax.eval_shape(runner.make_init(config), runner.seed_keys(range(4)), exploration)
  ckpt = os.path.join(work, "four", "checkpoints")
  on2, _ = checkpoint.restore(ckpt, sharding.abstract_on(like, sharding.seed_mesh(2, 4)))
  on1, _ = checkpoint.restore(ckpt, like)
  out["restored_devices"] = [sharding.devices_of(on2), sharding.devices_of(on1)]
  out["restored_equal"] = _bitwise_equal(on2, on1)

  # The config's env first built inside the epoch's shard_map (as in a process whose one-device
  # programs all come from the program cache, so that nothing traced the env before): the init
  # traced after it on the mesh still runs, and gives the states it gave before.
  from lazyrl.engine import mbrl  # pylint: disable=import-outside-toplevel
  keys = runner.seed_keys(range(4))
  before = runner.init_seeds(config, sharding.shard_seeds(keys, mesh), exploration)
  mbrl.components.cache_clear()
  jax.clear_caches()
  sharding.epoch_on_mesh.lower(config, mesh, sharding.abstract_on(like, mesh))
  after = runner.init_seeds(config, sharding.shard_seeds(keys, mesh), exploration)
  out["env_first_built_in_shard_map"] = _bitwise_equal(before, after)
  return out


if __name__ == "__main__":
  print("RESULT " + json.dumps(main(sys.argv[1])))
