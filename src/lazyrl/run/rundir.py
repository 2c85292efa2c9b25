"""A run folder: its files, its record (``config.json``) and the lock that keeps one writer on it.

    config.json     the record: config, seeds, the epochs the run trains to, lazyrl version and
                    the exploration data (:func:`run_record`)
    metrics.csv     one row per seed per epoch (:mod:`lazyrl.run.metrics_log`)
    curve.png       the learning curves, refreshed every epoch (:mod:`lazyrl.run.plotting`)
    tb/seed-<k>/    TensorBoard events (:mod:`lazyrl.run.tensorboard`)
    checkpoints/    orbax, one step per saved epoch (:mod:`lazyrl.run.checkpoint`)
    .lock           held by the process that writes the folder, with its pid

**One writer.** A process writes a run folder only while it holds an exclusive ``flock`` on its
``.lock`` (:class:`RunDir`, held for the life of a :class:`lazyrl.run.runner.Run`). A second process
on the folder (a second ``train.py --out`` of it, or ``--resume`` of a folder that a run still
writes) gets :class:`RunDirInUse` naming the holder's pid, and changes nothing. The kernel drops a
``flock`` when its process ends, however it ends, so the folder of a killed run resumes at once:
the ``.lock`` file left behind holds no lock. A lock is one open file, so a second :class:`RunDir`
of a folder in the same process is refused too.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import time
from typing import Sequence

from lazyrl.config import Config, config_from_dict
from lazyrl.datasets.format import Exploration, mean_episode_returns
from lazyrl.errors import LazyRLError
from lazyrl.util.files import atomic_write_bytes
from lazyrl.version import __version__

RUN_FILE = "config.json"
METRICS_FILE = "metrics.csv"
CURVE_FILE = "curve.png"
TB_DIR = "tb"
CHECKPOINTS = "checkpoints"
LOCK_FILE = ".lock"


class RunDirInUse(LazyRLError):
  """Another process (or another open :class:`RunDir` of this one) holds the run folder's lock."""


def run_record(config: Config, seeds: Sequence[int], exploration: Exploration | None,
               epochs: int | None = None) -> dict:
  """What ``config.json`` holds for a run of ``config`` over ``seeds`` trained to ``epochs``
  (default ``config.num_epochs``) on ``exploration``, which must hold a dataset per seed when it
  is per seed."""
  if exploration is not None and exploration.per_seed and exploration.observations.shape[0] != len(seeds):
    raise LazyRLError(f"the per-seed exploration data holds {exploration.observations.shape[0]} datasets "
                      f"for {len(seeds)} seeds")
  meta = exploration.metadata if exploration is not None else {}
  nu = {}
  if exploration is not None and config.nu_size:
    # the paper's "Exploration" baseline: the mean episode return of the ν rows each seed uses
    returns = mean_episode_returns(exploration, config.nu_size)
    nu["mean_episode_return"] = returns if exploration.per_seed else returns * len(seeds)
  return {"config": config.to_dict(), "seeds": [int(s) for s in seeds], "lazyrl_version": __version__,
          "epochs": int(config.num_epochs if epochs is None else epochs),
          "exploration": {"env": meta.get("env"), "checksum": meta.get("checksum"),
                          "count": meta.get("count"), "source": meta.get("source"),
                          "per_seed": bool(meta.get("per_seed", False)),
                          **({"checksums": meta["checksums"]} if "checksums" in meta else {}), **nu}}


def exploration_returns(record: dict) -> list:
  """The mean episode return of each seed's ν (``config.json``'s ``exploration.mean_episode_return``;
  None for a seed whose ν holds no complete episode), or [] for a run without ν."""
  return list((record.get("exploration") or {}).get("mean_episode_return") or [])


def exploration_baseline(record: dict) -> float | None:
  """The mean over seeds of :func:`exploration_returns`, or None (no ν, or no complete episode in it)."""
  values = [v for v in exploration_returns(record) if v is not None]
  return sum(values) / len(values) if values else None


def read_run(out_dir: str) -> dict:
  """The record of the run in ``out_dir``, with its config as a :class:`Config` (``config_obj``)."""
  path = os.path.join(out_dir, RUN_FILE)
  if not os.path.isdir(out_dir):
    raise LazyRLError(f"run directory {out_dir!r} does not exist")
  if not os.path.exists(path):
    raise LazyRLError(f"{out_dir!r} is not a lazyrl run directory (no {RUN_FILE})")
  try:
    with open(path) as f:
      record = json.load(f)
    record["config_obj"] = config_from_dict(record["config"])
  except (json.JSONDecodeError, KeyError, TypeError) as e:
    raise LazyRLError(f"{path} is damaged ({type(e).__name__})") from None
  return record


