"""Property tests (hypothesis): ring buffers, the input normalizer, the rollout-length schedule.

Each is checked against a small pure-Python / numpy reference written here: a model of mbrl-lib's
``ReplayBuffer`` (``add``, ``add_batch`` with its wrap-around split, ``sample`` from
``[0, num_stored)``, and ``maybe_replace_sac_buffer``'s resize), numpy float64 statistics
(mbrl-lib ``Normalizer``: mean, unbiased std, std < 1e-12 -> 1), and exact rational arithmetic for
``int(truncated_linear(...))`` (docs/algorithm.md §1.2). The functions under test are jitted once (fixed shapes).
"""
import dataclasses
import functools
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lazyrl.engine import replay
from lazyrl.engine import ensemble, rollouts

from engine_helpers import tiny_config

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ---- ring buffers -----------------------------------------------------------------------------------

STORAGE, BATCH, SAMPLES = 16, 5, 2000
SPEC = {"x": ((), jnp.float32)}


class MbrlLibReplayBuffer:
  """Python model of mbrl-lib's ``ReplayBuffer`` (one scalar field)."""

  def __init__(self, capacity):
    self.x = np.zeros(capacity)
    self.capacity, self.cur_idx, self.num_stored = capacity, 0, 0

  def add(self, v):
    self.x[self.cur_idx] = v
    self.cur_idx = (self.cur_idx + 1) % self.capacity
    self.num_stored = min(self.num_stored + 1, self.capacity)

  def add_batch(self, values):
    """mbrl-lib's ``add_batch``: the part past the end wraps to row 0 (batch <= capacity)."""
    values = np.asarray(values, float)
    assert len(values) <= self.capacity
    start = 0
    if self.cur_idx + len(values) > self.capacity:
      first = self.capacity - self.cur_idx
      self.x[self.cur_idx:] = values[:first]
      start, self.cur_idx, self.num_stored = first, 0, self.capacity
    rest = len(values) - start
    self.x[self.cur_idx:self.cur_idx + rest] = values[start:]
    self.cur_idx = (self.cur_idx + rest) % self.capacity
    self.num_stored = min(self.num_stored + rest, self.capacity)

  def replaced(self, capacity):
    """``maybe_replace_sac_buffer``: unless the capacity is unchanged, a new buffer filled by
    ``add_batch(get_all())`` in storage order (in batches of at most the new capacity, which
    mbrl-lib's ``add_batch`` assumes)."""
    if capacity == self.capacity:
      return self
    new = MbrlLibReplayBuffer(capacity)
    rows = self.x[:self.num_stored]
    for i in range(0, len(rows), capacity):
      new.add_batch(rows[i:i + capacity])
    return new

  def stored(self):
    return self.x[:self.num_stored].tolist()


_add = jax.jit(replay.add)
_add_batch = jax.jit(replay.add_batch)
_resize = jax.jit(functools.partial(replay.resize, chunk=3))  # several chunks per resize
_sample = jax.jit(lambda ring, key: replay.gather(ring, replay.sample_indices(ring, key, SAMPLES)))
_indices = jax.jit(lambda ring, key: replay.sample_indices(ring, key, SAMPLES))

OPS = st.lists(st.one_of(
    st.tuples(st.just("add")),
    st.tuples(st.just("batch"), st.lists(st.booleans(), min_size=BATCH, max_size=BATCH)),
    st.tuples(st.just("resize"), st.integers(1, STORAGE))), min_size=1, max_size=30)


def _check(ring, ref):
  size, ptr, cap = int(ring.size), int(ring.ptr), int(ring.capacity)
  assert (size, ptr, cap) == (ref.num_stored, ref.cur_idx, ref.capacity)
  assert np.asarray(ring.data["x"][:size]).tolist() == ref.stored()
  np.testing.assert_array_equal(np.asarray(replay.valid_mask(ring)), np.arange(STORAGE) < size)


