"""Real steps done inside a compiled epoch, reported to the host while it runs (progress bars).

With ``progress_every=N`` (:func:`lazyrl.engine.mbrl.lamps_step`), the epoch's steps run through
:func:`scan`: an outer scan over chunks of N steps, each an inner scan of the unchanged step,
followed by one ``jax.debug.callback`` with the steps done in the epoch so far. The step loop keeps
no host call and no per-step branch (a ``lax.cond`` around the callback in every step cost 9–11 % of
a GPU epoch, benchmarks/README.md); the callback reads only the unbatched chunk index, so it runs once
per chunk (once per device under ``shard_map``), whatever the number of seeds, and changes no number
of the epoch. ``N=0`` (the default) is one plain ``lax.scan``. :func:`listen` registers the host
function that receives the counts (the runner's progress bar).

JAX keeps no program with a host callback in its persistent compilation cache, so an epoch with
progress reports is compiled in every process.
"""
from __future__ import annotations

import contextlib
from typing import Callable, Iterator

import jax
import jax.numpy as jnp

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


def scan(step: Callable, carry, length: int, every: int = 0):
  """``step(carry, i) -> carry`` for ``i = 0 … length - 1``, as ``lax.scan``; returns the final carry.

  With ``every > 0``, reports ``every, 2·every, …`` steps to the listeners as the chunks finish (the
  steps past the last full chunk run after it, unreported). The same steps in the same order: the
  same numbers as ``every=0``."""
  def body(c, i):
    return step(c, i), None

  if every <= 0:
    return jax.lax.scan(body, carry, jnp.arange(length))[0]
  chunks, rest = divmod(length, every)

  def chunk(c, start):
    c = jax.lax.scan(body, c, start + jnp.arange(every))[0]
    jax.debug.callback(_deliver, start + every)
    return c, None

  carry = jax.lax.scan(chunk, carry, every * jnp.arange(chunks))[0]
  if rest:
    carry = jax.lax.scan(body, carry, chunks * every + jnp.arange(rest))[0]
  return carry
