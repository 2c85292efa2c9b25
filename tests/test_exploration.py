"""Exploration datasets from experts: collection counts and keys, metadata round trip, checksum and
env/layout checks, the cached default dataset, and loading into ``lazyrl.init`` for every env.

CPU only and tiny: one MJX env (hopper) is compiled twice (one 30-step stream; three 10-step
streams); everything else reuses those compiled rollouts.
"""
from __future__ import annotations

import json
import os
import zipfile

import jax
import numpy as np
import pytest

from lazyrl.datasets import by_name, experts
from lazyrl.datasets import format as exploration
from lazyrl.datasets.format import KEYS
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError

ENV = "hopper"
N = 30


@pytest.fixture(scope="module")
def expert():
  return experts.load_expert(ENV)


@pytest.fixture(scope="module")
def dataset(expert):
  """(arrays, metadata) of N transitions in one stream (the compile shared with the cache test)."""
  return experts.make_dataset(expert, N, seed=0)


@pytest.fixture(scope="module")
def streams(expert):
  return experts.collect(expert, N, seed=5, stream_length=10)


def test_collection_counts_and_keys(dataset):
  arrays, meta = dataset
  spec = registry.get_env_spec(ENV)
  assert set(arrays) == set(KEYS)
  assert arrays["observations"].shape == (N, spec.observation_size)
  assert arrays["next_observations"].shape == (N, spec.observation_size)
  assert arrays["actions"].shape == (N, spec.action_size)
  assert arrays["rewards"].shape == arrays["terminals"].shape == arrays["timeouts"].shape == (N,)
  assert arrays["terminals"].dtype == bool and arrays["timeouts"].dtype == bool
  assert arrays["observations"].dtype == np.float32
  assert np.all(np.abs(arrays["actions"]) <= 1.0)
  assert not np.any(arrays["terminals"] & arrays["timeouts"])
  assert arrays["timeouts"][-1] or arrays["terminals"][-1]  # stream end
  # consecutive rows chain unless an episode ended (then the env was reset)
  ends = arrays["terminals"] | arrays["timeouts"]
  for i in range(N - 1):
    if not ends[i]:
      np.testing.assert_array_equal(arrays["next_observations"][i], arrays["observations"][i + 1])
  assert meta["env"] == ENV and meta["samples"] == N and meta["seed"] == 0
  assert meta["streams"] == 1 and meta["stream_length"] == N
  assert meta["policy"].startswith("stochastic")


def test_collection_streams(streams, expert):
  arrays, stats = streams
  assert stats["streams"] == 3 and stats["stream_length"] == 10
  assert arrays["observations"].shape[0] == N
  # each stream's last row is a stream break (timeout) unless it terminated there
  for i in (9, 19, 29):
    assert arrays["timeouts"][i] or arrays["terminals"][i]
  # streams start from fresh resets: the first rows of the streams differ
  assert not np.allclose(arrays["observations"][0], arrays["observations"][10])
  # same seed, same data (the compiled rollout is reused)
  again, _ = experts.collect(expert, N, seed=5, stream_length=10)
  for k in KEYS:
    np.testing.assert_array_equal(arrays[k], again[k])
  other, _ = experts.collect(expert, N, seed=6, stream_length=10)
  assert not np.allclose(arrays["actions"], other["actions"])


def test_metadata_round_trip(dataset, tmp_path):
  arrays, meta = dataset
  path = tmp_path / "d.npz"
  sha = exploration.save_exploration(path, arrays, meta)
  got, m = exploration.read_exploration_file(path, ENV)
  for k in KEYS:
    np.testing.assert_array_equal(got[k], arrays[k])
  assert m["checksum"] == sha and m["count"] == N
  assert m["observation_layout"] == registry.get_env_spec(ENV).observation_layout
  for k in ("env", "seed", "expert_sha256", "expert_return", "dataset_mean_episode_return", "source",
            "samples", "backend"):
    assert m[k] == meta[k], k
  ex = by_name.load_exploration(str(path), env=ENV)
  assert len(ex) == N and ex.env == ENV and ex.metadata["checksum"] == sha
  assert isinstance(ex.observations, jax.Array)


def _rewrite(path, out, arrays=None, meta=None):
  with np.load(path) as z:
    a = {k: z[k] for k in KEYS}
    m = json.loads(str(z["metadata"]))
  a.update(arrays or {})
  m.update(meta or {})
  with open(out, "wb") as f:
    np.savez(f, metadata=np.asarray(json.dumps(m)), **a)


