"""One exploration dataset per seed (docs/exploration.md): stacking, init, loading and the run record.

Seed k of a run starts from the default dataset rolled out with seed k, as every seeded run of the
original code rolls its own expert data; ``--shared-exploration`` and a dataset file give every
seed the same one.
"""
from __future__ import annotations

import jax
import numpy as np
import pytest

from lazyrl.datasets import format as fmt
from lazyrl.datasets.format import KEYS, from_arrays, stack_seeds
from lazyrl.errors import ExplorationError, LazyRLError
from lazyrl.run import launch, rundir, runner

from engine_helpers import exploration_file, random_arrays, tiny_config


def data(env: str, seed: int, n: int = 60) -> fmt.Exploration:
  arrays = random_arrays(env, n, seed=seed)
  return from_arrays(arrays, {"env": env, "source": "test", "seed": seed, "checksum": fmt.checksum(arrays)})


def host_leaves(tree):
  return [np.asarray(jax.random.key_data(x)) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)
          else np.asarray(x) for x in jax.tree.leaves(tree)]


def test_stack_seeds_keeps_each_dataset_and_its_checksum():
  ds = [data("pointmaze", s) for s in (3, 4)]
  stacked = stack_seeds(ds)
  assert stacked.per_seed and not ds[0].per_seed
  assert len(stacked) == 60 and stacked.observations.shape[0] == 2
  for i, d in enumerate(ds):
    for k in KEYS:
      np.testing.assert_array_equal(getattr(stacked, k)[i], getattr(d, k))
  meta = stacked.metadata
  assert meta["per_seed"] and meta["seeds"] == [3, 4] and meta["env"] == "pointmaze"
  assert meta["checksums"] == [d.metadata["checksum"] for d in ds]
  assert meta["checksum"] not in meta["checksums"]  # one checksum over both
  one = stacked.seeds_slice(1, 2)
  assert one.observations.shape == (1, 60, ds[1].observations.shape[1])
  np.testing.assert_array_equal(one.actions[0], ds[1].actions)
  assert ds[0].seeds_slice(1, 2) is ds[0]  # a shared dataset is every seed's
  with pytest.raises(ExplorationError, match="same shapes"):
    stack_seeds([data("pointmaze", 0), data("pointmaze", 1, n=50)])


def test_per_seed_init_is_each_seeds_init_on_its_own_dataset():
  config = tiny_config("pointmaze", initial_exploration_steps=0)  # ν rows alone in the buffers
  ds = [data("pointmaze", s) for s in range(2)]
  keys = runner.seed_keys(range(2))
  both = runner.init_seeds(config, keys, stack_seeds(ds))
  for i in range(2):
    alone = runner.init_seeds(config, keys[i:i + 1], ds[i])
    for a, b in zip(host_leaves(jax.tree.map(lambda x: x[i], both)), host_leaves(jax.tree.map(lambda x: x[0], alone))):
      np.testing.assert_array_equal(a, b)
  # the datasets differ, so do the seeds' model data D
  rows = [np.asarray(x) for x in jax.tree.leaves(both.model_data)]
  assert any(not np.array_equal(r[0], r[1]) for r in rows if r.ndim > 1)


def test_init_of_one_seed_refuses_stacked_datasets():
  """``lazyrl.init`` makes one seed's state: a stacked dataset is a one-line error naming the ways
  to map over the seeds, not a shape mismatch deep inside."""
  import lazyrl  # pylint: disable=import-outside-toplevel
  config = tiny_config("pointmaze")
  with pytest.raises(ExplorationError, match=r"one dataset per seed \(2 seeds\).*init_seeds"):
    lazyrl.init(config, jax.random.key(0), stack_seeds([data("pointmaze", s) for s in range(2)]))


def fake_loader(calls):
  def load(name, env=None, seed=0, mjx_solver="brax", backend="mjx"):
    calls.append((str(name).rsplit("/", 1)[-1], seed, mjx_solver) + (() if backend == "mjx" else (backend,)))
    return data(env, seed)
  return load


def test_load_dataset_gives_each_seed_its_own_default(monkeypatch, tmp_path):
  calls = []
  monkeypatch.setattr(launch, "load_exploration", fake_loader(calls))
  plan, ex = launch.load_dataset(launch.new_runs("hopper", ["lamps", "mbpo-sysid"], [2, 3], {"mjx_solver": "fast"},
                                                 out=str(tmp_path / "a")))
  assert calls == [("hopper", 2, "fast"), ("hopper", 3, "fast")]  # in the run's physics
  assert ex.per_seed and ex.metadata["seeds"] == [2, 3]
  calls.clear()
  plan, ex = launch.load_dataset(launch.new_runs("hopper", ["lamps"], [2, 3], out=str(tmp_path / "b"),
                                                 shared_exploration=True), "hopper:2000")
  assert calls == [("hopper:2000", 0, "brax")] and not ex.per_seed
  calls.clear()
  path = exploration_file(tmp_path, "hopper")
  plan, ex = launch.load_dataset(launch.new_runs("hopper", ["lamps"], [2, 3], out=str(tmp_path / "c")), path)
  assert calls == [("hopper.npz", 0, "brax")] and not ex.per_seed  # a file is every seed's
  assert launch.load_dataset(launch.new_runs("hopper", ["mbpo"], [0], out=str(tmp_path / "d")))[1] is None
  assert calls == [("hopper.npz", 0, "brax")]
  calls.clear()  # another backend: its own physics too
  launch.load_dataset(launch.new_runs("pusher", ["lamps"], [0, 1], {"backend": "generalized"}, out=str(tmp_path / "e")))
  assert calls == [("pusher", 0, "brax", "generalized"), ("pusher", 1, "brax", "generalized")]


