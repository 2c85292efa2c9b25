"""The progress bar of a training command: real env steps of every run on stderr (``tqdm``)."""
from __future__ import annotations

import sys
from typing import Mapping, Sequence

from lazyrl.run import metrics_log as runlog


def _steps(run) -> int:
  return int(run.config.epoch_length)


class Bar:
  """Real env steps of ``runs`` up to ``epochs`` epochs each, moved by the epochs' in-epoch
  reports (:mod:`lazyrl.engine.progress`) and set exactly after each epoch. A run is anything with
  ``config`` (``epoch_length``, ``algo``), ``epoch`` and ``title``
  (:class:`lazyrl.run.runner.Trainable`)."""

  def __init__(self, runs: Sequence, epochs: int):
    from tqdm.auto import tqdm  # pylint: disable=import-outside-toplevel
    self.runs = runs
    total = sum(max(epochs, r.epoch) * _steps(r) for r in runs)
    self.bar = tqdm(total=total, initial=self._done(), unit="step", file=sys.stderr, dynamic_ncols=True,
                    unit_scale=True, desc=runs[0].title if len(runs) == 1 else f"{len(runs)} runs")
    self.base = self.bar.n

  def _done(self) -> int:
    """The steps of every epoch the runs have finished."""
    return sum(r.epoch * _steps(r) for r in self.runs)

  def start(self) -> None:
    """An epoch starts: in-epoch reports count from the epochs finished so far."""
    self.base = self._done()

  def inside(self, steps: int) -> None:
    """An in-epoch report: ``steps`` real steps of the current epoch done."""
    target = self.base + steps
    if target > self.bar.n:
      self.bar.update(target - self.bar.n)

  def done(self, run, metrics: Mapping) -> None:
    """``run`` finished an epoch with ``metrics``: its return (mean ± s.e.) and the exact count."""
    post = runlog.progress_text(metrics)
    self.bar.set_postfix(post if len(self.runs) == 1 else {"run": run.config.algo, **post}, refresh=False)
    self.bar.update(self._done() - self.bar.n)

  def close(self) -> None:
    self.bar.close()
