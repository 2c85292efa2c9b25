"""Exploration data from other tools (``lazyrl.datasets.offline``): D4RL-style HDF5 files and Minari
dataset directories, each written here, small: round trips, derived next observations, Minari's
real on-disk layout (by Minari's own writer and by hand), one-line errors for bad data, and
``scripts/train.py --exploration FILE.hdf5``.
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

h5py = pytest.importorskip("h5py", reason="the datasets extra (pip install 'lazyrl[datasets]')")

import lazyrl  # noqa: E402
from engine_helpers import TINY, run_main, set_args  # noqa: E402
from lazyrl.datasets import by_name, offline  # noqa: E402
from lazyrl.datasets import format as fmt  # noqa: E402
from lazyrl.datasets.format import KEYS  # noqa: E402
from lazyrl.errors import ExplorationError, LazyRLError  # noqa: E402

ENV = "pointmaze"  # 4-D observations, 2-D actions
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _arrays(n=30, obs=4, act=2, seed=0):
  rng = np.random.default_rng(seed)
  o = rng.normal(size=(n + 1, obs)).astype(np.float32)
  a = dict(observations=o[:-1].copy(), next_observations=o[1:].copy(), actions=rng.uniform(-1, 1, (n, act)).astype(np.float32),
           rewards=rng.normal(size=n).astype(np.float32), terminals=np.zeros(n, bool), timeouts=np.zeros(n, bool))
  a["timeouts"][-1] = True
  return a


def _write_d4rl(path, arrays, keys=None, **attrs):
  """A D4RL-style file as other tools write it: root datasets, float flags, an infos group."""
  with h5py.File(path, "w") as f:
    for k in keys or arrays:
      v = arrays[k]
      f.create_dataset(k, data=v.astype(np.float64) if v.dtype == bool else v)
    f.create_dataset("infos/qpos", data=np.zeros((len(arrays["rewards"]), 3)))
    f.attrs.update(attrs)


def _write_minari_by_hand(root, episodes, dataset_id="test/hand-v0", total_steps=None, data_format="hdf5"):
  """Minari's layout (``minari/dataset/_storages/hdf5_storage.py``): ``data/metadata.json`` and
  ``data/main_data.hdf5`` with ``episode_<id>`` groups (observations T+1 rows)."""
  data = os.path.join(root, "data")
  os.makedirs(data)
  steps = sum(len(e["rewards"]) for e in episodes)
  meta = {"total_episodes": len(episodes), "total_steps": steps if total_steps is None else total_steps,
          "data_format": data_format, "dataset_id": dataset_id, "minari_version": "0.5.4",
          "env_spec": json.dumps({"id": "PointMaze_Large-v3"})}
  with open(os.path.join(data, "metadata.json"), "w") as f:
    json.dump(meta, f)
  with h5py.File(os.path.join(data, "main_data.hdf5"), "w") as f:
    for i, ep in enumerate(episodes):
      g = f.create_group(f"episode_{i}")
      g.attrs["id"], g.attrs["total_steps"] = i, len(ep["rewards"])
      for k, v in ep.items():
        if isinstance(v, dict):
          for kk, vv in v.items():
            g.create_dataset(f"{k}/{kk}", data=vv)
        else:
          g.create_dataset(k, data=v)
  return root


def _episode(t, obs=4, act=2, seed=0, terminated=False, truncated=True):
  rng = np.random.default_rng(seed)
  term, trunc = np.zeros(t, bool), np.zeros(t, bool)
  term[-1], trunc[-1] = terminated, truncated
  return dict(observations=rng.normal(size=(t + 1, obs)).astype(np.float32),
              actions=rng.uniform(-1, 1, (t, act)).astype(np.float32), rewards=rng.normal(size=t),
              terminations=term, truncations=trunc)


# ---- HDF5 ----------------------------------------------------------------------------------------


def test_hdf5_round_trip_is_checked_like_npz(tmp_path):
  arrays = _arrays()
  path = tmp_path / "nu.hdf5"
  sha = lazyrl.save_exploration(path, arrays, {"env": ENV, "source": "test", "seed": 3})
  assert offline.is_hdf5_file(path)
  got, meta = fmt.read_exploration_file(path, ENV)
  for k in KEYS:
    np.testing.assert_array_equal(got[k], arrays[k])
  assert meta["checksum"] == sha and meta["count"] == 30 and meta["seed"] == 3
  npz = tmp_path / "nu.npz"
  assert lazyrl.save_exploration(npz, arrays, {"env": ENV, "source": "test", "seed": 3}) == sha
  ex = lazyrl.load_exploration(str(path))  # lazyrl's metadata names the env
  assert len(ex) == 30 and ex.env == ENV and ex.metadata["checksum"] == sha
  with pytest.raises(ExplorationError, match="made for env 'pointmaze', not 'hopper'"):
    lazyrl.load_exploration(str(path), env="hopper")
  with h5py.File(path, "a") as f:  # an edit is caught by the checksum
    f["rewards"][0] += 1.0
  with pytest.raises(ExplorationError, match="checksum mismatch"):
    lazyrl.load_exploration(str(path))
  (tmp_path / "cut.h5").write_bytes(npz.read_bytes()[:100])
  with pytest.raises(ExplorationError, match="not an HDF5 file"):
    lazyrl.load_exploration(str(tmp_path / "cut.h5"), env=ENV)
  lazyrl.save_exploration(tmp_path / "ok.h5", arrays, {"env": ENV})
  (tmp_path / "trunc.h5").write_bytes((tmp_path / "ok.h5").read_bytes()[:3000])
  with pytest.raises(ExplorationError, match="unreadable or truncated HDF5 file"):
    lazyrl.load_exploration(str(tmp_path / "trunc.h5"), env=ENV)


def test_d4rl_file_with_next_observations(tmp_path):
  arrays = _arrays()
  path = tmp_path / "d4rl.hdf5"
  _write_d4rl(path, arrays)
  with pytest.raises(ExplorationError, match="names no lazyrl env") as e:
    lazyrl.load_exploration(str(path))
  assert "valid choices: ant" in str(e.value)
  ex = lazyrl.load_exploration(str(path), env=ENV)
  for k in KEYS:
    np.testing.assert_array_equal(np.asarray(getattr(ex, k)), arrays[k])
  assert ex.env == ENV and ex.metadata["source"] == "d4rl-hdf5:d4rl.hdf5"
  assert ex.metadata["checksum"] == fmt.checksum(arrays) and "rows_dropped" not in ex.metadata


def test_d4rl_file_without_next_observations(tmp_path):
  n = 12
  obs = np.arange(n * 4, dtype=np.float32).reshape(n, 4)
  arrays = dict(observations=obs, actions=np.zeros((n, 2), np.float32), rewards=np.arange(n, dtype=np.float32),
                terminals=np.zeros(n, bool), timeouts=np.zeros(n, bool))
  arrays["terminals"][3] = True  # episode 0..3 terminates
  arrays["timeouts"][7] = True   # episode 4..7 is cut by the time limit; 8..11 runs to the file's end
  path = tmp_path / "d4rl.hdf5"
  _write_d4rl(path, arrays)
  ex = lazyrl.load_exploration(str(path), env=ENV)
  kept = [0, 1, 2, 4, 5, 6, 8, 9, 10]
  np.testing.assert_array_equal(np.asarray(ex.observations), obs[kept])
  np.testing.assert_array_equal(np.asarray(ex.next_observations), obs[[k + 1 for k in kept]])
  np.testing.assert_array_equal(np.asarray(ex.rewards), np.asarray(kept, np.float32))
  assert not np.asarray(ex.terminals).any()
  np.testing.assert_array_equal(np.flatnonzero(np.asarray(ex.timeouts)), [2, 5, 8])  # stream breaks
  assert ex.metadata["rows_dropped"] == 3 and ex.metadata["count"] == 9
  # rewards stored as (N, 1) are read as (N,)
  arrays2 = dict(arrays, rewards=arrays["rewards"][:, None])
  _write_d4rl(tmp_path / "col.hdf5", arrays2)
  np.testing.assert_array_equal(np.asarray(lazyrl.load_exploration(str(tmp_path / "col.hdf5"), env=ENV).rewards),
                                np.asarray(kept, np.float32))


@pytest.mark.parametrize("damage,needle", [
    (lambda a: a.pop("timeouts"), "HDF5 file lacks timeouts; a D4RL-style file holds observations, actions"),
    (lambda a: a.pop("actions"), "HDF5 file lacks actions"),
    (lambda a: a.update(observations=a["observations"][:, :3], next_observations=a["next_observations"][:, :3]),
     "observations are 3-D but env 'pointmaze' has 4-D observations"),
    (lambda a: a.update(actions=a["actions"][:, :1]), "actions are 1-D but env 'pointmaze' has 2-D actions"),
    (lambda a: a.update(actions=a["actions"][:-2]), "'actions' has shape (28, 2), expected (30, D)"),
    (lambda a: a["rewards"].__setitem__(4, np.nan), "'rewards' holds non-finite values"),
    (lambda a: a["next_observations"].__setitem__((2, 1), np.inf), "'next_observations' holds non-finite values"),
    (lambda a: a.update(timeouts=np.where(np.arange(30) == 5, np.nan, 0.0)), "'timeouts' holds non-finite values"),
    (lambda a: a.update(rewards=np.array([b"x"] * 30)), "'rewards' is not a numeric array"),
])
def test_d4rl_file_with_bad_arrays(damage, needle, tmp_path):
  arrays = _arrays()
  damage(arrays)
  path = tmp_path / "bad.hdf5"
  with h5py.File(path, "w") as f:
    for k, v in arrays.items():
      f.create_dataset(k, data=v)
  with pytest.raises(ExplorationError) as e:
    lazyrl.load_exploration(str(path), env=ENV)
  assert needle in str(e.value) and len(str(e.value).splitlines()) == 1, str(e.value)


def test_d4rl_file_whose_rows_all_end_episodes(tmp_path):
  arrays = _arrays(n=4)
  del arrays["next_observations"]
  arrays["terminals"][:] = True
  _write_d4rl(tmp_path / "ends.hdf5", arrays)
  with pytest.raises(ExplorationError, match="no transition left"):
    lazyrl.load_exploration(str(tmp_path / "ends.hdf5"), env=ENV)


# ---- Minari --------------------------------------------------------------------------------------


def _expected_rows(episodes):
  rows = {k: [] for k in KEYS}
  for ep in episodes:
    rows["observations"].append(ep["observations"][:-1])
    rows["next_observations"].append(ep["observations"][1:])
    rows["actions"].append(ep["actions"])
    rows["rewards"].append(ep["rewards"].astype(np.float32))
    rows["terminals"].append(ep["terminations"])
    brk = ep["truncations"] & ~ep["terminations"]
    brk[-1] |= not ep["terminations"][-1]
    rows["timeouts"].append(brk)
  return {k: np.concatenate(v) for k, v in rows.items()}


def test_minari_directory_by_hand(tmp_path):
  episodes = [_episode(5, seed=0, terminated=True, truncated=False), _episode(7, seed=1),
              _episode(3, seed=2, terminated=False, truncated=False)] + \
             [_episode(2, seed=3 + i) for i in range(9)]  # episode_10 and episode_11: id order, not names
  root = _write_minari_by_hand(str(tmp_path / "hand-v0"), episodes)
  want = _expected_rows(episodes)
  for p in (root, os.path.join(root, "data")):  # the dataset folder or its data/ folder
    ex = lazyrl.load_exploration(p, env=ENV)
    for k in KEYS:
      np.testing.assert_array_equal(np.asarray(getattr(ex, k)), want[k], err_msg=k)
  assert ex.metadata["source"] == "minari:test/hand-v0" and ex.metadata["minari_env_id"] == "PointMaze_Large-v3"
  assert ex.metadata["count"] == 5 + 7 + 3 + 18 and ex.metadata["episodes"] == 12
  with pytest.raises(ExplorationError, match="a Minari dataset names no lazyrl env"):
    lazyrl.load_exploration(root)


def test_minari_goal_observations_use_their_observation_entry(tmp_path):
  ep = _episode(6)
  ep["observations"] = {"observation": ep["observations"], "desired_goal": np.zeros((7, 2)),
                        "achieved_goal": np.zeros((7, 2))}
  root = _write_minari_by_hand(str(tmp_path / "goal-v0"), [ep])
  ex = lazyrl.load_exploration(root, env=ENV)
  np.testing.assert_array_equal(np.asarray(ex.next_observations), ep["observations"]["observation"][1:])
  ep2 = _episode(6)
  ep2["observations"] = {"pos": ep2["observations"]}
  with pytest.raises(ExplorationError, match=r"observations are a dict of \['pos'\]"):
    lazyrl.load_exploration(_write_minari_by_hand(str(tmp_path / "other-v0"), [ep2]), env=ENV)


@pytest.mark.parametrize("make,needle", [
    (lambda e: e[0].update(observations=e[0]["observations"][:-1]),
     "episode_0 has 5 observations for 5 steps (Minari stores T+1"),
    (lambda e: [x.update(actions=x["actions"][:, :1]) for x in e], "actions are 1-D but env 'pointmaze' has 2-D actions"),
    (lambda e: e[1].update(observations=e[1]["observations"][:, :3]),
     "episode_1: observations have shape (5, 3) but episode_0's have (6, 4)"),
    (lambda e: e[1].update(actions=e[1]["actions"][:, None]), "episode_1: actions have shape (4, 1, 2) but episode_0's"),
    (lambda e: e[0]["rewards"].__setitem__(2, np.inf), "'rewards' holds non-finite values"),
    (lambda e: e[0].pop("truncations"), "episode_0 lacks truncations"),
])
def test_minari_directory_with_bad_data(make, needle, tmp_path):
  episodes = [_episode(5, seed=0), _episode(4, seed=1)]
  make(episodes)
  root = _write_minari_by_hand(str(tmp_path / "bad-v0"), episodes)
  with pytest.raises(ExplorationError) as e:
    lazyrl.load_exploration(root, env=ENV)
  assert needle in str(e.value) and len(str(e.value).splitlines()) == 1, str(e.value)


def test_minari_metadata_problems(tmp_path):
  root = _write_minari_by_hand(str(tmp_path / "count-v0"), [_episode(5)], total_steps=9)
  with pytest.raises(ExplorationError, match="metadata.json says 9 steps but the episodes hold 5"):
    lazyrl.load_exploration(root, env=ENV)
  (tmp_path / "empty").mkdir()
  with pytest.raises(ExplorationError, match="is a directory but not a Minari dataset"):
    lazyrl.load_exploration(str(tmp_path / "empty"), env=ENV)
  os.remove(os.path.join(root, "data", "main_data.hdf5"))
  with pytest.raises(ExplorationError, match="without its data file main_data.hdf5"):
    lazyrl.load_exploration(root, env=ENV)


def test_minari_id_in_the_local_folder_and_never_downloaded(tmp_path, monkeypatch):
  monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
  episodes = [_episode(5), _episode(4, seed=1)]
  _write_minari_by_hand(str(tmp_path / "test" / "local-v0"), episodes)
  ex = by_name.load_exploration("minari:test/local-v0", env=ENV)
  np.testing.assert_array_equal(np.asarray(ex.actions), _expected_rows(episodes)["actions"])
  with pytest.raises(ExplorationError, match="'test/absent-v0' is not on disk at .*; lazyrl never downloads"):
    by_name.load_exploration("minari:test/absent-v0", env=ENV)


def test_minari_written_by_minari(tmp_path, monkeypatch):
  """A dataset written by Minari's own writer, read by lazyrl's reader and by Minari's classes."""
  minari = pytest.importorskip("minari")
  gym = pytest.importorskip("gymnasium")
  from minari.data_collector import EpisodeBuffer  # pylint: disable=import-outside-toplevel
  monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
  episodes = [_episode(5, seed=0, terminated=True, truncated=False), _episode(7, seed=1)]
  buffers = [EpisodeBuffer(observations=e["observations"], actions=e["actions"], rewards=e["rewards"],
                           terminations=e["terminations"], truncations=e["truncations"], infos={})
             for e in episodes]
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    minari.create_dataset_from_buffers(
        "test/written-v0", buffers, observation_space=gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
        action_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32), data_format="hdf5", algorithm_name="random",
        author="lazyrl tests", author_email="-", code_permalink="-", description="test data")
  path = tmp_path / "test" / "written-v0"
  assert (path / "data" / "metadata.json").is_file() and (path / "data" / "main_data.hdf5").is_file()
  ex = lazyrl.load_exploration("minari:test/written-v0", env=ENV)
  want = _expected_rows(episodes)
  for k in KEYS:
    np.testing.assert_array_equal(np.asarray(getattr(ex, k)), want[k], err_msg=k)
  ours, _ = offline.read_minari(str(path))
  theirs, _ = offline.read_minari(str(path), use_minari=True)  # the path arrow/parquet datasets take
  for k in KEYS:
    np.testing.assert_array_equal(ours[k], theirs[k], err_msg=k)


