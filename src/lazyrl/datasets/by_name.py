"""Exploration datasets by name: the shipped default of an env, built from its shipped expert (or,
for pointmaze, the waypoint controller) on first use and cached in :func:`lazyrl.util.cache.cache_dir`.

``load_exploration("ant")`` is the default dataset of ant, ``load_exploration("pointmaze:50000")``
one of pointmaze's two sizes, ``load_exploration(path)`` a file (:mod:`lazyrl.datasets.format`):
a ``.npz``, an HDF5 file (D4RL's layout) or a Minari dataset directory, and
``load_exploration("minari:D4RL/pointmaze/large-v2", env="pointmaze")`` a Minari dataset already
in Minari's local folder (:mod:`lazyrl.datasets.offline`; nothing is downloaded).
"""
from __future__ import annotations

import os
import pathlib

import numpy as np

from lazyrl.datasets import experts, maze_waypoints, offline
from lazyrl.datasets.format import Exploration, from_arrays, read_exploration_file, save_exploration
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError
from lazyrl.util.cache import cache_dir


def cached_dataset_path(env: str, expert_checksum: str, samples: int,
                        seed: int = experts.DEFAULT_DATASET_SEED, mjx_solver: str = "brax",
                        backend: str = "mjx") -> pathlib.Path:
  physics = ("" if backend == "mjx" else f"-{backend}") + ("" if mjx_solver == "brax" else f"-{mjx_solver}")
  return cache_dir() / "exploration" / f"{env}-expert{expert_checksum[:16]}-n{samples}-seed{seed}{physics}.npz"


def default_dataset_path(env: str, samples: int | None = None, seed: int = experts.DEFAULT_DATASET_SEED,
                         mjx_solver: str = "brax", backend: str = "mjx") -> str:
  """Path of the cached default dataset of ``env``, built from the shipped expert on first use.

  ``samples=None`` is the default size (:func:`lazyrl.datasets.experts.default_samples`); ``seed``
  the rollout's seed (a run with one dataset per seed asks for its seed's); ``backend`` and
  ``mjx_solver`` the physics the expert is rolled out in (a run on the ``generalized`` backend, or
  with ``mjx_solver="fast"``, gets data of its own physics). The file name holds the expert's
  checksum, the sample count, the seed and a non-default backend and solver, so a changed expert
  makes a new file. An existing cache file is verified (checksum, env, layout, expert, count, seed,
  backend, solver) and rebuilt if it fails; the dataset's checksum is verified again by
  ``read_exploration_file`` on every load. ``pointmaze`` is delegated to
  :mod:`lazyrl.datasets.maze_waypoints` (its waypoint stream does not depend on ``mjx_solver``).
  """
  if env == "pointmaze":
    return maze_waypoints.default_dataset_path(samples, seed)
  if env not in registry.env_names():
    raise ExplorationError(
        f"unknown env {env!r}; valid choices: {', '.join(registry.env_names())}")
  if env not in experts.EXPERT_ENVS:
    raise ExplorationError(f"no shipped expert for env {env!r}; {experts.make_hint(env)}")
  if samples is None:
    samples = experts.default_samples(env)
  if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
    raise ExplorationError(f"samples must be a positive integer, got {samples!r}")
  spec = registry.get_env_spec(env)
  if backend not in spec.backends:
    raise ExplorationError(f"backend {backend!r} is not available for env {env!r}; valid choices: "
                           f"{', '.join(spec.backends)}")
  registry.check_mjx_solver(mjx_solver, backend)
  expert = experts.load_expert(env)
  path = cached_dataset_path(env, expert.checksum, int(samples), int(seed), mjx_solver, backend)
  if path.exists():
    try:
      _, meta = read_exploration_file(path, env)  # checksum, env and layout verified
      if (meta.get("expert_sha256") == expert.checksum and meta.get("count") == int(samples)
          and meta.get("seed") == int(seed) and meta.get("mjx_solver", "brax") == mjx_solver
          and meta.get("backend", "mjx") == backend):
        return os.fspath(path)
      why = "it was made differently"
    except ExplorationError as e:
      why = str(e)
    experts.log(f"lazyrl: rebuilding the cached exploration dataset {path} ({why})")
  else:
    experts.log(f"lazyrl: building the exploration dataset of {env} ({samples} transitions, seed "
                f"{seed}) from its shipped expert; cached at {path}")
  arrays, meta = experts.make_dataset(expert, int(samples), seed=int(seed), mjx_solver=mjx_solver,
                                      backend=backend)
  save_exploration(path, arrays, meta)
  return os.fspath(path)


def parse_default_name(name: str) -> tuple[str, int | None] | None:
  """``"ant"`` -> ("ant", None); ``"pointmaze:50000"`` -> ("pointmaze", 50000); a path -> None."""
  base, _, n = name.partition(":")
  if base not in registry.env_names() or (n and not n.isdigit()):
    return None
  return base, (int(n) if n else None)


def is_default_name(name: str | os.PathLike) -> bool:
  """Whether :func:`load_exploration` reads ``name`` as an env's default dataset (not a file)."""
  p = os.fspath(name)
  return not os.path.exists(p) and parse_default_name(p) is not None


def load_exploration(path_or_env: str | os.PathLike, env: str | None = None,
                     seed: int = experts.DEFAULT_DATASET_SEED, mjx_solver: str = "brax",
                     backend: str = "mjx") -> Exploration:
  """Loads an exploration dataset: a file path, or an env name for the shipped default.

  Args:
    path_or_env: a ``.npz`` or ``.hdf5`` written by :func:`save_exploration`; a D4RL-style HDF5
      file or a Minari dataset directory made by another tool; ``minari:DATASET_ID`` for a
      Minari dataset in Minari's local folder; or an env name (``"ant"``) for the shipped
      default, optionally with a sample count (``"pointmaze:50000"``).
    env: if given, the dataset must have been made for this env. Required for D4RL-style and
      Minari data, which name no lazyrl env.
    seed, mjx_solver, backend: for an env name only: the rollout seed of the shipped default and
      the physics it is rolled out in (:func:`default_dataset_path`); a file is what it is.
  Returns:
    An :class:`Exploration` of JAX arrays for :func:`lazyrl.init`.
  """
  p = os.fspath(path_or_env)
  if not os.path.exists(p) and p.startswith(offline.MINARI_PREFIX):
    p = offline.resolve_minari_id(p)
  default = None if os.path.exists(p) else parse_default_name(p)
  if default is not None:
    name, samples = default
    if env is not None and env != name:
      raise ExplorationError(f"asked for the default dataset of {name!r} for env {env!r}")
    env = name
    p = default_dataset_path(name, samples, seed, mjx_solver, backend)
  arrays, meta = read_exploration_file(p, env)
  return from_arrays(arrays, meta)
