"""Fixed-capacity aggregated data sets (docs/algorithm.md §2.8 / Part 3 / §4.2 `dataset`): arrays + count + mask.

The original code appends to a deque whose cap is never reached; here the capacity is set to the
run's total number of samples, so appends never wrap and shapes stay fixed under `jit`/`vmap`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Buffer:
  data: dict  # name -> [capacity, ...]
  count: jax.Array  # number of valid rows (a prefix)

  @property
  def capacity(self) -> int:
    return jax.tree.leaves(self.data)[0].shape[0]

  def mask(self):
    """[capacity] bool, True on the valid prefix."""
    return jnp.arange(self.capacity) < self.count


def empty(capacity: int, example: dict) -> Buffer:
  """A buffer of ``capacity`` rows shaped like one row of ``example`` (name -> array)."""
  data = {k: jnp.zeros((capacity,) + jnp.shape(v), jnp.asarray(v).dtype) for k, v in example.items()}
  return Buffer(data, jnp.zeros((), jnp.int32))


def append(buf: Buffer, batch: dict) -> Buffer:
  """Append a batch (name -> [b, ...]) after the valid prefix (rows beyond capacity are dropped)."""
  data = {k: jax.lax.dynamic_update_slice_in_dim(buf.data[k], batch[k].astype(buf.data[k].dtype),
                                                 buf.count, axis=0)
          for k in buf.data}
  b = jax.tree.leaves(batch)[0].shape[0]
  return Buffer(data, jnp.minimum(buf.count + b, buf.capacity))