# ---- without the extra ---------------------------------------------------------------------------


def test_without_h5py_one_line_names_the_extra(tmp_path):
  arrays = _arrays()
  lazyrl.save_exploration(tmp_path / "d.hdf5", arrays, {"env": ENV})
  np.savez(tmp_path / "arrays.npz", **arrays)
  _write_minari_by_hand(str(tmp_path / "m-v0"), [_episode(4)])
  code = (
      "import sys; sys.modules['h5py'] = None\n"
      "import numpy as np, lazyrl\n"
      "from lazyrl.errors import LazyRLError\n"
      "d = sys.argv[1]\n"
      "arrays = dict(np.load(d + '/arrays.npz'))\n"
      "for f in (lambda: lazyrl.load_exploration(d + '/d.hdf5', env='pointmaze'),\n"
      "          lambda: lazyrl.load_exploration(d + '/m-v0', env='pointmaze'),\n"
      "          lambda: lazyrl.save_exploration(d + '/new.h5', arrays, {'env': 'pointmaze'})):\n"
      "  try:\n"
      "    f()\n"
      "  except LazyRLError as e:\n"
      "    print(e)\n")
  out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, JAX_PLATFORMS="cpu"))
  lines = out.stdout.strip().splitlines()
  assert len(lines) == 3, out
  assert all("needs h5py, which is not installed: pip install 'lazyrl[datasets]'" in line for line in lines), lines
  assert not (tmp_path / "new.h5").exists()


