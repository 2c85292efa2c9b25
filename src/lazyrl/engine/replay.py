"""Fixed-shape FIFO ring buffers as pytrees (mbrl-lib's ``ReplayBuffer``, docs/algorithm.md §1.5).

A :class:`Ring` owns ``storage`` rows of every field but uses only its first ``capacity`` rows
(``capacity`` is a traced value, so the rollout buffer can grow with the rollout length, docs/algorithm.md §1.5
"epoch start", without changing shapes). Rows ``[0, size)`` hold data; new rows go to ``ptr`` and
wrap around at ``capacity``, overwriting the oldest. All functions are pure and vmappable.
"""
from __future__ import annotations

from typing import Any, Mapping

import jax
import jax.numpy as jnp
from flax import struct

Transition = dict[str, jax.Array]  # obs, action, reward, next_obs, done


@struct.dataclass
class Ring:
  data: dict[str, jax.Array]  # each (storage, ...)
  ptr: jax.Array              # int32, next row to write, in [0, capacity)
  size: jax.Array             # int32, rows holding data, <= capacity
  capacity: jax.Array         # int32, logical capacity, <= storage

  @property
  def storage(self) -> int:
    return int(next(iter(self.data.values())).shape[0])


def transition_spec(obs_size: int, action_size: int) -> dict[str, tuple[tuple[int, ...], Any]]:
  """Field shapes and dtypes of one transition."""
  return {"obs": ((obs_size,), jnp.float32), "action": ((action_size,), jnp.float32),
          "reward": ((), jnp.float32), "next_obs": ((obs_size,), jnp.float32),
          "done": ((), jnp.bool_)}


def init(storage: int, spec: Mapping[str, tuple[tuple[int, ...], Any]],
         capacity: int | jax.Array | None = None) -> Ring:
  """An empty ring with ``storage`` rows per field (``capacity`` defaults to ``storage``)."""
  data = {k: jnp.zeros((storage,) + shape, dtype) for k, (shape, dtype) in spec.items()}
  cap = storage if capacity is None else capacity
  return Ring(data=data, ptr=jnp.int32(0), size=jnp.int32(0), capacity=jnp.asarray(cap, jnp.int32))


def add(ring: Ring, item: Mapping[str, jax.Array]) -> Ring:
  """Appends one row."""
  data = {k: ring.data[k].at[ring.ptr].set(jnp.asarray(item[k], ring.data[k].dtype))
          for k in ring.data}
  return ring.replace(data=data, ptr=(ring.ptr + 1) % ring.capacity,
                      size=jnp.minimum(ring.size + 1, ring.capacity))


def add_batch(ring: Ring, items: Mapping[str, jax.Array], mask: jax.Array | None = None) -> Ring:
  """Appends the rows of ``items`` whose ``mask`` is true, in order (masked rows are skipped).

  The batch must not exceed the capacity (checked where capacities are chosen).
  """
  n = next(iter(items.values())).shape[0]
  mask = jnp.ones((n,), bool) if mask is None else mask
  offset = jnp.cumsum(mask.astype(jnp.int32)) - 1
  pos = jnp.where(mask, (ring.ptr + offset) % ring.capacity, ring.storage)  # storage = dropped
  data = {k: ring.data[k].at[pos].set(jnp.asarray(items[k], ring.data[k].dtype), mode="drop")
          for k in ring.data}
  count = jnp.sum(mask.astype(jnp.int32))
  return ring.replace(data=data, ptr=(ring.ptr + count) % ring.capacity,
                      size=jnp.minimum(ring.size + count, ring.capacity))


def sample_indices(ring: Ring, key: jax.Array, n: int) -> jax.Array:
  """``n`` row indices drawn uniformly with replacement from the rows holding data."""
  return jax.random.randint(key, (n,), 0, jnp.maximum(ring.size, 1))


def gather(ring: Ring, idx: jax.Array) -> Transition:
  return {k: v[idx] for k, v in ring.data.items()}


def sample(ring: Ring, key: jax.Array, n: int) -> Transition:
  """``n`` rows drawn uniformly with replacement (mbrl-lib ``ReplayBuffer.sample``)."""
  return gather(ring, sample_indices(ring, key, n))


def sample_rows(data: Mapping[str, jax.Array], key: jax.Array, n: int) -> Transition:
  """``n`` rows of the fixed arrays ``data`` (e.g. ν), drawn uniformly with replacement."""
  idx = jax.random.randint(key, (n,), 0, next(iter(data.values())).shape[0])
  return {k: v[idx] for k, v in data.items()}


def resize(ring: Ring, capacity: jax.Array, chunk: int = 4096, can_shrink: bool = True) -> Ring:
  """Changes the logical capacity as mbrl-lib's ``maybe_replace_sac_buffer`` does (docs/algorithm.md §1.5).

  mbrl-lib makes a new buffer of the new capacity and ``add_batch``es the old buffer's rows in
  *physical* order ``[0, size)`` into it. Growing therefore leaves every row where it is and puts
  the pointer at ``size`` (no copy, so no second buffer in memory); shrinking keeps the last
  ``capacity`` physical rows, row ``i`` landing at ``i % capacity``. The shrink is done in place,
  ``chunk`` rows at a time in ascending order (row ``j`` reads a row ``i >= j``, so nothing is
  read after it is overwritten). An unchanged capacity leaves the ring as it is. With
  ``can_shrink=False`` (the caller knows the capacity never decreases) the shrink loop is not
  compiled at all: under ``vmap`` a loop whose trip count is batched copies its whole carry.
  """
  capacity = jnp.asarray(capacity, jnp.int32)
  n = ring.size
  start = jnp.maximum(n - capacity, 0)  # first physical row that survives

  def move(data):
    def body(c, data):
      j = c * chunk + jnp.arange(chunk)                      # destination rows
      src = start + (j - start) % jnp.maximum(capacity, 1)   # the surviving row congruent to j
      ok = j < capacity
      src = jnp.where(ok, src, 0)
      dst = jnp.where(ok, j, ring.storage)                   # storage = dropped
      return {k: v.at[dst].set(v[src], mode="drop") for k, v in data.items()}
    trips = jnp.where(n > capacity, (capacity + chunk - 1) // chunk, 0)  # no trip when growing
    return jax.lax.fori_loop(0, trips, body, data)

  data = move(ring.data) if can_shrink else ring.data
  same = capacity == ring.capacity
  return ring.replace(data=data, ptr=jnp.where(same, ring.ptr, n % capacity),
                      size=jnp.minimum(n, capacity), capacity=capacity)


def valid_mask(ring: Ring) -> jax.Array:
  """(storage,) bool: rows holding data."""
  return jnp.arange(ring.storage) < ring.size
