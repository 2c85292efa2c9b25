"""Ring buffers: FIFO order, masked batch adds, wrap-around, resizing (docs/algorithm.md §1.5)."""
import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.engine import replay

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


def test_resize_growing_leaves_rows_in_place():
  """mbrl-lib's replacement when growing: rows stay where they are, the pointer moves to the row
  count (every case, shrinking included, against a model of mbrl-lib's buffer: test_properties)."""
  r = replay.init(10, SPEC, capacity=4)
  for i in range(6):
    r = replay.add(r, {"x": i})
  grown = replay.resize(r, jnp.int32(7), can_shrink=False)
  assert np.asarray(grown.data["x"][:4]).tolist() == [4, 5, 2, 3] and int(grown.ptr) == 4
  assert int(grown.size) == 4 and int(grown.capacity) == 7
  assert int(replay.resize(grown, jnp.int32(7)).ptr) == 4  # unchanged capacity: unchanged ring


def test_sampling_only_from_written_rows():
  r = replay.init(100, SPEC)
  r = replay.add_batch(r, {"x": jnp.arange(1.0, 8.0)})
  s = replay.sample(r, jax.random.key(0), 2000)["x"]
  assert set(np.asarray(s).tolist()) == set(range(1, 8))


def test_sample_rows_of_fixed_arrays_keeps_rows_together():
  """``sample_rows`` (ν's sampler): every field of a drawn row comes from the same row."""
  data = {"obs": jnp.arange(6.0)[:, None] * jnp.ones((6, 3)), "reward": jnp.arange(6.0)}
  s = replay.sample_rows(data, jax.random.key(1), 500)
  assert set(np.asarray(s["reward"]).tolist()) == set(range(6))
  np.testing.assert_array_equal(np.asarray(s["obs"]), np.asarray(s["reward"])[:, None] * np.ones((1, 3)))