@SETTINGS
@given(capacity=st.integers(1, STORAGE), ops=OPS, seed=st.integers(0, 2**31 - 1))
def test_ring_matches_mbrl_lib_buffer(capacity, ops, seed):
  """add / masked add_batch / resize keep rows, pointer and count equal to mbrl-lib's; samples
  come only from written rows and reach each of them."""
  ring, ref = replay.init(STORAGE, SPEC, capacity=capacity), MbrlLibReplayBuffer(capacity)
  counter = 1.0  # every written value is distinct and > 0 (unwritten storage is 0)
  for op in ops:
    if op[0] == "add":
      ring, _ = _add(ring, {"x": jnp.float32(counter)}), ref.add(counter)
      counter += 1
    elif op[0] == "batch":
      mask = np.asarray(op[1])
      mask &= np.cumsum(mask) <= ref.capacity  # a batch never exceeds the capacity
      values = counter + np.arange(BATCH)
      ring = _add_batch(ring, {"x": jnp.asarray(values, jnp.float32)}, jnp.asarray(mask))
      ref.add_batch(values[mask])
      counter += BATCH
    else:
      ring, ref = _resize(ring, jnp.int32(op[1])), ref.replaced(op[1])
    _check(ring, ref)
  key = jax.random.key(seed)
  idx = np.asarray(_indices(ring, key))
  drawn = np.asarray(_sample(ring, key)["x"])
  if ref.num_stored:
    assert idx.min() >= 0 and idx.max() < ref.num_stored
    assert set(drawn.tolist()) == set(ref.stored())  # only written rows, and every one of them
  else:
    assert np.all(idx == 0)


@SETTINGS
@given(capacity=st.integers(1, STORAGE), n=st.integers(0, 3 * STORAGE))
def test_insertion_counts(capacity, n):
  """After n single adds: size = min(n, capacity), pointer = n mod capacity, the newest rows kept."""
  ring = replay.init(STORAGE, SPEC, capacity=capacity)
  for i in range(n):
    ring = _add(ring, {"x": jnp.float32(i + 1)})
  assert int(ring.size) == min(n, capacity) and int(ring.ptr) == n % capacity
  kept = sorted(np.asarray(ring.data["x"][:int(ring.size)]).tolist())
  assert kept == [float(v) for v in range(max(n - capacity, 0) + 1, n + 1)]
  assert np.all(np.asarray(ring.data["x"][capacity:]) == 0)  # storage beyond the capacity untouched


# ---- input normalizer ----------------------------------------------------------------------------------

ROWS, DIM = 12, 3
_fit = jax.jit(ensemble.fit_normalizer)
_apply = jax.jit(lambda n, x: n(x))
FLOATS = hnp.arrays(np.float32, (ROWS, DIM), elements=st.floats(-1e3, 1e3, width=32))
MASKS = hnp.arrays(np.bool_, (ROWS,)).filter(lambda m: m.any())


def _reference(x, mask):
  """mean, σ (σ < 1e-12 -> 1) and the raw σ, in float64."""
  rows = x[mask].astype(np.float64)
  mean = rows.mean(0)
  raw = rows.std(0, ddof=1) if len(rows) > 1 else np.zeros(DIM)
  return mean, np.where(raw < 1e-12, 1.0, raw), raw


@SETTINGS
@given(x=FLOATS, mask=MASKS)
def test_normalizer_matches_numpy_float64(x, mask):
  norm = _fit(jnp.asarray(x), jnp.asarray(mask))
  mean, std, raw = _reference(x, mask)
  scale = np.abs(x[mask]).max() + 1.0
  np.testing.assert_allclose(np.asarray(norm.mean), mean, rtol=0, atol=1e-5 * scale)
  # float32 cannot resolve a smaller spread of values this large (a constant column of a value
  # float32 cannot represent gets σ ~ 1e-7, not 0; exact constants: the test below)
  spread = raw > 1e-2 * scale
  np.testing.assert_allclose(np.asarray(norm.std)[spread], std[spread], rtol=1e-3)
  z = np.asarray(_apply(norm, jnp.asarray(x)))
  np.testing.assert_allclose(z[:, spread], ((x - mean) / std)[:, spread], rtol=1e-3, atol=1e-3)


