"""How runs train, apart from what they train: :class:`RunOptions`, one object from the command
line to the loop.

``train.py``'s run flags are its fields one to one (a flag's ``dest`` is the field's name, so
``lazyrl.cli.train`` builds the options from the parsed flags by name): a new run flag is a parser
argument and the field its consumer reads.
"""
from __future__ import annotations

import dataclasses
import math

from lazyrl.errors import LazyRLError


@dataclasses.dataclass(frozen=True)
class RunOptions:
  """The options of a training command (``train.py``'s run flags).

  Attributes:
    progress: a bar of real env steps on stderr (``--no-progress``: none), exact at every epoch's
      end and paced within an epoch by the previous one (:mod:`lazyrl.run.bar`); the compiled
      epoch is the same either way.
    tensorboard: TensorBoard events in each run's ``tb/`` (``--no-tensorboard``: none).
    checkpoint_every: a checkpoint every that many epochs, and after the last.
    budget_minutes: stop before a round of epochs (one epoch of every run) that would end more than
      this many minutes after ``started``, judged by the previous round's wall time.
    started: the ``time.perf_counter()`` the budget counts from (``None``: when training starts;
      ``train.py`` passes the start of its ``main``, so the dataset and the init count too).
    overwrite: a new run replaces a different run in its folder.
    stop_on_nonfinite: a NaN / inf stops the run at once instead of freezing its seed.
    devices: local devices to spread the seeds over (``None``: all of them).
    compile_cache: JAX's persistent compilation cache (``None``: ``$LAZYRL_COMPILE_CACHE`` or
      ``~/.cache/lazyrl/jax-compile``; ``"off"``: none; :func:`lazyrl.util.cache.enable_compilation_cache`).
  """

  progress: bool = True
  tensorboard: bool = True
  checkpoint_every: int = 1
  budget_minutes: float | None = None
  started: float | None = None
  overwrite: bool = False
  stop_on_nonfinite: bool = False
  devices: int | None = None
  compile_cache: str | None = None

  def __post_init__(self):
    if int(self.checkpoint_every) < 1:
      raise LazyRLError(f"checkpoint_every must be >= 1, got {self.checkpoint_every}")
    if self.budget_minutes is not None and not (self.budget_minutes > 0 and math.isfinite(self.budget_minutes)):
      raise LazyRLError(f"budget_minutes must be a positive number, got {self.budget_minutes}")

  def deadline(self, now: float) -> float | None:
    """The ``time.perf_counter()`` the budget ends at (``None``: no budget), for training that
    starts at ``now``."""
    if self.budget_minutes is None:
      return None
    return (now if self.started is None else self.started) + 60.0 * self.budget_minutes
