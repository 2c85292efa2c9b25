"""TensorBoard logs of a run: ``<out>/tb/seed-<k>/``, one scalar per metric per epoch at x = real env steps.

    log = TensorBoardLog(out_dir, seeds, config=record["config"])   # a fresh run
    log.write_rows(rows)            # after each epoch: metrics_log rows (seed, epoch, env_steps, ...)
    log.close()

    tensorboard --logdir <out>/tb   # one TensorBoard run per seed

Each seed's folder is written by ``tensorboardX``: every metric of a row is a scalar (tag = the
metric's name, the row's ``epoch`` included) at ``global_step = env_steps``; the config is text
(tag ``config``) at step 0, once. Events are flushed after each epoch.

**Resume.** ``kept_rows`` tells what the resumed run keeps: the checkpoint's rows on resume, ``[]``
for a fresh run over an old folder. Events of an earlier session at steps past those rows are
purged (``tensorboardX``'s ``purge_step``: a ``SessionLog.START`` that TensorBoard honours), and
rows at steps the folder still holds are skipped. With ``kept_rows=None`` nothing is purged and
every row at or before the last step already written is skipped, so writing the same rows again
adds nothing (e.g. all of a resumed run's rows, to fill a folder that lacks some).

:func:`read_scalars` and :func:`read_text` read a folder back (plain protobuf parsing of the event
files, the purge applied as TensorBoard does); they need no ``tensorboard`` install.
"""
from __future__ import annotations

import itertools
import json
import os
import struct
import time
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from lazyrl.errors import LazyRLError

TB_DIR = "tb"
CONFIG_TAG = "config"
STEP_KEY = "env_steps"
_NOT_SCALARS = ("seed",)
_TEXT_SUFFIX = "/text_summary"  # tensorboardX's tag for text
_counter = itertools.count()


def seed_dir(out_dir: str, seed: int) -> str:
  """``<out_dir>/tb/seed-<seed>``."""
  return os.path.join(out_dir, TB_DIR, f"seed-{int(seed)}")


# ---- reading -------------------------------------------------------------------------------------


def event_files(logdir: str) -> list[str]:
  """The event files of ``logdir`` in TensorBoard's order (by name: creation time first)."""
  if not os.path.isdir(logdir):
    return []
  return [os.path.join(logdir, n) for n in sorted(os.listdir(logdir)) if "tfevents" in n
          and os.path.isfile(os.path.join(logdir, n))]


def _masked_crc(data: bytes) -> int:
  from tensorboardX.crc32c import crc32c  # pylint: disable=import-outside-toplevel
  crc = crc32c(data)
  return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _records(path: str) -> Iterator[bytes]:
  """The records of a TFRecord file; stops at a truncated or damaged one (a crash mid-write)."""
  with open(path, "rb") as f:
    while True:
      header = f.read(12)
      if len(header) < 12:
        return
      (length,), (length_crc,) = struct.unpack("<Q", header[:8]), struct.unpack("<I", header[8:])
      if _masked_crc(header[:8]) != length_crc:
        return
      data = f.read(length)
      footer = f.read(4)
      if len(data) < length or len(footer) < 4 or struct.unpack("<I", footer)[0] != _masked_crc(data):
        return
      yield data


