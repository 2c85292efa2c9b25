"""TensorBoard logs of a run: ``<out>/tb/seed-<k>/``, one scalar per metric per epoch at x = real env steps.

    log = TensorBoardLog(out_dir, seeds, config=record["config"], kept_rows=rows)  # rows the run keeps
    log.write_rows(new_rows)        # after each epoch: metrics_log rows (seed, epoch, env_steps, ...)
    log.close()

    tensorboard --logdir <out>/tb   # one TensorBoard run per seed

Each seed's folder is written by ``tensorboardX``: every metric of a row is a scalar (tag = the
metric's name, the row's ``epoch`` included) at ``global_step = env_steps``; the config is text
(tag ``config``) at step 0. Events are flushed after each epoch. A row at a step that is not after
the seed's last one is not written (a frozen seed repeats its last good row: TensorBoard shows it
stop there).

**Resume, with nothing read back.** Opening the log writes each seed's folder anew: a new event
file with the config and the ``kept_rows`` (a run opens it after the first epoch its process
trains, with every row so far: the checkpoint's and that epoch's), then the folder's older event
files are removed. So the folder holds each kept epoch once, whatever an earlier process wrote
past its checkpoint or left half-written when it was killed, and the rows of this process follow. The new file begins with ``tensorboardX``'s purge marker at step 0
(``purge_step``: a ``SessionLog.START``), so a TensorBoard that reads the folder before the older
files are gone shows only the new file's events.
"""
from __future__ import annotations

import itertools
import json
import os
import time
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from lazyrl.errors import LazyRLError
from lazyrl.run.metrics_log import rows_from_metrics

TB_DIR = "tb"
CONFIG_TAG = "config"
STEP_KEY = "env_steps"
_NOT_SCALARS = ("seed",)
_counter = itertools.count()


def seed_dir(out_dir: str, seed: int) -> str:
  """``<out_dir>/tb/seed-<seed>``."""
  return os.path.join(out_dir, TB_DIR, f"seed-{int(seed)}")


def event_files(logdir: str) -> list[str]:
  """The event files of ``logdir`` in TensorBoard's order (by name: creation time first)."""
  if not os.path.isdir(logdir):
    return []
  return [os.path.join(logdir, n) for n in sorted(os.listdir(logdir)) if "tfevents" in n
          and os.path.isfile(os.path.join(logdir, n))]


def config_text(config: Any) -> str:
  """A config (a dict, an object with ``to_dict()``, or text) as markdown: indented JSON."""
  if hasattr(config, "to_dict"):
    config = config.to_dict()
  text = config if isinstance(config, str) else json.dumps(config, indent=2, sort_keys=True, default=str)
  return "\n".join("    " + line for line in text.splitlines())


class _Closing:
  """``with`` closes it."""

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()


class SeedWriter(_Closing):
  """One seed's folder, written anew: a new event file that holds ``config`` (text at step 0) and
  the scalars of ``kept`` (``(step, {tag: value})`` pairs), after which the folder's older event
  files are removed; :meth:`add_scalars` appends."""

  def __init__(self, logdir: str, config: Any = None,
               kept: Iterable[tuple[int, Mapping[str, float]]] = (), flush_secs: int = 120):
    from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
    self.logdir = logdir
    self.last_step: int | None = None
    try:
      os.makedirs(logdir, exist_ok=True)
    except OSError as e:
      raise LazyRLError(f"could not create the TensorBoard folder {logdir}: {e.strerror or e}") from None
    older = event_files(logdir)
    # a suffix that sorts by creation (TensorBoard reads the files by name) and never repeats
    suffix = f".{time.time_ns():020d}.{os.getpid()}.{next(_counter)}"
    self._writer = SummaryWriter(logdir, purge_step=0, flush_secs=flush_secs, filename_suffix=suffix)
    if config is not None:
      self._writer.add_text(CONFIG_TAG, config_text(config), global_step=0)
    for step, scalars in kept:
      self.add_scalars(step, scalars)
    self._writer.flush()
    for path in older:
      os.unlink(path)

  def add_scalars(self, step: int, scalars: Mapping[str, float]) -> bool:
    """Writes one scalar per entry at ``step``; skipped (False) when ``step`` is not after the
    last step written."""
    step = int(step)
    if self.last_step is not None and step <= self.last_step:
      return False
    for tag, value in sorted(scalars.items()):
      self._writer.add_scalar(tag, float(value), global_step=step)
    self._writer.flush()
    self.last_step = step
    return True

  def close(self) -> None:
    self._writer.close()


class TensorBoardLog(_Closing):
  """A run's TensorBoard folders, one :class:`SeedWriter` per seed under ``<out_dir>/tb/``.

  Args:
    out_dir: the run directory.
    seeds: the run's seeds.
    config: written once as text (a dict such as ``Config.to_dict()``, a ``Config``, or text).
    kept_rows: the rows (``metrics_log`` rows with ``seed`` and ``step_key``) the run keeps: the
      checkpoint's when it resumes, none for a new run. Each folder is rewritten to hold them alone.
    step_key: the row entry used as the x axis (default ``env_steps``).
  """

  def __init__(self, out_dir: str, seeds: Sequence[int], config: Any = None,
               kept_rows: Sequence[Mapping[str, Any]] = (), step_key: str = STEP_KEY):
    self.out_dir, self.seeds, self.step_key = out_dir, [int(s) for s in seeds], step_key
    points = self._points(kept_rows)
    self.writers = {s: SeedWriter(seed_dir(out_dir, s), config, [(step, v) for seed, step, v in points if seed == s])
                    for s in self.seeds}

  def _points(self, rows: Iterable[Mapping[str, Any]]) -> list[tuple[int, int, dict[str, float]]]:
    """``(seed, step, scalars)`` of each row: its metrics but ``seed`` and ``step_key``."""
    out = []
    for r in rows:
      seed = int(r["seed"])
      if seed not in self.seeds:
        raise LazyRLError(f"a TensorBoard row for seed {seed}, which is not one of this run's seeds "
                          f"({', '.join(map(str, self.seeds))})")
      if self.step_key not in r:
        raise LazyRLError(f"a TensorBoard row without {self.step_key!r} (the x axis); it has {sorted(r)}")
      values = {k: v for k, v in r.items() if k not in _NOT_SCALARS and k != self.step_key
                and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)}
      out.append((seed, int(r[self.step_key]), values))
    return out

  def write_rows(self, rows: Iterable[Mapping[str, Any]]) -> int:
    """Writes each row's metrics (all but ``seed`` and ``step_key``) at ``row[step_key]`` for
    ``row["seed"]``; returns how many rows were written (a row at a step not after its seed's last
    one is not)."""
    return sum(self.writers[seed].add_scalars(step, values) for seed, step, values in self._points(rows))

  def write_epoch(self, metrics: Mapping[str, Any], epoch: int) -> int:
    """:meth:`write_rows` of one epoch's metrics (``(num_seeds,)`` arrays, ``step_key`` among them)."""
    return self.write_rows(rows_from_metrics(metrics, self.seeds, epoch))

  def close(self) -> None:
    for w in self.writers.values():
      w.close()
