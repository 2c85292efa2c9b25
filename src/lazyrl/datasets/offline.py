"""Exploration data from other tools: D4RL-style HDF5 files and Minari dataset directories.

**HDF5 (D4RL's layout).** One row per transition in root datasets ``observations (N, obs)``,
``actions (N, act)``, ``rewards (N,)``, ``terminals (N,)``, ``timeouts (N,)`` and, optionally,
``next_observations (N, obs)``; other keys (``infos/...``, ``metadata/...``) are ignored. Without
``next_observations`` each row's next observation is the following row's observation, so the last
row of every episode (``terminals`` or ``timeouts`` set) and the file's last row, whose next
observation the file does not hold, are dropped, and the row before each dropped one is marked a
stream break (``timeouts``). A file written by :func:`lazyrl.save_exploration` (a ``.hdf5`` or
``.h5`` path) is such a file with lazyrl's metadata as JSON in the root attribute
``lazyrl_metadata``, and is checked like a ``.npz`` (env, layout, checksum).

**Minari.** A dataset directory as Minari stores it (``minari download`` or Minari's
``DataCollector``): ``<dataset>/data/metadata.json`` and ``<dataset>/data/main_data.hdf5``, whose
groups ``episode_<id>`` hold ``observations`` (T+1 rows: the reset observation, then one per
step), ``actions``, ``rewards``, ``terminations`` and ``truncations`` (T rows each). The dataset
directory or its ``data`` folder may be given, or ``minari:<dataset id>`` for a dataset in Minari's
local folder (``$MINARI_DATASETS_PATH``, default ``~/.minari/datasets``); nothing is downloaded.
Episodes become ``observations = obs[:-1]``, ``next_observations = obs[1:]``, ``terminals =
terminations`` and ``timeouts = truncations``, with each episode's last row marked a stream break
unless it terminated. Goal-conditioned observations (a ``Dict`` space) use their ``observation``
entry. Datasets stored as ``arrow``/``parquet`` are read through Minari's own storage classes.

Reading and writing HDF5 needs ``h5py`` (``pip install 'lazyrl[datasets]'``); the shapes, values
and env of what is read are checked by :func:`lazyrl.datasets.format.read_exploration_file`.
"""
from __future__ import annotations

import io
import json
import os
import re
from typing import Any, Mapping

import numpy as np

from lazyrl.errors import ExplorationError
from lazyrl.util.files import atomic_write_bytes

HDF5_SUFFIXES = (".hdf5", ".h5")
METADATA_ATTR = "lazyrl_metadata"
# D4RL's transition keys; ``next_observations`` may be derived (see the module docstring)
D4RL_KEYS = ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts")
D4RL_REQUIRED = ("observations", "actions", "rewards", "terminals", "timeouts")
MINARI_METADATA = "metadata.json"
MINARI_MAIN_FILE = "main_data.hdf5"
MINARI_PREFIX = "minari:"
EXTRA_HINT = "pip install 'lazyrl[datasets]'"
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def h5py_module(what: str):
  """``h5py``, or a one-line :class:`ExplorationError` naming the extra to install."""
  try:
    import h5py  # pylint: disable=import-outside-toplevel
  except ImportError:
    raise ExplorationError(f"{what} needs h5py, which is not installed: {EXTRA_HINT}") from None
  return h5py


def has_hdf5_suffix(path: str | os.PathLike) -> bool:
  return os.fspath(path).lower().endswith(HDF5_SUFFIXES)


def is_hdf5_file(path: str | os.PathLike) -> bool:
  """True when the file starts with the HDF5 signature (at byte 0, 512, 1024 or 2048)."""
  try:
    with open(path, "rb") as f:
      head = f.read(2048 + 8)
  except OSError:
    return False
  return any(head[o:o + 8] == _HDF5_SIGNATURE for o in (0, 512, 1024, 2048))


# ---- HDF5 files ----------------------------------------------------------------------------------


def write_hdf5(path: str | os.PathLike, arrays: Mapping[str, np.ndarray], metadata: Mapping[str, Any]) -> None:
  """Writes ``arrays`` as root datasets and ``metadata`` as JSON in :data:`METADATA_ATTR`,
  atomically (built in memory, then a temporary file and a rename)."""
  h5py = h5py_module(f"writing {os.fspath(path)}")
  buf = io.BytesIO()
  with h5py.File(buf, "w") as f:
    for k, a in arrays.items():
      f.create_dataset(k, data=np.asarray(a))
    f.attrs[METADATA_ATTR] = json.dumps(dict(metadata), sort_keys=True)
  atomic_write_bytes(os.fspath(path), buf.getvalue())