@SETTINGS
@given(x=FLOATS, mask=MASKS, other=FLOATS)
def test_normalizer_ignores_unmasked_rows(x, mask, other):
  """Rows outside the mask never change the statistics (bitwise)."""
  a = _fit(jnp.asarray(x), jnp.asarray(mask))
  b = _fit(jnp.asarray(np.where(mask[:, None], x, other)), jnp.asarray(mask))
  np.testing.assert_array_equal(np.asarray(a.mean), np.asarray(b.mean))
  np.testing.assert_array_equal(np.asarray(a.std), np.asarray(b.std))


@SETTINGS
@given(values=st.lists(st.integers(-1000, 1000), min_size=DIM, max_size=DIM), mask=MASKS)
def test_normalizer_constant_columns_get_unit_std(values, mask):
  """A constant input dimension has σ = 0 < 1e-12, replaced by 1 (mbrl-lib); its inputs map to 0."""
  x = np.tile(np.asarray(values, np.float32), (ROWS, 1))
  norm = _fit(jnp.asarray(x), jnp.asarray(mask))
  np.testing.assert_array_equal(np.asarray(norm.mean), x[0])
  np.testing.assert_array_equal(np.asarray(norm.std), np.ones(DIM))
  np.testing.assert_array_equal(np.asarray(_apply(norm, jnp.asarray(x))), np.zeros((ROWS, DIM)))


# ---- rollout-length schedule -----------------------------------------------------------------------------

_BASE = tiny_config("halfcheetah", "lamps")
EPOCHS = 400


def _exact(schedule, epoch):
  """int(truncated_linear(min_epoch, max_epoch, min_len, max_len, epoch + 1)) in exact arithmetic."""
  lo_e, hi_e, lo_l, hi_l = schedule
  x = epoch + 1
  if x <= lo_e:
    return lo_l
  return int(lo_l + min(Fraction(x - lo_e, hi_e - lo_e), 1) * (hi_l - lo_l))


def _mbrl_lib(schedule, epoch):
  """mbrl-lib's float ``truncated_linear``, as its MBPO loop calls it."""
  lo_e, hi_e, lo_l, hi_l = schedule
  x = epoch + 1
  if x <= lo_e:
    return lo_l
  return int(min((x - lo_e) / (hi_e - lo_e), 1.0) * (hi_l - lo_l) + lo_l)


SCHEDULES = st.tuples(st.integers(0, 200), st.integers(1, 300), st.integers(1, 30), st.integers(0, 40)).map(
    lambda t: (t[0], t[0] + t[1], t[2], t[2] + t[3]))


@SETTINGS
@given(schedule=SCHEDULES)
def test_rollout_schedule_host_and_traced_match_exact_reference(schedule):
  cfg = dataclasses.replace(_BASE, rollout_schedule=schedule)
  epochs = np.arange(EPOCHS)
  want = np.asarray([_exact(schedule, e) for e in epochs])
  assert [cfg.rollout_length(int(e)) for e in epochs] == want.tolist()
  np.testing.assert_array_equal(np.asarray(rollouts.rollout_length(cfg, jnp.asarray(epochs))), want)
  lo_e, hi_e, lo_l, hi_l = schedule
  assert np.all(np.diff(want) >= 0) and want.min() >= lo_l and want.max() <= hi_l
  assert np.all(want[epochs + 1 <= lo_e] == lo_l) and np.all(want[epochs + 1 >= hi_e] == hi_l)


def test_preset_schedules_equal_mbrl_lib_float_formula():
  """On every preset schedule (docs/algorithm.md §1.2) the exact integers equal mbrl-lib's float formula.

  (On some other schedules float rounding makes mbrl-lib's value one less, e.g. (0, 22, 1, 23) at
  epoch 14: 15 instead of the exact 16; lazyrl uses the exact value.)
  """
  from lazyrl.config import PRESETS  # pylint: disable=import-outside-toplevel
  schedules = {v["rollout_schedule"] for v in PRESETS.values()}
  assert (20, 100, 1, 25) in schedules and (20, 150, 1, 15) in schedules
  for s in schedules:
    cfg = dataclasses.replace(_BASE, rollout_schedule=s)
    assert [cfg.rollout_length(e) for e in range(EPOCHS)] == [_mbrl_lib(s, e) for e in range(EPOCHS)], s
  assert _mbrl_lib((0, 22, 1, 23), 14) == 15 and _exact((0, 22, 1, 23), 14) == 16
