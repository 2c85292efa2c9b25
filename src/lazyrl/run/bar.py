"""The progress bar of a training command: real env steps of every run on stderr (``tqdm``).

A compiled epoch sends nothing to the host while it runs (a program with host callbacks would
stay out of JAX's persistent compilation cache, so every process would compile it again). So the
bar is exact at every epoch's end, and within an epoch it moves at the pace of that run's previous
epoch in this process, up to 95% of the epoch; during a run's first epoch here only its clock
moves.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Mapping, Sequence

from lazyrl.run import metrics_log as runlog

TICK_S = 0.5      # how often the bar moves within an epoch
PACED_SHARE = 0.95  # the share of an epoch the bar may reach before the epoch has ended


def _steps(run) -> int:
  return int(run.config.epoch_length)


class Bar:
  """Real env steps of ``runs`` up to ``epochs`` epochs each, set exactly after each epoch and
  paced within one by the run's previous epoch. A run is anything with ``config``
  (``epoch_length``, ``algo``), ``epoch`` and ``title`` (:class:`lazyrl.run.runner.Trainable`)."""

  def __init__(self, runs: Sequence, epochs: int):
    from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel
    self.runs = runs
    total = sum(max(epochs, r.epoch) * _steps(r) for r in runs)
    self.bar = tqdm(total=total, initial=self._done(), unit="step", file=sys.stderr, dynamic_ncols=True,
                    unit_scale=True, desc=runs[0].title if len(runs) == 1 else f"{len(runs)} runs")
    self.lock = threading.Lock()
    self.epoch_s: dict[int, float] = {}  # id(run) -> wall seconds of its last epoch
    self.started = None                  # (run, time) of the epoch under way
    self.stop = threading.Event()
    self.ticker = threading.Thread(target=self._tick, name="lazyrl-progress", daemon=True)
    self.ticker.start()

  def _done(self) -> int:
    """The steps of every epoch the runs have finished."""
    return sum(r.epoch * _steps(r) for r in self.runs)

  def position(self, now: float) -> int:
    """Where the bar stands at ``now``: the finished epochs' steps, plus the running epoch's share
    of its run's previous epoch time (at most :data:`PACED_SHARE`)."""
    done = self._done()
    if self.started is None:
      return done
    run, t0 = self.started
    last = self.epoch_s.get(id(run))
    if not last:
      return done
    return done + int(_steps(run) * min(PACED_SHARE, (now - t0) / last))

  def _tick(self) -> None:
    while not self.stop.wait(TICK_S):
      with self.lock:
        target = self.position(time.perf_counter())
        if target > self.bar.n:
          self.bar.update(target - self.bar.n)
        else:
          self.bar.refresh()  # the elapsed time moves

  def start(self, run) -> None:
    """``run``'s epoch starts."""
    with self.lock:
      self.started = (run, time.perf_counter())

  def done(self, run, metrics: Mapping) -> None:
    """``run`` finished an epoch with ``metrics``: its return (mean ± s.e.) and the exact count."""
    with self.lock:
      if self.started is not None and self.started[0] is run:
        self.epoch_s[id(run)] = time.perf_counter() - self.started[1]
      self.started = None
      post = runlog.progress_text(metrics)
      if len(self.runs) > 1:
        post = {"run": run.config.algo, **post}
      self.bar.set_postfix(post, refresh=False)
      self.bar.update(self._done() - self.bar.n)

  def close(self) -> None:
    self.stop.set()
    self.ticker.join()
    self.bar.close()