# ---- scripts/train.py --exploration FILE.hdf5 ----------------------------------------------------


def _train_script():
  spec = importlib.util.spec_from_file_location("train_script_offline", os.path.join(ROOT, "scripts", "train.py"))
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


def test_make_exploration_checks_foreign_data(tmp_path, capsys):
  spec = importlib.util.spec_from_file_location("make_exploration_offline",
                                                os.path.join(ROOT, "scripts", "make_exploration.py"))
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  _write_d4rl(tmp_path / "d.hdf5", _arrays())
  root = _write_minari_by_hand(str(tmp_path / "m-v0"), [_episode(5), _episode(3, seed=1)])
  assert mod.main(["--env", ENV, "--check", str(tmp_path / "d.hdf5")]) == 0
  got = json.loads(capsys.readouterr().out.strip())
  assert got["env"] == ENV and got["count"] == 30 and got["source"] == "d4rl-hdf5:d.hdf5"
  assert mod.main(["--env", ENV, "--check", root]) == 0
  assert json.loads(capsys.readouterr().out.strip())["source"] == "minari:test/hand-v0"
  code, err = run_main(mod.main, ["--env", "hopper", "--check", root], capsys)
  assert code == 2 and len(err) == 1 and "observations are 4-D but env 'hopper' has 11-D" in err[0], err