def test_the_run_records_and_resumes_its_choice(tmp_path):
  config = tiny_config("pointmaze")
  stacked = stack_seeds([data("pointmaze", s) for s in range(2)])
  for name, ex, shared in (("per_seed", stacked, False), ("shared", data("pointmaze", 0), True)):
    record = rundir.run_record(config, [0, 1], ex)
    assert record["exploration"]["per_seed"] is not shared
    assert ("checksums" in record["exploration"]) is not shared
    out = str(tmp_path / name)
    rundir.prepare_dir(out, record, overwrite=False)
    assert launch.resume_runs(out).shared_exploration is shared
  with pytest.raises(LazyRLError, match="2 datasets for 3 seeds"):
    runner.Run.new(config, [0, 1, 2], stacked, str(tmp_path / "three"))


def _row_by_row_returns(rewards, ends, breaks):
  """The reference: episode returns summed one row at a time, ``(complete, partial)``."""
  complete, partial, acc = [], [], 0.0
  for i, r in enumerate(rewards):
    acc += float(r)
    if ends[i]:
      complete.append(acc)
      acc = 0.0
    elif breaks[i] or i == len(rewards) - 1:
      partial.append(acc)
      acc = 0.0
  return complete, partial


def test_episode_returns_against_a_row_by_row_sum():
  rng = np.random.default_rng(0)
  for n in (1, 2, 7, 300):
    for p in (0.0, 0.03, 0.5, 1.0):
      rewards, ends, breaks = rng.normal(size=n), rng.random(n) < p, rng.random(n) < p / 2
      complete, partial = fmt.episode_returns(rewards, ends, breaks)
      want_complete, want_partial = _row_by_row_returns(rewards, ends, breaks)
      np.testing.assert_allclose(complete, want_complete, rtol=1e-12, atol=1e-12)
      np.testing.assert_allclose(partial, want_partial, rtol=1e-12, atol=1e-12)
      assert len(complete) == int(ends.sum())
  assert [a.size for a in fmt.episode_returns([], [])] == [0, 0]


def _episodic(seed, n=1600, terminal_rows=(), timeout_rows=()):
  arrays = random_arrays("pointmaze", n, seed=seed)
  arrays["terminals"][list(terminal_rows)] = True
  arrays["timeouts"][list(timeout_rows)] = True
  return from_arrays(arrays, {"env": "pointmaze", "source": "test", "seed": seed, "checksum": fmt.checksum(arrays)})


def test_the_run_records_the_exploration_baseline_of_each_seeds_nu():
  config = tiny_config("pointmaze", expert_size=1500)
  rows, length = config.nu_size, 800  # pointmaze's time limit
  assert rows == 1500
  ds = [_episodic(0, terminal_rows=range(6, 1600, 7)),
        # a time limit (800 rows), two stream breaks (201 and 100 rows), a termination, and a
        # time limit beyond ν's rows
        _episodic(1, terminal_rows=[1200], timeout_rows=[799, 1000, 1100, 1549]),
        _episodic(2, timeout_rows=[99])]  # only a break

  def want(d):  # row by row: a timeout ends an episode only at the time limit
    complete, acc, n = [], 0.0, 0
    for r, term, tout in zip(np.asarray(d.rewards)[:rows], np.asarray(d.terminals), np.asarray(d.timeouts)):
      acc, n = acc + float(r), n + 1
      if term or (tout and n == length):
        complete.append(acc)
      if term or tout:
        acc, n = 0.0, 0
    return float(np.mean(complete)) if complete else None

  record = rundir.run_record(config, [0, 1, 2], stack_seeds(ds))
  got = record["exploration"]["mean_episode_return"]
  assert got[2] is None and want(ds[2]) is None
  np.testing.assert_allclose(got[:2], [want(ds[0]), want(ds[1])], rtol=1e-12)
  assert rundir.exploration_baseline(record) == pytest.approx(np.mean(got[:2]), rel=1e-12)
  shared = rundir.run_record(config, [0, 1, 2], ds[1])
  assert shared["exploration"]["mean_episode_return"] == [got[1]] * 3
  assert rundir.exploration_baseline(rundir.run_record(config, [0, 1], stack_seeds([ds[2], ds[2]]))) is None
  mbpo = rundir.run_record(tiny_config("pointmaze", "mbpo"), [0], None)
  assert "mean_episode_return" not in mbpo["exploration"] and rundir.exploration_baseline(mbpo) is None
