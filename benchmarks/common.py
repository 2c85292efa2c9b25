"""Helpers the benchmark scripts share: the commit, the device name, the exploration data to time
with, peak memory, and atomic result files. Every benchmark imports this module; it imports none
of them."""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys

import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def commit() -> str:
  """``LAZYRL_COMMIT`` if set, else git's short HEAD, with ``-dirty`` when the library or the
  benchmarks differ from it (a copied tree whose ``.git`` is older than its files says so)."""
  if os.environ.get("LAZYRL_COMMIT"):
    return os.environ["LAZYRL_COMMIT"]
  root = os.path.dirname(HERE)
  try:
    head = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, text=True,
                                   stderr=subprocess.DEVNULL).strip()
    clean = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "src", "benchmarks"], cwd=root,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode == 0
  except (OSError, subprocess.CalledProcessError):
    return "unknown"
  return head if clean else head + "-dirty"


def write_result(out_dir: str, name: str, result: dict) -> str:
  """Writes ``result`` to ``out_dir/name`` atomically (a crash never leaves half a file); the path."""
  os.makedirs(out_dir, exist_ok=True)
  path = os.path.join(out_dir, name)
  with open(path + ".tmp", "w") as f:
    json.dump(result, f, indent=1)
  os.replace(path + ".tmp", path)
  return path


def write_rows_result(out_dir: str, benchmark: str, tag: str, result: dict) -> str:
  """Writes ``result`` (with its ``device`` and ``rows``) as ``<benchmark>_<cpu|gpu>[_<tag>].json``
  and prints its path and row count."""
  dev = "cpu" if result["device"] == "cpu" else "gpu"
  path = write_result(out_dir, f"{benchmark}_{dev}{('_' + tag) if tag else ''}.json", result)
  print(json.dumps(dict(path=path, rows=len(result["rows"]))))
  return path


def device_name() -> str:
  d = jax.devices()[0]
  return "cpu" if d.platform == "cpu" else d.device_kind


def peak_memory(devices: int = 1) -> int | None:
  """Host RSS on CPU; else the largest peak over the devices used (bytes)."""
  d = jax.devices()[0]
  if d.platform == "cpu":
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # host RSS, bytes
  peaks = [(x.memory_stats() or {}).get("peak_bytes_in_use") for x in jax.local_devices()[:devices]]
  return max((p for p in peaks if p is not None), default=None)


def exploration_for(config, source: str):
  import lazyrl
  from lazyrl.datasets.format import from_arrays
  from lazyrl.envs import registry
  if not config.uses_exploration:
    return None, "none"
  if source != "random":
    try:
      return lazyrl.load_exploration(source if source != "default" else config.env, env=config.env), source
    except lazyrl.ExplorationError as e:
      if source != "default":
        raise
      print(f"[bench] no shipped dataset ({e}); timing with random data of the same size", file=sys.stderr)
  spec = registry.get_env_spec(config.env)
  n = config.nu_size
  rng = np.random.default_rng(0)
  arrays = dict(observations=rng.normal(size=(n, spec.observation_size)),
                actions=rng.uniform(-1, 1, (n, spec.action_size)),
                next_observations=rng.normal(size=(n, spec.observation_size)),
                rewards=rng.normal(size=n), terminals=np.zeros(n, bool), timeouts=np.zeros(n, bool))
  return from_arrays(arrays, {"env": config.env, "source": "random"}), "random"