def run_dirs(path: str) -> list[str]:
  """``[path]`` for a run directory; for a folder of runs (``train.py --algo A B``), its runs."""
  if not os.path.isdir(path):
    raise LazyRLError(f"run directory {path!r} does not exist")
  if os.path.exists(os.path.join(path, RUN_FILE)):
    return [path]
  subs = sorted(os.path.join(path, d) for d in os.listdir(path)
                if os.path.isfile(os.path.join(path, d, RUN_FILE)))
  if not subs:
    raise LazyRLError(f"{path!r} is not a lazyrl run directory (no {RUN_FILE}) and holds no run folders")
  return subs


def default_out_dir(*configs: Config) -> str:
  """``runs/ENV-ALGO[-ALGO...]-TIME``: a run's directory, or the parent of interleaved runs."""
  algos = "-".join(c.algo for c in configs)
  return os.path.join("runs", f"{configs[0].env}-{algos}-{time.strftime('%Y%m%d-%H%M%S')}")


def prepare_dir(out_dir: str, record: dict, overwrite: bool) -> None:
  """Writes ``record`` as the ``config.json`` of a new run, refusing a folder that holds a run
  unless ``overwrite``, which removes that run's files first. Takes no lock (:meth:`RunDir.create`
  calls it holding one)."""
  path = os.path.join(out_dir, RUN_FILE)
  if os.path.exists(path) and not overwrite:
    with open(path) as f:
      try:
        old = json.load(f)
      except json.JSONDecodeError:
        old = None
    same = old is not None and old.get("config") == record["config"] and old.get("seeds") == record["seeds"]
    hint = "use --resume to continue it" if same else "it holds a different run"
    raise LazyRLError(f"output directory {out_dir!r} already holds a run ({hint}); pass --overwrite to replace it")
  if os.path.isdir(out_dir) and overwrite:
    for name in (RUN_FILE, METRICS_FILE, CURVE_FILE):
      if os.path.exists(os.path.join(out_dir, name)):
        os.unlink(os.path.join(out_dir, name))
    for name in (CHECKPOINTS, TB_DIR):
      shutil.rmtree(os.path.join(out_dir, name), ignore_errors=True)
  os.makedirs(out_dir, exist_ok=True)
  atomic_write_bytes(path, json.dumps(record, indent=2, sort_keys=True).encode())


class RunDir:
  """A run folder this process writes: its paths, locked (``.lock``) until :meth:`close`.

  :meth:`create` makes the folder of a new run, :meth:`open` takes the folder of a run to resume;
  either raises :class:`RunDirInUse` while another process holds it.
  """

  def __init__(self, path: str):
    """Locks the existing folder ``path``."""
    self.path = path
    lock = os.path.join(path, LOCK_FILE)
    try:
      self._fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
      raise LazyRLError(f"could not lock the run folder {path}: {e.strerror or e}") from None
    try:
      fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      holder = os.pread(self._fd, 32, 0).decode(errors="replace").strip()
      os.close(self._fd)
      who = "this process" if holder == str(os.getpid()) else "another process"
      raise RunDirInUse(f"run folder {path} is in use by {who} (pid {holder or 'unknown'})") from None
    except OSError as e:  # a file system without flock
      os.close(self._fd)
      raise LazyRLError(f"could not lock the run folder {path}: {e.strerror or e}") from None
    os.ftruncate(self._fd, 0)
    os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)

  @classmethod
  def create(cls, path: str, record: dict, overwrite: bool = False) -> RunDir:
    """The locked folder of a new run, its ``config.json`` written (:func:`prepare_dir`)."""
    try:
      os.makedirs(path, exist_ok=True)
    except OSError as e:
      raise LazyRLError(f"could not create the run folder {path}: {e.strerror or e}") from None
    folder = cls(path)
    with folder.closed_on_error():
      prepare_dir(path, record, overwrite)
    return folder

  @classmethod
  def open(cls, path: str) -> tuple[RunDir, dict]:
    """The locked folder of the run in ``path`` and its record as read holding the lock
    (:func:`read_run`)."""
    read_run(path)  # a folder that is not a run gets no lock file
    folder = cls(path)
    with folder.closed_on_error():
      return folder, read_run(path)

  @property
  def checkpoints(self) -> str:
    return os.path.join(self.path, CHECKPOINTS)

  def file(self, name: str) -> str:
    return os.path.join(self.path, name)

  def record_epochs(self, epochs: int) -> None:
    """Rewrites the run length in ``config.json`` when it differs (``--resume DIR --epochs N``)."""
    path = self.file(RUN_FILE)
    with open(path) as f:
      old = json.load(f)
    if old.get("epochs") != epochs:
      atomic_write_bytes(path, json.dumps(dict(old, epochs=int(epochs)), indent=2, sort_keys=True).encode())

  def close(self) -> None:
    """Empties ``.lock`` and releases it (again: nothing)."""
    if self._fd is None:
      return
    os.ftruncate(self._fd, 0)
    os.close(self._fd)  # releases the flock
    self._fd = None

  @contextlib.contextmanager
  def closed_on_error(self):
    """Releases the folder when the block raises (and re-raises)."""
    try:
      yield self
    except BaseException:
      self.close()
      raise