def read_events(logdir: str, purge: bool = True) -> tuple[dict[str, list[tuple[int, float]]],
                                                         dict[str, list[tuple[int, str]]]]:
  """``(scalars, texts)`` of ``logdir``: ``{tag: [(step, value), ...]}`` in write order.

  With ``purge`` (TensorBoard's view) a ``SessionLog.START`` at step ``s`` discards the events
  read before it at steps ``>= s``. Text tags are given without tensorboardX's ``/text_summary``.
  """
  from tensorboardX.proto import event_pb2  # pylint: disable=import-outside-toplevel
  scalars: dict[str, list[tuple[int, float]]] = {}
  texts: dict[str, list[tuple[int, str]]] = {}
  for path in event_files(logdir):
    for data in _records(path):
      event = event_pb2.Event()
      try:
        event.ParseFromString(data)
      except Exception:  # pylint: disable=broad-except  # a damaged record: the rest is unreadable
        break
      if purge and event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
        for store in (scalars, texts):
          for tag in list(store):
            store[tag] = [x for x in store[tag] if x[0] < event.step]
        continue
      if not event.HasField("summary"):
        continue
      for v in event.summary.value:
        kind = v.WhichOneof("value")
        if kind == "simple_value":
          scalars.setdefault(v.tag, []).append((int(event.step), float(v.simple_value)))
        elif kind == "tensor" and v.metadata.plugin_data.plugin_name == "text":
          tag = v.tag[:-len(_TEXT_SUFFIX)] if v.tag.endswith(_TEXT_SUFFIX) else v.tag
          text = b"".join(v.tensor.string_val).decode("utf-8", "replace")
          texts.setdefault(tag, []).append((int(event.step), text))
  return ({k: v for k, v in scalars.items() if v}, {k: v for k, v in texts.items() if v})


def read_scalars(logdir: str, purge: bool = True) -> dict[str, list[tuple[int, float]]]:
  """``{tag: [(step, value), ...]}`` of ``logdir`` (see :func:`read_events`)."""
  return read_events(logdir, purge)[0]


def read_text(logdir: str, purge: bool = True) -> dict[str, list[tuple[int, str]]]:
  """``{tag: [(step, text), ...]}`` of ``logdir`` (see :func:`read_events`)."""
  return read_events(logdir, purge)[1]


def last_step(logdir: str) -> int | None:
  """The largest step of a scalar in ``logdir`` (after the purge), or None."""
  steps = [s for points in read_scalars(logdir).values() for s, _ in points]
  return max(steps) if steps else None


# ---- writing -------------------------------------------------------------------------------------


def config_text(config: Any) -> str:
  """A config (a dict, an object with ``to_dict()``, or text) as markdown: indented JSON."""
  if hasattr(config, "to_dict"):
    config = config.to_dict()
  text = config if isinstance(config, str) else json.dumps(config, indent=2, sort_keys=True, default=str)
  return "\n".join("    " + line for line in text.splitlines())


class SeedWriter:
  """The event files of one seed's folder; steps it already holds are never written twice.

  Args:
    logdir: the folder (created if missing).
    keep_until: the last step the resumed run keeps (``-1``: none): events of an earlier session
      past it are purged. ``None``: nothing is purged.
  """

  def __init__(self, logdir: str, keep_until: int | None = None, flush_secs: int = 120):
    self.logdir = logdir
    self._flush_secs = flush_secs
    self._writer = None
    try:
      os.makedirs(logdir, exist_ok=True)
    except OSError as e:
      raise LazyRLError(f"could not create the TensorBoard folder {logdir}: {e.strerror or e}") from None
    scalars, texts = read_events(logdir)
    steps = [s for points in scalars.values() for s, _ in points] + \
            [s for points in texts.values() for s, _ in points]
    self._purge_step = None
    if keep_until is not None:
      if any(s > keep_until for s in steps):
        self._purge_step = int(keep_until) + 1
      scalars = {t: [p for p in points if p[0] <= keep_until] for t, points in scalars.items()}
      texts = {t: [p for p in points if p[0] <= keep_until] for t, points in texts.items()}
    kept = [s for points in scalars.values() for s, _ in points]
    self.last_step: int | None = max(kept) if kept else None
    self.has_config = bool(texts.get(CONFIG_TAG))
    if self._purge_step is not None:
      self._open()  # the purge marker is written now, so a reader sees it even before a new row

  def _open(self):
    if self._writer is None:
      from tensorboardX import SummaryWriter  # pylint: disable=import-outside-toplevel
      # a suffix that sorts by creation (TensorBoard reads the files by name) and never repeats
      suffix = f".{time.time_ns():020d}.{os.getpid()}.{next(_counter)}"
      self._writer = SummaryWriter(self.logdir, purge_step=self._purge_step, flush_secs=self._flush_secs,
                                   filename_suffix=suffix)
      self._writer.flush()
    return self._writer

  def add_config(self, config: Any) -> bool:
    """Writes the config as text at step 0 unless the folder holds it; True when written."""
    if self.has_config:
      return False
    self._open().add_text(CONFIG_TAG, config_text(config), global_step=0)
    self._writer.flush()
    self.has_config = True
    return True

  def add_scalars(self, step: int, scalars: Mapping[str, float]) -> bool:
    """Writes one scalar per entry at ``step``; skipped (False) when ``step`` is not after the
    last step written."""
    step = int(step)
    if self.last_step is not None and step <= self.last_step:
      return False
    w = self._open()
    for tag, value in sorted(scalars.items()):
      w.add_scalar(tag, float(value), global_step=step)
    w.flush()
    self.last_step = step
    return True

  def flush(self) -> None:
    if self._writer is not None:
      self._writer.flush()

  def close(self) -> None:
    if self._writer is not None:
      self._writer.close()
      self._writer = None

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()