@pytest.mark.parametrize("damage,needle", [
    (lambda a: a.update(observations=a["observations"][:, :3], next_observations=a["next_observations"][:, :3]),
     "observations are 3-D but env 'pointmaze' has 4-D observations"),
    (lambda a: a.pop("terminals"), "HDF5 file lacks terminals"),
    (lambda a: a["actions"].__setitem__((1, 1), np.nan), "'actions' holds non-finite values"),
])
def test_train_py_with_a_bad_hdf5_file(damage, needle, tmp_path, capsys):
  arrays = _arrays(n=60)
  damage(arrays)
  path = tmp_path / "bad.hdf5"
  _write_d4rl(path, arrays)
  code, err = run_main(_train_script().main, ["--env", ENV, "--exploration", str(path), "--epochs", "1",
                                              "--out", str(tmp_path / "run"), "--no-progress"] + set_args(TINY), capsys)
  assert code == 2 and len(err) == 1 and needle in err[0] and err[0].startswith("train.py: error: "), err


def test_train_py_with_too_few_rows(tmp_path, capsys):
  arrays = _arrays(n=20)  # the tiny config needs expert_size=40 rows of ν
  _write_d4rl(tmp_path / "small.hdf5", arrays)
  code, err = run_main(_train_script().main, ["--env", ENV, "--exploration", str(tmp_path / "small.hdf5"),
                                              "--epochs", "1", "--out", str(tmp_path / "run"), "--no-progress",
                                              "--compile-cache", "off"] + set_args(TINY), capsys)
  assert code == 2 and "has 20 transitions but the config needs" in err[-1], err
  assert not any("Traceback" in line for line in err)