def test_checksum_failure_detection(dataset, tmp_path):
  arrays, meta = dataset
  path = tmp_path / "d.npz"
  exploration.save_exploration(path, arrays, meta)
  bad = tmp_path / "bad.npz"
  r = arrays["rewards"].copy()
  r[3] += 1.0
  _rewrite(path, bad, arrays={"rewards": r})
  with pytest.raises(ExplorationError, match="checksum mismatch"):
    by_name.load_exploration(str(bad))
  trunc = tmp_path / "trunc.npz"
  trunc.write_bytes(path.read_bytes()[: os.path.getsize(path) // 2])
  with pytest.raises(ExplorationError, match="unreadable or truncated"):
    by_name.load_exploration(str(trunc))
  with pytest.raises(ExplorationError, match="made for env 'hopper', not 'walker2d'"):
    by_name.load_exploration(str(path), env="walker2d")
  lay = tmp_path / "layout.npz"
  _rewrite(path, lay, meta={"observation_layout": "gym-hopper-v2"})
  with pytest.raises(ExplorationError, match="observation layout"):
    by_name.load_exploration(str(lay))
  assert zipfile.is_zipfile(path)  # the original is untouched


def test_cli_check(dataset, tmp_path, capsys):
  from test_experts import _run, _script  # pylint: disable=import-outside-toplevel
  cli = _script()
  arrays, meta = dataset
  path = tmp_path / "d.npz"
  exploration.save_exploration(path, arrays, meta)
  assert cli.main(["--env", ENV, "--check", str(path)]) == 0
  assert json.loads(capsys.readouterr().out.strip())["env"] == ENV
  code, err = _run(cli, capsys, "--env", "ant", "--check", str(path))
  assert code == 2 and "made for env 'hopper', not 'ant'" in err and len(err.splitlines()) == 1
  trunc = tmp_path / "t.npz"
  trunc.write_bytes(path.read_bytes()[:200])
  code, err = _run(cli, capsys, "--env", ENV, "--check", str(trunc))
  assert code == 2 and "truncated" in err and len(err.splitlines()) == 1


def test_cli_out_is_a_directory(tmp_path, capsys):
  from test_experts import _run, _script  # pylint: disable=import-outside-toplevel
  cli = _script()
  d = tmp_path / "adir"
  d.mkdir()
  code, err = _run(cli, capsys, "--env", ENV, "--expert", "shipped", "--out", str(d))
  assert code == 2 and "is a directory" in err


def test_default_dataset_cached(monkeypatch, tmp_path, expert, dataset):
  monkeypatch.setenv("LAZYRL_CACHE_DIR", str(tmp_path))
  path = by_name.default_dataset_path(ENV, N)
  assert path.startswith(str(tmp_path)) and os.path.exists(path)
  name = os.path.basename(path)
  assert expert.checksum[:16] in name and f"n{N}" in name and "seed0" in name
  mtime = os.path.getmtime(path)
  assert by_name.default_dataset_path(ENV, N) == path and os.path.getmtime(path) == mtime
  ex = by_name.load_exploration(f"{ENV}:{N}")
  assert len(ex) == N and ex.metadata["expert_sha256"] == expert.checksum
  # made with the same seed and rollout as the fixture: identical data
  np.testing.assert_array_equal(np.asarray(ex.actions), dataset[0]["actions"])
  # a corrupted cache file is detected on load, and the default path rebuilds it
  _rewrite(path, path, arrays={"rewards": np.zeros(N, np.float32) + 7})
  with pytest.raises(ExplorationError, match="checksum mismatch"):
    by_name.load_exploration(path)
  ex = by_name.load_exploration(f"{ENV}:{N}")
  np.testing.assert_array_equal(np.asarray(ex.rewards), dataset[0]["rewards"])
  with open(path, "r+b") as f:  # truncated
    f.truncate(os.path.getsize(path) // 3)
  assert len(by_name.load_exploration(f"{ENV}:{N}")) == N


# ---- loading into lazyrl.init for every env ------------------------------------------------------


def _synthetic(env: str, n: int, seed: int = 0):
  spec = registry.get_env_spec(env)
  rng = np.random.default_rng(seed)
  obs = rng.normal(size=(n + 1, spec.observation_size)).astype(np.float32)
  arrays = dict(observations=obs[:-1], next_observations=obs[1:],
                actions=rng.uniform(-1, 1, size=(n, spec.action_size)).astype(np.float32),
                rewards=rng.normal(size=n).astype(np.float32), terminals=np.zeros(n, bool),
                timeouts=np.zeros(n, bool))
  arrays["timeouts"][-1] = True
  return arrays


SLOW = bool(os.environ.get("LAZYRL_SLOW_TESTS"))


@pytest.mark.parametrize("env", experts.EXPERT_ENVS + ("pointmaze",))
def test_load_into_init(env, tmp_path):
  """A dataset of the env's shapes loads and goes into ``lazyrl.init``. ``init`` runs the engine's
  1000 initial MJX steps (about a minute of CPU per env, mostly compile), so by default only hopper
  runs; LAZYRL_SLOW_TESTS=1 runs every env."""
  import lazyrl  # pylint: disable=import-outside-toplevel
  if env != ENV and not SLOW:
    pytest.skip("set LAZYRL_SLOW_TESTS=1 to run lazyrl.init for every env (a minute of CPU each)")
  n = experts.default_samples(env) if env != "pointmaze" else 10000
  path = tmp_path / f"{env}.npz"
  exploration.save_exploration(path, _synthetic(env, n), {"env": env, "seed": 0, "source": "synthetic"})
  ex = by_name.load_exploration(str(path), env=env)
  config = lazyrl.make_config(env, algo="lamps")
  state = lazyrl.init(config, jax.random.key(0), ex)
  # the first rows of ν went into the model data D, the initial real steps into D and the real data
  m, steps = config.exploration_to_model_buffer, config.initial_exploration_steps
  assert int(state.model_data.size) == m + steps and int(state.real_data.size) == steps
  np.testing.assert_array_equal(np.asarray(state.model_data.data["obs"][steps:steps + m]), np.asarray(ex.observations[:m]))


@pytest.mark.skipif(not SLOW, reason="set LAZYRL_SLOW_TESTS=1 "
                    "(builds every default dataset: minutes of CPU)")
@pytest.mark.parametrize("env", experts.EXPERT_ENVS)
def test_default_dataset_into_init(env):
  import lazyrl  # pylint: disable=import-outside-toplevel
  ex = by_name.load_exploration(env)
  assert len(ex) == experts.default_samples(env)
  assert ex.metadata["env"] == env and ex.metadata["expert_sha256"] == experts.load_expert(env).checksum
  if hasattr(lazyrl, "init") and hasattr(lazyrl, "make_config"):
    assert lazyrl.init(lazyrl.make_config(env, algo="lamps"), jax.random.key(0), ex) is not None


def test_default_dataset_per_seed(monkeypatch, tmp_path, expert, dataset):
  """Seed s's default dataset is the expert rolled out with seed s (its own cached file); seed 0's
  is the shared default."""
  monkeypatch.setenv("LAZYRL_CACHE_DIR", str(tmp_path))
  p0, p1 = by_name.default_dataset_path(ENV, N, seed=0), by_name.default_dataset_path(ENV, N, seed=1)
  assert p0 != p1 and "seed1" in os.path.basename(p1)
  ex0, ex1 = (by_name.load_exploration(f"{ENV}:{N}", seed=s) for s in (0, 1))
  np.testing.assert_array_equal(np.asarray(ex0.actions), dataset[0]["actions"])
  assert ex1.metadata["seed"] == 1 and not np.array_equal(np.asarray(ex1.actions), np.asarray(ex0.actions))


def test_default_dataset_of_another_solver(monkeypatch, tmp_path, expert):
  """A run in the fast MJX solver, or on another backend, gets ν rolled out in that physics, in a
  cache file of its own."""
  monkeypatch.setenv("LAZYRL_CACHE_DIR", str(tmp_path))
  calls = []

  def fake(expert, samples, seed, mjx_solver, backend="mjx"):
    calls.append((samples, seed, mjx_solver) + (() if backend == "mjx" else (backend,)))
    arrays = {k: np.zeros((samples, 11) if k.endswith("observations") else (samples, 3) if k == "actions"
                          else (samples,), bool if k in ("terminals", "timeouts") else np.float32) for k in KEYS}
    return arrays, dict(env=ENV, observation_layout=registry.get_env_spec(ENV).observation_layout,
                        expert_sha256=expert.checksum, seed=seed, mjx_solver=mjx_solver, backend=backend)

  monkeypatch.setattr(experts, "make_dataset", fake)
  path = by_name.default_dataset_path(ENV, N, seed=2, mjx_solver="fast")
  assert calls == [(N, 2, "fast")] and os.path.basename(path).endswith("seed2-fast.npz")
  assert by_name.default_dataset_path(ENV, N, seed=2, mjx_solver="fast") == path and len(calls) == 1  # cached
  assert by_name.load_exploration(ENV + f":{N}", seed=2, mjx_solver="fast").metadata["mjx_solver"] == "fast"
  with pytest.raises(Exception, match="mjx_solver 'slow' is invalid"):
    by_name.default_dataset_path(ENV, N, mjx_solver="slow")
  other = by_name.default_dataset_path(ENV, N, seed=2, backend="generalized")
  assert calls[-1] == (N, 2, "brax", "generalized") and os.path.basename(other).endswith("seed2-generalized.npz")
  assert by_name.load_exploration(ENV + f":{N}", seed=2, backend="generalized").metadata["backend"] == "generalized"
  assert len(calls) == 2  # cached, and told apart from the MJX file
  with pytest.raises(Exception, match="backend 'warp' is not available"):
    by_name.default_dataset_path(ENV, N, backend="warp")
