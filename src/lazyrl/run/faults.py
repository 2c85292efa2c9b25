"""NaN / inf in a run: which seeds are at fault, the messages that name them, and the seeds frozen.

Every epoch reports ``nonfinite``, the bitmask of ``NONFINITE_QUANTITIES`` set inside the compiled
epoch (:mod:`lazyrl.engine.numerics`). A seed whose epoch has a bit set or a non-finite metric is at
fault: :func:`check_finite` raises :class:`NumericalFault` at once (``--stop-on-nonfinite``), while
:class:`SeedFaults` keeps the record of a run whose faulty seeds are frozen and whose other seeds
train on (the default; :meth:`lazyrl.run.runner.Run.step` does the freezing).
"""
from __future__ import annotations

import sys
from typing import Sequence

import numpy as np

from lazyrl.engine.numerics import fault_names


class NumericalFault(RuntimeError):
  """A NaN or inf appeared in a run (the message names the seed, epoch and quantity).

  ``frozen`` is True when the run trained to its end with the faulty seeds frozen.
  """

  frozen = False


def fault_masks(metrics: dict[str, np.ndarray]) -> np.ndarray:
  """Per seed: the epoch's ``nonfinite`` bitmask as an integer (a NaN mask counts as bit 0)."""
  return np.nan_to_num(np.asarray(metrics["nonfinite"], np.float64), nan=1.0).astype(np.int64)


def faulty_seeds(metrics: dict[str, np.ndarray]) -> np.ndarray:
  """Per seed: whether its epoch reported a NaN / inf (``nonfinite`` > 0 or a non-finite metric)."""
  bad = fault_masks(metrics) > 0
  for v in metrics.values():
    bad |= ~np.isfinite(np.asarray(v))
  return bad


def fault_message(metrics: dict[str, np.ndarray], seeds: Sequence[int], epoch: int,
                  among: Sequence[bool] | None = None) -> str | None:
  """``non-finite values (NaN/inf) in seed S (also seeds ...) at epoch E: QUANTITIES`` for the
  faulty seeds (of those ``among`` marks), or None when there is none.

  The quantities found first are named first (:func:`lazyrl.engine.numerics.fault_names`), then
  those that followed within the epoch and any other non-finite metric (of the first such seed).
  """
  mask = fault_masks(metrics)
  bad = faulty_seeds(metrics)
  if among is not None:
    bad &= np.asarray(among, bool)
  if not bad.any():
    return None
  i = int(np.argmax(bad))
  names, first = fault_names(mask[i]), fault_names(mask[i], first=True) or fault_names(mask[i])
  later = [q for q in names if q not in first]
  others = [k for k, v in sorted(metrics.items()) if not np.isfinite(np.asarray(v)[i])]
  what = ", ".join(first) if names else "metrics " + ", ".join(others)
  if later:
    what += f" (then also {', '.join(later)})"
  if names and others:
    what += f" (non-finite metrics: {', '.join(others)})"
  also = [int(seeds[j]) for j in np.flatnonzero(bad) if j != i]
  where = f"seed {seeds[i]}" + (f" (also seeds {', '.join(map(str, also))})" if also else "")
  return f"non-finite values (NaN/inf) in {where} at epoch {epoch}: {what}"


def check_finite(metrics: dict[str, np.ndarray], seeds: Sequence[int], epoch: int) -> None:
  """Raises :class:`NumericalFault` naming the first seed, the epoch and the quantities at fault
  (:func:`fault_message`)."""
  message = fault_message(metrics, seeds, epoch)
  if message is not None:
    raise NumericalFault(message)


def _seeds_word(n: int) -> str:
  return "seeds" if n > 1 else "seed"


class SeedFaults:
  """The faults of a run whose faulty seeds are frozen while the others train on.

  ``frozen`` maps a seed's index to ``{"state": ..., "row": ...}``: the state it is held at (on
  the host) and the row it repeats in ``metrics.csv``. ``messages`` has one
  :func:`fault_message` per epoch that froze a seed (kept in the checkpoints, so a resumed run
  names the faults of its earlier processes).
  """

  def __init__(self, seeds: Sequence[int], messages: Sequence[str] = ()):
    self.seeds = [int(s) for s in seeds]
    self.messages = list(messages)
    self.frozen: dict[int, dict] = {}

  def freeze(self, index: int, state, row: dict) -> None:
    self.frozen[index] = {"state": state, "row": row}

  def new_faults(self, metrics: dict[str, np.ndarray], epoch: int) -> list[int]:
    """The seeds (indices) not frozen yet whose epoch ``epoch`` was not finite. Records the
    epoch's message and says on stderr that they freeze; raises :class:`NumericalFault` naming
    every fault so far when no seed would be left (as with ``stop_on_nonfinite``)."""
    live = np.asarray([i not in self.frozen for i in range(len(self.seeds))])
    message = fault_message(metrics, self.seeds, epoch, among=live)
    if message is None:
      return []
    new = np.flatnonzero(faulty_seeds(metrics) & live).tolist()
    if len(new) == int(live.sum()):
      raise NumericalFault("; ".join(self.messages + [message]))
    self.messages.append(message)
    names = ", ".join(str(self.seeds[i]) for i in new)
    print(f"lazyrl: {message}; {_seeds_word(len(new))} {names} frozen at the last good state, "
          f"the other seeds go on", file=sys.stderr, flush=True)
    return new

  def summary(self) -> str | None:
    """Every fault and which seeds went on, or None when there was none."""
    if not self.messages:
      return None
    frozen = ", ".join(str(self.seeds[i]) for i in sorted(self.frozen))
    return (f"{'; '.join(self.messages)} ({_seeds_word(len(self.frozen))} {frozen} frozen at the last "
            f"good state, rows with frozen=1 in metrics.csv; the other seeds trained to the end)")
