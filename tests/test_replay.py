"""Ring buffers: FIFO order, masked batch adds, wrap-around, resizing (spec §1.5)."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.data import replay

SPEC = {"x": ((), jnp.float32)}


def contents(r):
  """Rows in FIFO order (oldest first)."""
  size, cap, ptr = int(r.size), int(r.capacity), int(r.ptr)
  start = (ptr - size) % cap
  return [float(r.data["x"][(start + i) % cap]) for i in range(size)]


def test_add_and_wraparound():
  r = replay.init(8, SPEC, capacity=5)
  for i in range(7):
    r = replay.add(r, {"x": i})
  assert contents(r) == [2, 3, 4, 5, 6] and int(r.size) == 5


def test_masked_batch_add():
  r = replay.init(10, SPEC, capacity=6)
  r = replay.add_batch(r, {"x": jnp.arange(5.0)}, mask=jnp.array([1, 0, 1, 1, 0], bool))
  assert contents(r) == [0, 2, 3]
  r = replay.add_batch(r, {"x": jnp.arange(10.0, 15.0)})
  assert contents(r) == [3, 10, 11, 12, 13, 14]
  assert np.all(np.asarray(r.data["x"][6:]) == 0)  # storage beyond the capacity is never written


class MbrlLibBuffer:
  """numpy model of mbrl-lib's ``ReplayBuffer`` (add, add_batch with wrap-around, get_all)."""

  def __init__(self, capacity):
    self.x = np.zeros(capacity)
    self.capacity, self.cur_idx, self.num_stored = capacity, 0, 0

  def add(self, v):
    self.x[self.cur_idx] = v
    self.cur_idx = (self.cur_idx + 1) % self.capacity
    self.num_stored = min(self.num_stored + 1, self.capacity)

  def replaced(self, capacity):
    """``maybe_replace_sac_buffer``: unchanged capacity keeps the buffer; otherwise a new buffer
    filled with ``get_all()`` in storage order."""
    if capacity == self.capacity:
      return self
    new = MbrlLibBuffer(capacity)
    for v in self.x[:self.num_stored]:
      new.add(v)
    return new

  def contents(self):
    return self.x[:self.num_stored].tolist()


def physical(r):
  return np.asarray(r.data["x"][:int(r.size)]).tolist()


@pytest.mark.parametrize("caps", [(4, 7, 3), (5, 5, 9), (6, 2, 11), (3, 12, 1)])
def test_resize_matches_mbrl_lib_replacement(caps):
  first, second, third = caps
  r, ref = replay.init(12, SPEC, capacity=first), MbrlLibBuffer(first)
  rng = np.random.default_rng(sum(caps))
  resize = jax.jit(functools.partial(replay.resize, chunk=2))  # chunk < capacity: several chunks
  for cap in (second, third):
    for _ in range(int(rng.integers(1, 15))):
      v = float(rng.integers(1, 1000))
      r, _ = replay.add(r, {"x": v}), ref.add(v)
    r, ref = resize(r, jnp.int32(cap)), ref.replaced(cap)
    assert physical(r) == ref.contents() and int(r.ptr) == ref.cur_idx and int(r.capacity) == cap
  for _ in range(5):  # writing after the resize continues where mbrl-lib does
    r, _ = replay.add(r, {"x": -1.0}), ref.add(-1.0)
  assert physical(r) == ref.contents()


def test_sampling_only_from_written_rows():
  r = replay.init(100, SPEC)
  r = replay.add_batch(r, {"x": jnp.arange(1.0, 8.0)})
  s = replay.sample(r, jax.random.key(0), 2000)["x"]
  assert set(np.asarray(s).tolist()) == set(range(1, 8))
