"""Real steps done inside a compiled epoch, reported to the host while it runs (progress bars).

With ``progress_every=N`` (:func:`lazyrl.engine.mbrl.lamps_step`), the epoch's scan calls
:func:`report` through ``jax.debug.callback`` after every N-th real step, with the steps done in
the epoch so far; the callback only reads the unbatched scan index, so it runs once per step
reached (once per device under ``shard_map``), whatever the number of seeds, and changes no
number of the epoch. ``N=0`` (the default) adds nothing to the program. :func:`listen` registers
the host function that receives the counts (the runner's progress bar).

JAX keeps no program with a host callback in its persistent compilation cache, so an epoch with
progress reports is compiled in every process.
"""
from __future__ import annotations

import contextlib
from typing import Callable, Iterator

import jax

_listeners: list[Callable[[int], None]] = []


def _deliver(steps) -> None:
  for f in list(_listeners):
    f(int(steps))


@contextlib.contextmanager
def listen(fn: Callable[[int], None]) -> Iterator[None]:
  """Calls ``fn(real steps done in the epoch)`` for every report while the block runs."""
  _listeners.append(fn)
  try:
    yield
  finally:
    _listeners.remove(fn)


def report(every: int, i: jax.Array) -> None:
  """Inside the epoch's scan at step index ``i`` (unbatched): reports ``i + 1`` steps when it is a
  multiple of ``every``; nothing for ``every=0``."""
  if every <= 0:
    return
  jax.lax.cond((i + 1) % every == 0, lambda: jax.debug.callback(_deliver, i + 1), lambda: None)