def test_train_py_trains_on_a_d4rl_hdf5_file(tmp_path, capsys):
  arrays = _arrays(n=80)
  del arrays["next_observations"]
  arrays["timeouts"][[19, 39, 59]] = True  # four episodes: 76 rows left
  path = tmp_path / "maze.hdf5"
  _write_d4rl(path, arrays)
  out = tmp_path / "run"
  code, err = run_main(_train_script().main, ["--env", ENV, "--seeds", "1", "--exploration", str(path), "--epochs", "1",
                                              "--out", str(out), "--no-progress"] + set_args(TINY), capsys)
  assert code == 0, err
  record = json.loads((out / "config.json").read_text())
  assert record["exploration"]["source"] == "d4rl-hdf5:maze.hdf5" and record["exploration"]["count"] == 76
  from lazyrl.run import metrics_log  # pylint: disable=import-outside-toplevel
  rows = metrics_log.read_csv(str(out / "metrics.csv"))
  assert [r["epoch"] for r in rows] == [0] and np.isfinite(rows[0]["eval_return"])


def test_train_py_trains_on_a_minari_directory(tmp_path, capsys):
  episodes = [_episode(20, seed=i) for i in range(4)]
  root = _write_minari_by_hand(str(tmp_path / "hand-v0"), episodes)
  out = tmp_path / "run"
  code, err = run_main(_train_script().main, ["--env", ENV, "--seeds", "1", "--exploration", root + "/",
                                              "--epochs", "1", "--out", str(out), "--no-progress"]
                       + set_args(TINY), capsys)
  assert code == 0, err
  record = json.loads((out / "config.json").read_text())
  assert record["exploration"]["source"] == "minari:test/hand-v0" and record["exploration"]["count"] == 80
  from lazyrl.run import metrics_log  # pylint: disable=import-outside-toplevel
  rows = metrics_log.read_csv(str(out / "metrics.csv"))
  assert [r["epoch"] for r in rows] == [0] and np.isfinite(rows[0]["eval_return"])


def test_lazyrl_error_is_the_base(tmp_path):
  with pytest.raises(LazyRLError):
    lazyrl.load_exploration(str(tmp_path / "absent.hdf5"), env=ENV)