def _row_array(where: str, name: str, node, h5py) -> np.ndarray:
  if not isinstance(node, h5py.Dataset):
    raise ExplorationError(f"{where}: {name!r} is an HDF5 group, not an array")
  a = node[()]
  if not isinstance(a, np.ndarray) or a.dtype.kind not in "biuf":
    raise ExplorationError(f"{where}: {name!r} is not a numeric array (dtype {getattr(a, 'dtype', type(a))})")
  return a


def _squeeze_column(a: np.ndarray) -> np.ndarray:
  """``(N, 1)`` rewards/flags (some D4RL-style files) as ``(N,)``."""
  return a[:, 0] if a.ndim == 2 and a.shape[1] == 1 else a


def derive_next_observations(arrays: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
  """``next_observations`` from consecutive rows within an episode; returns (arrays, rows dropped).

  Rows that end an episode (``terminals`` or ``timeouts``) and the last row have no next
  observation in the data and are dropped; the kept row before a dropped one is marked in
  ``timeouts`` (a stream break: the next kept row does not continue it).
  """
  obs = np.asarray(arrays["observations"])
  n = obs.shape[0]
  ends = np.asarray(arrays["terminals"]).astype(bool) | np.asarray(arrays["timeouts"]).astype(bool)
  keep = ~ends
  if n:
    keep[-1] = False
  idx = np.flatnonzero(keep)
  out = {k: np.asarray(arrays[k])[idx] for k in ("observations", "actions", "rewards", "terminals")}
  out["next_observations"] = obs[idx + 1]
  timeouts = np.zeros(idx.shape[0], bool)
  timeouts[:-1] = idx[1:] != idx[:-1] + 1  # the next kept row is not the following row
  if idx.size:
    timeouts[-1] = True  # the data ends
  out["timeouts"] = timeouts
  out["terminals"] = np.zeros(idx.shape[0], bool)  # a kept row never ends an episode
  return out, int(n - idx.size)


def read_hdf5(path: str) -> tuple[dict[str, np.ndarray], dict[str, Any] | None, dict[str, Any]]:
  """Reads a D4RL-style HDF5 file: ``(arrays, lazyrl metadata or None, facts about the file)``.

  The facts are ``source`` and, when ``next_observations`` was derived, ``rows_dropped``.
  """
  h5py = h5py_module(f"reading {path}")
  try:
    with h5py.File(path, "r") as f:
      raw_meta = f.attrs.get(METADATA_ATTR)
      missing = [k for k in D4RL_REQUIRED if k not in f]
      if missing:
        raise ExplorationError(
            f"{path}: HDF5 file lacks {', '.join(missing)}; a D4RL-style file holds "
            f"{', '.join(D4RL_REQUIRED)} (and optionally next_observations)")
      arrays = {k: _row_array(path, k, f[k], h5py) for k in D4RL_KEYS if k in f}
  except ExplorationError:
    raise
  except (OSError, ValueError, KeyError, RuntimeError) as e:
    raise ExplorationError(f"{path}: unreadable or truncated HDF5 file ({type(e).__name__})") from None
  for k in ("rewards", "terminals", "timeouts"):
    arrays[k] = _squeeze_column(arrays[k])
  meta = None
  if raw_meta is not None:
    try:
      meta = json.loads(raw_meta.decode() if isinstance(raw_meta, bytes) else str(raw_meta))
    except (json.JSONDecodeError, UnicodeDecodeError):
      raise ExplorationError(f"{path}: its {METADATA_ATTR} attribute is not JSON") from None
    if not isinstance(meta, dict):
      raise ExplorationError(f"{path}: its {METADATA_ATTR} attribute is not a JSON object")
  facts: dict[str, Any] = {"source": f"d4rl-hdf5:{os.path.basename(path)}"}
  if "next_observations" not in arrays:
    _check_rows(path, arrays, ("observations", "actions", "rewards", "terminals", "timeouts"))
    arrays, dropped = derive_next_observations(arrays)
    facts["rows_dropped"] = dropped
    if not arrays["observations"].shape[0]:
      raise ExplorationError(
          f"{path}: no transition left: without next_observations every row that ends an episode "
          f"is dropped, and every row here does")
  return arrays, meta, facts


def _check_rows(where: str, arrays: Mapping[str, np.ndarray], keys) -> None:
  """Equal row counts before rows are combined (the full shape checks come later)."""
  n = arrays[keys[0]].shape[0] if arrays[keys[0]].ndim else -1
  for k in keys:
    a = arrays[k]
    if a.ndim == 0 or a.shape[0] != n:
      raise ExplorationError(f"{where}: {k!r} has shape {a.shape}, expected {n} rows like {keys[0]!r}")


# ---- Minari dataset directories ------------------------------------------------------------------


def minari_root() -> str:
  """Minari's local dataset folder: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
  return os.environ.get("MINARI_DATASETS_PATH") or os.path.join(os.path.expanduser("~"), ".minari", "datasets")


def resolve_minari_id(name: str) -> str:
  """The local directory of ``minari:<dataset id>``; a one-line error if it is not on disk."""
  dataset_id = name[len(MINARI_PREFIX):].strip("/")
  if not dataset_id:
    raise ExplorationError(f"{name!r} names no Minari dataset; use minari:NAMESPACE/NAME-vN or a directory")
  path = os.path.join(minari_root(), dataset_id)
  if minari_data_dir(path) is None:
    raise ExplorationError(
        f"Minari dataset {dataset_id!r} is not on disk at {path}; lazyrl never downloads: "
        f"fetch it first (minari download {dataset_id}) or pass its directory")
  return path


def minari_data_dir(path: str | os.PathLike) -> str | None:
  """The folder holding ``metadata.json`` (``path`` or ``path/data``), or None."""
  path = os.fspath(path)
  for d in (path, os.path.join(path, "data")):
    if os.path.isfile(os.path.join(d, MINARI_METADATA)):
      return d
  return None


def _episode_number(name: str) -> int | None:
  m = re.fullmatch(r"episode_(\d+)", name)
  return int(m.group(1)) if m else None


def _episode_observations(where: str, node, h5py) -> np.ndarray:
  if isinstance(node, h5py.Group):
    if "observation" in node and isinstance(node["observation"], h5py.Dataset):
      return _row_array(where, "observations/observation", node["observation"], h5py)
    raise ExplorationError(
        f"{where}: observations are a dict of {sorted(node.keys())}; lazyrl reads flat observations "
        f"or a dict's 'observation' entry")
  return _row_array(where, "observations", node, h5py)


def _episodes_to_rows(path: str, episodes) -> dict[str, np.ndarray]:
  """Concatenates Minari episodes (dicts of observations T+1, the rest T) into transition rows."""
  cols: dict[str, list[np.ndarray]] = {k: [] for k in D4RL_KEYS}
  count, first = 0, None
  for name, ep in episodes:
    where = f"{path}: {name}"
    obs = np.asarray(ep["observations"])
    act = np.asarray(ep["actions"])
    rew, term, trunc = (_squeeze_column(np.asarray(ep[k])) for k in ("rewards", "terminations", "truncations"))
    t = rew.shape[0] if rew.ndim else -1
    if obs.ndim < 1 or obs.shape[0] != t + 1:
      raise ExplorationError(
          f"{where} has {obs.shape[0] if obs.ndim else 0} observations for {t} steps "
          f"(Minari stores T+1: the reset observation, then one per step)")
    for k, a in (("actions", act), ("terminations", term), ("truncations", trunc)):
      if a.ndim < 1 or a.shape[0] != t:
        raise ExplorationError(f"{where}: {k!r} has shape {a.shape}, expected {t} rows like 'rewards'")
    if first is None:
      first = (name, obs.shape, act.shape)
    for k, a, b in (("observations", obs, first[1]), ("actions", act, first[2])):
      if a.shape[1:] != b[1:]:
        raise ExplorationError(f"{where}: {k} have shape {a.shape} but {first[0]}'s have {b}")
    if t == 0:
      continue
    term = term.astype(bool)
    brk = trunc.astype(bool) & ~term
    brk[-1] = brk[-1] or not term[-1]  # episodes are not chained to one another
    cols["observations"].append(obs[:-1])
    cols["next_observations"].append(obs[1:])
    cols["actions"].append(act)
    cols["rewards"].append(rew)
    cols["terminals"].append(term)
    cols["timeouts"].append(brk)
    count += 1
  if not count:
    raise ExplorationError(f"{path}: the Minari dataset holds no episode with a step")
  return {k: np.concatenate(v) for k, v in cols.items()}


def _hdf5_episodes(path: str, main: str, h5py):
  """(name, dict) of every ``episode_<id>`` group of ``main``, in id order."""
  try:
    with h5py.File(main, "r") as f:
      names = sorted((n for n in f.keys() if _episode_number(n) is not None), key=_episode_number)
      for name in names:
        g = f[name]
        where = f"{path}: {name}"
        missing = [k for k in ("observations", "actions", "rewards", "terminations", "truncations") if k not in g]
        if missing:
          raise ExplorationError(f"{where} lacks {', '.join(missing)}")
        ep = {"observations": _episode_observations(where, g["observations"], h5py)}
        for k in ("actions", "rewards", "terminations", "truncations"):
          ep[k] = _row_array(where, k, g[k], h5py)
        yield name, ep
  except ExplorationError:
    raise
  except (OSError, ValueError, KeyError, RuntimeError) as e:
    raise ExplorationError(f"{main}: unreadable or truncated Minari data file ({type(e).__name__})") from None


def _minari_storage_episodes(path: str, data_dir: str):
  """Episodes through Minari's storage classes (the formats other than hdf5)."""
  try:
    from minari.dataset.minari_storage import MinariStorage  # pylint: disable=import-outside-toplevel
  except ImportError as e:
    raise ExplorationError(
        f"{path}: reading this Minari dataset's format needs minari ({e.name or 'minari'} is not "
        f"installed): {EXTRA_HINT}, plus pyarrow for arrow/parquet (pip install 'minari[arrow]')") from None
  try:
    storage = MinariStorage.read(data_dir)
    for ep in storage.get_episodes(range(storage.total_episodes)):
      obs = ep["observations"]
      if isinstance(obs, dict):
        if "observation" not in obs:
          raise ExplorationError(
              f"{path}: observations are a dict of {sorted(obs)}; lazyrl reads flat observations "
              f"or a dict's 'observation' entry")
        obs = obs["observation"]
      yield f"episode_{ep['id']}", dict(ep, observations=obs)
  except ExplorationError:
    raise
  except ImportError as e:
    raise ExplorationError(f"{path}: reading this Minari dataset needs {e.name or 'a missing package'}: "
                           f"pip install 'minari[arrow]'") from None
  except (OSError, ValueError, KeyError, RuntimeError, AssertionError, TypeError) as e:
    raise ExplorationError(f"{path}: Minari could not read the dataset ({type(e).__name__}: "
                           f"{str(e).splitlines()[0] if str(e) else ''})") from None


def read_minari(path: str, use_minari: bool = False) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  """Reads a Minari dataset directory: ``(arrays, facts)`` (``source``, ``minari_env_id``,
  ``episodes``). ``use_minari`` reads an hdf5 dataset through Minari's classes too."""
  data_dir = minari_data_dir(path)
  if data_dir is None:
    raise ExplorationError(
        f"{path} is a directory but not a Minari dataset (no {MINARI_METADATA} in it or in its "
        f"data/ folder); an exploration dataset is a .npz, .hdf5/.h5 file or a Minari directory")
  try:
    with open(os.path.join(data_dir, MINARI_METADATA)) as f:
      meta = json.load(f)
  except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
    raise ExplorationError(f"{data_dir}/{MINARI_METADATA} is unreadable ({type(e).__name__})") from None
  if not isinstance(meta, dict):
    raise ExplorationError(f"{data_dir}/{MINARI_METADATA} is not a JSON object")
  fmt = meta.get("data_format", "hdf5")
  if fmt == "hdf5" and not use_minari:
    h5py = h5py_module(f"reading the Minari dataset {path}")
    main = os.path.join(data_dir, MINARI_MAIN_FILE)
    if not os.path.isfile(main):
      raise ExplorationError(f"{path}: Minari dataset without its data file {MINARI_MAIN_FILE}")
    arrays = _episodes_to_rows(path, _hdf5_episodes(path, main, h5py))
  else:
    arrays = _episodes_to_rows(path, _minari_storage_episodes(path, data_dir))
  n = arrays["observations"].shape[0]
  if isinstance(meta.get("total_steps"), int) and meta["total_steps"] != n:
    raise ExplorationError(f"{path}: {MINARI_METADATA} says {meta['total_steps']} steps but the "
                           f"episodes hold {n} (an incomplete or edited dataset)")
  env_id = None
  try:
    env_id = json.loads(meta["env_spec"]).get("id") if isinstance(meta.get("env_spec"), str) else None
  except (json.JSONDecodeError, AttributeError):
    pass
  facts = {"source": f"minari:{meta.get('dataset_id') or os.path.basename(os.path.normpath(path))}",
           "minari_env_id": env_id, "episodes": int(meta.get("total_episodes") or 0) or None}
  return arrays, {k: v for k, v in facts.items() if v is not None}
