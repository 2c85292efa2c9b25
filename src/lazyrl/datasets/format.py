"""Exploration datasets ν (paper §3, docs/algorithm.md §1.5 step 4): file format, saving, loading, validation.

A dataset is one ``.npz`` file holding the D4RL keys ``observations, actions, next_observations,
rewards, terminals, timeouts`` (float32 / bool arrays, one row per transition) and a JSON
``metadata`` entry with at least ``env``, ``observation_layout``, ``source``, ``count`` and
``checksum`` (SHA-256 of the arrays, checked on every load). ``terminals`` marks true terminations;
``timeouts`` marks time-limit truncations and stream breaks (neither is ever bootstrapped through).
Files are written atomically (temporary file, then rename), so a crash never leaves half a dataset.

A path ending in ``.hdf5`` or ``.h5`` is written as a D4RL-style HDF5 file instead (the same
arrays as root datasets, the metadata in an attribute), and :func:`read_exploration_file` also
reads D4RL-style HDF5 files and Minari dataset directories made by other tools
(:mod:`lazyrl.datasets.offline`; needs ``pip install 'lazyrl[datasets]'``). Those name no lazyrl
env, so the caller names it (``env``); their arrays get the same checks as a ``.npz``.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from typing import Any, Mapping, Sequence

import jax
import numpy as np
from flax import struct

from lazyrl.datasets import offline
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError
from lazyrl.util.files import atomic_write_bytes

KEYS = ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts")
FORMAT_VERSION = 1


@struct.dataclass
class Exploration:
  """An exploration dataset as JAX arrays (what :func:`lazyrl.init` takes).

  ``env`` and ``metadata_json`` are static (part of the pytree structure), so an ``Exploration`` can
  be closed over or passed through ``jit``/``vmap``.
  """

  observations: jax.Array       # (N, obs)
  actions: jax.Array            # (N, act)
  next_observations: jax.Array  # (N, obs)
  rewards: jax.Array            # (N,)
  terminals: jax.Array          # (N,) bool, true terminations
  timeouts: jax.Array           # (N,) bool, truncations / stream breaks
  env: str = struct.field(pytree_node=False, default="")
  metadata_json: str = struct.field(pytree_node=False, default="{}")

  @property
  def metadata(self) -> dict[str, Any]:
    return json.loads(self.metadata_json)

  @property
  def per_seed(self) -> bool:
    """Whether the arrays carry a leading seed axis, one dataset per seed (:func:`stack_seeds`)."""
    return self.observations.ndim == 3

  def __len__(self) -> int:
    """Transitions (of each seed's dataset, when :attr:`per_seed`)."""
    return int(self.observations.shape[-2])

  def seeds_slice(self, start: int, stop: int) -> "Exploration":
    """The datasets of seeds ``start:stop`` (per-seed data), or ``self`` (one shared dataset)."""
    if not self.per_seed:
      return self
    return jax.tree.map(lambda a: a[start:stop], self)


def checksum(arrays: Mapping[str, np.ndarray]) -> str:
  """SHA-256 over the dataset arrays (key, dtype, shape and bytes, in :data:`KEYS` order)."""
  h = hashlib.sha256()
  for k in KEYS:
    a = np.ascontiguousarray(arrays[k])
    h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
  return h.hexdigest()


def _normalise_arrays(arrays: Mapping[str, Any]) -> dict[str, np.ndarray]:
  missing = [k for k in KEYS if k not in arrays]
  if missing:
    raise ExplorationError(f"exploration arrays lack keys {missing}; required keys: {', '.join(KEYS)}")
  out = {}
  for k in KEYS:
    a = np.asarray(arrays[k])
    out[k] = a.astype(bool) if k in ("terminals", "timeouts") else a.astype(np.float32)
  return out


def validate_arrays(arrays: Mapping[str, np.ndarray], env: str | None, where: str = "dataset") -> None:
  """Checks keys, shapes against ``env``'s spec, equal lengths and finite values."""
  n = arrays["observations"].shape[0] if arrays["observations"].ndim else -1
  if n < 1:
    raise ExplorationError(f"{where}: 'observations' has no rows")
  for k in KEYS:
    a = arrays[k]
    want_ndim = 2 if k in ("observations", "actions", "next_observations") else 1
    if a.ndim != want_ndim or a.shape[0] != n:
      raise ExplorationError(
          f"{where}: {k!r} has shape {a.shape}, expected ({n}{', D' if want_ndim == 2 else ''})")
    if a.dtype != bool and not np.all(np.isfinite(a)):
      raise ExplorationError(f"{where}: {k!r} holds non-finite values (NaN or inf)")
  if arrays["next_observations"].shape != arrays["observations"].shape:
    raise ExplorationError(f"{where}: next_observations and observations differ in shape")
  if env is not None:
    spec = registry.get_env_spec(env)
    if arrays["observations"].shape[1] != spec.observation_size:
      raise ExplorationError(
          f"{where}: observations are {arrays['observations'].shape[1]}-D but env {env!r} has "
          f"{spec.observation_size}-D observations")
    if arrays["actions"].shape[1] != spec.action_size:
      raise ExplorationError(
          f"{where}: actions are {arrays['actions'].shape[1]}-D but env {env!r} has "
          f"{spec.action_size}-D actions")


def save_exploration(path: str | os.PathLike, arrays: Mapping[str, Any],
                     metadata: Mapping[str, Any]) -> str:
  """Writes a dataset file atomically; returns its checksum.

  Args:
    path: destination ``.npz`` path, or ``.hdf5``/``.h5`` for a D4RL-style HDF5 file (parent
      directories are created).
    arrays: numpy arrays under the D4RL keys of :data:`KEYS`.
    metadata: JSON-serialisable; must hold ``env``. ``count``, ``checksum``, ``format_version`` and
      (where the env is registered) ``observation_layout`` are filled in.
  """
  if "env" not in metadata:
    raise ExplorationError("exploration metadata must name the 'env' it was made for")
  arrays = _normalise_arrays(arrays)
  env = metadata["env"]
  validate_arrays(arrays, env if env in registry.env_names() else None, where=str(path))
  meta = dict(metadata)
  meta["count"] = int(arrays["observations"].shape[0])
  meta["checksum"] = checksum(arrays)
  meta["format_version"] = FORMAT_VERSION
  if env in registry.env_names():
    meta.setdefault("observation_layout", registry.get_env_spec(env).observation_layout)
  if offline.has_hdf5_suffix(path):
    offline.write_hdf5(path, arrays, meta)
    return meta["checksum"]
  buf = io.BytesIO()
  np.savez(buf, metadata=np.asarray(json.dumps(meta, sort_keys=True)), **arrays)
  atomic_write_bytes(os.fspath(path), buf.getvalue())
  return meta["checksum"]


def _read_npz(path: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  try:
    with np.load(path, allow_pickle=False) as z:
      names = set(z.files)
      if "metadata" not in names:
        raise ExplorationError(f"{path}: not a lazyrl exploration dataset (no 'metadata' entry)")
      meta = json.loads(str(z["metadata"]))
      arrays = {k: z[k] for k in KEYS if k in names}
  except ExplorationError:
    raise
  except (OSError, ValueError, zipfile.BadZipFile, EOFError, json.JSONDecodeError, KeyError) as e:
    raise ExplorationError(f"{path}: unreadable or truncated exploration file ({type(e).__name__})") from None
  return arrays, meta


def _foreign_metadata(path: str, env: str | None, arrays: Mapping[str, np.ndarray],
                      facts: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  """Arrays and lazyrl metadata of data made by another tool, for ``env`` (which must be named)."""
  kind = "a Minari dataset" if os.path.isdir(path) else "an HDF5 file without lazyrl metadata"
  if env is None:
    raise ExplorationError(f"{path}: {kind} names no lazyrl env; name the env it is for "
                           f"(env=..., or --env); valid choices: {', '.join(registry.env_names())}")
  if env not in registry.env_names():
    raise ExplorationError(f"unknown env {env!r}; valid choices: {', '.join(registry.env_names())}")
  missing = [k for k in KEYS if k not in arrays]
  if missing:
    raise ExplorationError(f"{path}: missing arrays {missing}")
  for k in ("terminals", "timeouts"):
    a = np.asarray(arrays[k])
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
      raise ExplorationError(f"{path}: {k!r} holds non-finite values (NaN or inf)")
  arrays = _normalise_arrays(arrays)
  meta = dict(facts, env=env, count=int(arrays["observations"].shape[0]), format_version=FORMAT_VERSION)
  validate_arrays(arrays, env, where=path)
  meta["checksum"] = checksum(arrays)
  return arrays, meta


def read_exploration_file(path: str | os.PathLike,
                          env: str | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  """Reads and validates a dataset; returns ``(arrays, metadata)`` as numpy.

  ``path`` is a ``.npz`` or an HDF5 file written by :func:`save_exploration`, a D4RL-style HDF5
  file or a Minari dataset directory (:mod:`lazyrl.datasets.offline`; for these two ``env``
  must be given). Raises :class:`ExplorationError` (one line) when the file is missing, truncated,
  not a dataset, fails its checksum, was made for another env or observation layout than ``env``,
  or its arrays do not fit the env (shapes, non-finite values, no rows).
  """
  path = os.fspath(path)
  if not os.path.exists(path):
    raise ExplorationError(f"exploration file {path!r} does not exist")
  if os.path.isdir(path):
    arrays, facts = offline.read_minari(path)
    return _foreign_metadata(path, env, arrays, facts)
  if offline.is_hdf5_file(path):
    arrays, meta, facts = offline.read_hdf5(path)
    if meta is None:
      return _foreign_metadata(path, env, arrays, facts)
  elif offline.has_hdf5_suffix(path):
    raise ExplorationError(f"{path}: not an HDF5 file (no HDF5 signature: truncated or another format)")
  else:
    arrays, meta = _read_npz(path)
  missing = [k for k in KEYS if k not in arrays]
  if missing:
    raise ExplorationError(f"{path}: missing arrays {missing}")
  if "env" not in meta:
    raise ExplorationError(f"{path}: metadata does not name its env")
  if env is not None and meta["env"] != env:
    raise ExplorationError(f"{path}: dataset was made for env {meta['env']!r}, not {env!r}")
  validate_arrays(arrays, meta["env"] if meta["env"] in registry.env_names() else None, where=path)
  if meta["env"] in registry.env_names():
    layout = registry.get_env_spec(meta["env"]).observation_layout
    if meta.get("observation_layout", layout) != layout:
      raise ExplorationError(
          f"{path}: observation layout {meta.get('observation_layout')!r} does not match env "
          f"{meta['env']!r} ({layout!r})")
  if "checksum" in meta and checksum(arrays) != meta["checksum"]:
    raise ExplorationError(f"{path}: checksum mismatch (the file is corrupted or was edited)")
  return arrays, meta


def episode_returns(rewards: Any, ends: Any, breaks: Any = None) -> tuple[np.ndarray, np.ndarray]:
  """The returns of the episodes in a stream of rows, ``(complete, partial)`` (float64).

  An episode is complete when its last row ``ends`` it (a termination or the time limit); a
  stretch cut by a ``breaks`` row (the end of a rollout stream) or by the end of the rows is
  partial."""
  r = np.asarray(rewards, np.float64).reshape(-1)
  ends = np.asarray(ends, bool).reshape(-1)
  if r.size == 0:
    return np.zeros(0), np.zeros(0)
  cut = ends.copy() if breaks is None else ends | np.asarray(breaks, bool).reshape(-1)
  cut[-1] = True
  last = np.flatnonzero(cut)
  sums = np.add.reduceat(r, np.concatenate([[0], last[:-1] + 1]))
  return sums[ends[last]], sums[~ends[last]]


def stored_episode_ends(terminals: Any, timeouts: Any, episode_length: int) -> tuple[np.ndarray, np.ndarray]:
  """``(ends, breaks)`` of a stored dataset's rows for :func:`episode_returns`. A stored ``timeouts``
  row is the time limit or the end of a rollout stream (:func:`lazyrl.datasets.experts.collect`
  marks both): it ends an episode when the stretch it closes is ``episode_length`` rows long (the
  time limit), and breaks one otherwise; a ``terminals`` row always ends one."""
  terminals = np.asarray(terminals, bool).reshape(-1)
  timeouts = np.asarray(timeouts, bool).reshape(-1)
  cut = terminals | timeouts
  last = np.flatnonzero(cut)
  lengths = np.diff(np.concatenate([[-1], last]))
  ends = np.zeros_like(cut)
  ends[last[terminals[last] | (lengths >= episode_length)]] = True
  return ends, cut & ~ends


def mean_episode_returns(exploration: Exploration, rows: int) -> list[float | None]:
  """Per dataset (each seed's, or the one shared), the mean return of the complete episodes among
  its first ``rows`` rows (what ν is of a run: ``Config.nu_size``), episodes as
  :func:`stored_episode_ends` reads them; None where none is complete. This is the paper's
  "Exploration" baseline of Figure 3."""
  length = registry.get_env_spec(exploration.env).episode_length
  rewards, terminals, timeouts = (np.asarray(a) for a in (exploration.rewards, exploration.terminals,
                                                            exploration.timeouts))
  if not exploration.per_seed:
    rewards, terminals, timeouts = rewards[None], terminals[None], timeouts[None]
  out: list[float | None] = []
  for r, term, tout in zip(rewards, terminals, timeouts):
    complete, _ = episode_returns(r[:rows], *stored_episode_ends(term[:rows], tout[:rows], length))
    out.append(float(complete.mean()) if complete.size else None)
  return out


def stack_seeds(datasets: Sequence[Exploration]) -> Exploration:
  """One dataset per seed as one :class:`Exploration` with a leading seed axis: seed ``i`` of a run
  (:func:`lazyrl.run.runner.init_seeds`) starts from ``datasets[i]``, as every seeded run of the
  original code rolls its own expert data. The metadata lists each dataset's ``seed``, ``source``
  and ``checksum`` (``per_seed``), with ``checksum`` a SHA-256 over theirs."""
  if not datasets:
    raise ExplorationError("stack_seeds needs at least one dataset")
  shapes = {tuple(np.shape(d.observations)) + tuple(np.shape(d.actions)) for d in datasets}
  envs = {d.env for d in datasets}
  if len(shapes) > 1 or len(envs) > 1 or datasets[0].per_seed:
    raise ExplorationError(f"per-seed datasets must be single datasets of one env with the same shapes; got "
                           f"envs {sorted(envs)} and {len(shapes)} different shapes")
  metas = [d.metadata for d in datasets]
  sums = [str(m.get("checksum")) for m in metas]
  meta = dict(metas[0], per_seed=True, seeds=[m.get("seed") for m in metas],
              sources=[m.get("source") for m in metas], checksums=sums,
              checksum=hashlib.sha256("|".join(sums).encode()).hexdigest())
  return Exploration(**{k: jax.numpy.stack([getattr(d, k) for d in datasets]) for k in KEYS},
                     env=datasets[0].env, metadata_json=json.dumps(meta, sort_keys=True))


def from_arrays(arrays: Mapping[str, Any], metadata: Mapping[str, Any]) -> Exploration:
  """Builds an :class:`Exploration` from numpy arrays and metadata (no file involved)."""
  arrays = _normalise_arrays(arrays)
  return Exploration(**{k: jax.numpy.asarray(v) for k, v in arrays.items()},
                     env=str(metadata.get("env", "")),
                     metadata_json=json.dumps(dict(metadata), sort_keys=True))