class TensorBoardLog:
  """A run's TensorBoard folders, one :class:`SeedWriter` per seed under ``<out_dir>/tb/``.

  Args:
    out_dir: the run directory.
    seeds: the run's seeds.
    config: written once as text (a dict such as ``Config.to_dict()``, a ``Config``, or text).
    kept_rows: the rows (``metrics_log`` rows with ``seed`` and ``step_key``) the run keeps when it
      resumes, ``[]`` for a fresh run; events past them are purged. ``None``: nothing is purged,
      rows at steps already written are skipped.
    step_key: the row entry used as the x axis (default ``env_steps``).
  """

  def __init__(self, out_dir: str, seeds: Sequence[int], config: Any = None,
               kept_rows: Sequence[Mapping[str, Any]] | None = None, step_key: str = STEP_KEY):
    self.out_dir, self.seeds, self.step_key = out_dir, [int(s) for s in seeds], step_key
    keep: dict[int, int | None] = {s: None for s in self.seeds}
    if kept_rows is not None:
      for s in self.seeds:
        steps = [int(r[step_key]) for r in kept_rows if int(r["seed"]) == s and step_key in r]
        keep[s] = max(steps) if steps else -1
    self.writers = {s: SeedWriter(seed_dir(out_dir, s), keep[s]) for s in self.seeds}
    if config is not None:
      for w in self.writers.values():
        w.add_config(config)

  def write_rows(self, rows: Iterable[Mapping[str, Any]]) -> int:
    """Writes each row's metrics (all but ``seed`` and ``step_key``) at ``row[step_key]`` for
    ``row["seed"]``; returns how many rows were written (rows at steps already held are not)."""
    written = 0
    for r in rows:
      seed = int(r["seed"])
      if seed not in self.writers:
        raise LazyRLError(f"a TensorBoard row for seed {seed}, which is not one of this run's seeds "
                          f"({', '.join(map(str, self.seeds))})")
      if self.step_key not in r:
        raise LazyRLError(f"a TensorBoard row without {self.step_key!r} (the x axis); it has {sorted(r)}")
      values = {k: v for k, v in r.items() if k not in _NOT_SCALARS and k != self.step_key
                and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)}
      written += self.writers[seed].add_scalars(int(r[self.step_key]), values)
    return written

  def write_epoch(self, metrics: Mapping[str, Any], epoch: int) -> int:
    """:meth:`write_rows` of one epoch's metrics (``(num_seeds,)`` arrays, ``step_key`` among them)."""
    rows = []
    for i, seed in enumerate(self.seeds):
      row = {k: float(np.asarray(v)[i]) for k, v in metrics.items()}
      row.update(seed=seed, epoch=int(epoch))
      rows.append(row)
    return self.write_rows(rows)

  def close(self) -> None:
    for w in self.writers.values():
      w.close()

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()
