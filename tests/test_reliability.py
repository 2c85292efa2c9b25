"""Reliability: SIGKILL and resume, determinism, numerical faults, damaged run files.

The runs are ``scripts/train.py`` on the tiny pointmaze config of ``engine_helpers`` (3 seeds,
3 epochs; pointmaze's is the cheapest epoch to compile; the subprocesses load it from the
persistent compilation cache).
The uninterrupted reference and the bad-input cases call the CLI's ``main(argv)`` in this process;
only the kills need subprocesses. "Bitwise" compares every ``metrics.csv`` cell except ``wall_s``
(wall-clock seconds) as text and every leaf of the final checkpointed state with ``==``.
"""
import errno
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import pytest

import lazyrl
from flax import struct

from lazyrl.run import checkpoint, runner
from lazyrl.engine import faults, numerics
from lazyrl.engine import replay
from lazyrl.engine import mbrl, model_fit, rollouts, sac
from lazyrl.util.jax_utils import all_finite

from engine_helpers import TINY, csv_cells, exploration_file, random_arrays, run_main, set_args, tiny_config

TRAIN = os.path.join(os.path.dirname(__file__), "..", "scripts", "train.py")
_spec = importlib.util.spec_from_file_location("train_script_rel", TRAIN)
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)

SEEDS = [0, 1, 2]
EPOCHS = 3


def cli(argv, capsys):
  """``train.py``'s main in this process: (exit code, stderr lines)."""
  return run_main(train_script.main, argv, capsys)


def snapshot(directory):
  """Every file under ``directory`` and its bytes."""
  out = {}
  for root, _, files in os.walk(directory):
    for name in files:
      p = os.path.join(root, name)
      with open(p, "rb") as f:
        out[os.path.relpath(p, directory)] = f.read()
  return out


def assert_same_states(a, b):
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  assert len(la) == len(lb)
  raw = lambda x: jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x
  for x, y in zip(la, lb):
    np.testing.assert_array_equal(np.asarray(raw(x)), np.asarray(raw(y)))


@pytest.fixture(scope="module")
def ex_file(tmp_path_factory):
  return exploration_file(tmp_path_factory.mktemp("data"), "pointmaze")


@pytest.fixture(scope="module")
def base_argv(ex_file):
  return (["--env", "pointmaze", "--seeds", str(len(SEEDS)), "--epochs", str(EPOCHS), "--exploration",
           ex_file, "--no-progress"] + set_args(TINY))


@pytest.fixture(scope="module")
def reference(base_argv, tmp_path_factory):
  """An uninterrupted 3-epoch run (in this process); tests copy it, never change it."""
  out = str(tmp_path_factory.mktemp("runs") / "reference")
  code = train_script.main(base_argv + ["--out", out])
  assert code == 0
  return out


def test_cli_config_is_the_tiny_engine_config(reference):
  assert runner.read_run(reference)["config_obj"] == tiny_config("pointmaze", "lamps")


def test_same_config_and_seeds_give_bitwise_identical_runs(reference, base_argv, tmp_path, ex_file):
  """Determinism on CPU: a second run from scratch equals the first, metrics and state."""
  out = str(tmp_path / "again")
  assert train_script.main(base_argv + ["--out", out]) == 0
  assert csv_cells(os.path.join(out, "metrics.csv")) == csv_cells(os.path.join(reference, "metrics.csv"))
  cfg, ex = tiny_config("pointmaze", "lamps"), lazyrl.load_exploration(ex_file)
  assert_same_states(runner.final_state(cfg, SEEDS, ex, out), runner.final_state(cfg, SEEDS, ex, reference))


# ---- SIGKILL and resume -------------------------------------------------------------------------

def _spawn(argv, log_path, **env_extra):
  env = dict(os.environ, **env_extra)
  cache = jax.config.jax_compilation_cache_dir
  if cache:  # the subprocesses load the programs this test process compiled
    env.update(JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="2")
  log = open(log_path, "w")
  return subprocess.Popen([sys.executable, TRAIN, *argv], stdout=log, stderr=subprocess.STDOUT, env=env)


def _kill_when(proc, cond, log_path, timeout=900.0):
  t0 = time.monotonic()
  while not cond():
    if proc.poll() is not None:
      raise AssertionError(f"train.py ended (exit {proc.returncode}) before the kill:\n"
                           + open(log_path).read()[-3000:])
    if time.monotonic() - t0 > timeout:
      proc.kill()
      raise AssertionError("timed out waiting for the kill point:\n" + open(log_path).read()[-3000:])
    time.sleep(0.002)
  proc.send_signal(signal.SIGKILL)
  proc.wait()
  assert proc.returncode == -signal.SIGKILL


def test_sigkill_mid_epoch_and_mid_checkpoint_then_resume_is_bitwise(reference, base_argv, ex_file, tmp_path):
  """SIGKILL inside epoch 1, resume, SIGKILL inside the write of checkpoint 2, resume to the end:
  metrics.csv and the final state equal the uninterrupted run's."""
  out = tmp_path / "run"
  ckpts = out / "checkpoints"
  resume = ["--resume", str(out), "--epochs", str(EPOCHS), "--no-progress"]

  # 1. Killed in epoch 1: curve.png is written after checkpoint 1 (epoch 0) and before epoch 1 starts.
  p = _spawn(base_argv + ["--out", str(out)], tmp_path / "p1.log")
  _kill_when(p, lambda: (out / "curve.png").exists(), tmp_path / "p1.log")
  assert sorted(os.listdir(ckpts)) == ["1"]
  assert {r["epoch"] for r in csv_cells(out / "metrics.csv")} == {"0"}  # epoch 1 never finished

  # 2. Resumed, then killed while checkpoint 2 is written: its files are on disk, not committed.
  csv_before = (out / "metrics.csv").read_bytes()
  p = _spawn(resume, tmp_path / "p2.log", **{checkpoint.PAUSE_ENV: "2:600"})
  _kill_when(p, lambda: "step 2 written, pausing" in (tmp_path / "p2.log").read_text(), tmp_path / "p2.log")
  partial = checkpoint.partial_checkpoints(str(ckpts))
  assert len(partial) == 1 and os.path.basename(partial[0]).startswith("2.")
  assert os.listdir(os.path.join(partial[0], "state"))  # the state was written
  assert sorted(n for n in os.listdir(ckpts) if n not in map(os.path.basename, partial)) == ["1"]
  assert (out / "metrics.csv").read_bytes() == csv_before  # written after a checkpoint commits

  # 3. Resumed to the end (in this process, whose programs are compiled): the partial checkpoint
  #    is ignored with a warning, never loaded.
  with pytest.warns(UserWarning, match="ignoring an incomplete checkpoint") as caught:
    assert train_script.main(resume) == 0
  assert any(os.path.basename(partial[0]) in str(w.message) for w in caught)
  assert checkpoint.partial_checkpoints(str(ckpts)) == []
  assert checkpoint.latest_epoch(str(ckpts)) == EPOCHS

  assert csv_cells(out / "metrics.csv") == csv_cells(os.path.join(reference, "metrics.csv"))
  cfg, ex = tiny_config("pointmaze", "lamps"), lazyrl.load_exploration(ex_file)
  assert_same_states(runner.final_state(cfg, SEEDS, ex, str(out)), runner.final_state(cfg, SEEDS, ex, reference))


# ---- damaged or foreign run files: one line, exit 2, nothing changed ------------------------------

def _copy(reference, tmp_path):
  out = str(tmp_path / "copy")
  shutil.copytree(reference, out)
  return out


def test_resume_refuses_checkpoints_of_another_config(reference, tmp_path, capsys):
  """The checkpoints of a run with another sac_lr in this run's directory (their meta says so)."""
  out = _copy(reference, tmp_path)
  meta_file = os.path.join(out, "checkpoints", str(EPOCHS), "meta", "metadata")
  meta = json.load(open(meta_file))
  meta["config"]["sac_lr"] = 1e-3
  with open(meta_file, "w") as f:
    json.dump(meta, f)
  before = snapshot(out)
  code, err = cli(["--resume", out, "--epochs", "4", "--no-progress"], capsys)
  assert code == 2 and "belongs to another run: its config differs (sac_lr)" in err[-1], err
  assert not any("Traceback" in line for line in err)
  assert snapshot(out) == before


def test_resume_refuses_a_checkpoint_of_another_version(reference, tmp_path, capsys):
  out = _copy(reference, tmp_path)
  meta_file = os.path.join(out, "checkpoints", str(EPOCHS), "meta", "metadata")
  meta = json.load(open(meta_file))
  meta["lazyrl_version"] = "0.0.1"
  with open(meta_file, "w") as f:
    json.dump(meta, f)
  before = snapshot(out)
  code, err = cli(["--resume", out, "--epochs", "4", "--no-progress"], capsys)
  assert code == 2 and "written by lazyrl '0.0.1'" in err[-1] and f"this is lazyrl {lazyrl.__version__}" in err[-1]
  assert snapshot(out) == before


def test_full_disk_while_checkpointing_changes_no_file(reference, tmp_path, capsys, monkeypatch):
  """ENOSPC in the middle of writing checkpoint 4 (simulated): exit 2, the run's files unchanged;
  the next resume ignores the half-written step and continues from checkpoint 3."""
  out = _copy(reference, tmp_path)
  before = snapshot(out)
  real_save = ocp.CheckpointManager.save

  def full_disk(self, step, *args, **kwargs):
    partial = os.path.join(str(self.directory), f"{step}.orbax-checkpoint-tmp-1")
    os.makedirs(os.path.join(partial, "state"))
    open(os.path.join(partial, "state", "half"), "wb").write(b"\0" * 10)
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

  monkeypatch.setattr(ocp.CheckpointManager, "save", full_disk)
  code, err = cli(["--resume", out, "--epochs", "4", "--no-progress"], capsys)
  assert code == 2 and "could not write checkpoint 4" in err[-1] and "No space left on device" in err[-1], err
  assert not any("Traceback" in line for line in err)
  after = snapshot(out)
  assert {k: v for k, v in after.items() if ".orbax-checkpoint-tmp" not in k} == before

  monkeypatch.setattr(ocp.CheckpointManager, "save", real_save)
  with pytest.warns(UserWarning, match="ignoring an incomplete checkpoint"):
    code, err = cli(["--resume", out, "--epochs", "4", "--no-progress"], capsys)
  assert code == 0, err
  assert checkpoint.latest_epoch(os.path.join(out, "checkpoints")) == 4
  rows = csv_cells(os.path.join(out, "metrics.csv"))
  assert rows[:len(SEEDS) * EPOCHS] == csv_cells(os.path.join(reference, "metrics.csv"))
  assert [r["epoch"] for r in rows[len(SEEDS) * EPOCHS:]] == ["3"] * len(SEEDS)


def test_out_dir_with_another_run_is_refused_unless_overwrite(reference, base_argv, tmp_path, capsys):
  out = _copy(reference, tmp_path)
  before = snapshot(out)
  code, err = cli(base_argv + ["--out", out], capsys)  # the same run: point to --resume
  assert code == 2 and "use --resume to continue it" in err[-1]
  code, err = cli(base_argv + ["--out", out, "--seed", "5"], capsys)
  assert code == 2 and "holds a different run" in err[-1] and "--overwrite" in err[-1]
  assert snapshot(out) == before
  code, err = cli(base_argv + ["--out", out, "--seed", "5", "--epochs", "1", "--overwrite"], capsys)
  assert code == 0, err
  assert runner.read_run(out)["seeds"] == [5, 6, 7]
  assert [r["seed"] for r in csv_cells(os.path.join(out, "metrics.csv"))] == ["5", "6", "7"]
  assert checkpoint.latest_epoch(os.path.join(out, "checkpoints")) == 1


# ---- numerical faults -----------------------------------------------------------------------------

def test_injected_nan_prediction_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
  """NaN model predictions in epoch 1 (config override): exit 3, one line naming the seed, epoch
  and quantity; checkpoint 1 is the state after epoch 0 (pointmaze: the cheapest program)."""
  pm = tmp_path / "pm.npz"
  lazyrl.save_exploration(pm, random_arrays("pointmaze"), {"env": "pointmaze", "source": "test"})
  inject = dict(inject_nonfinite_epoch=1, inject_nonfinite_quantity="model_predictions")
  out = str(tmp_path / "faulty")
  code, err = cli(["--env", "pointmaze", "--seed", "4", "--seeds", "3", "--epochs", "3", "--exploration", str(pm),
                   "--no-progress", "--out", out] + set_args(TINY | inject), capsys)
  assert code == 3, err
  assert not any("Traceback" in line for line in err)
  line = err[-1]
  # the NaN predictions spread (rollouts -> networks -> real actions -> model data) within the
  # epoch; the quantity found first is named first
  assert "seed 4 (also seeds 5, 6) at epoch 1: model_predictions (then also model_loss, model_params" in line, line
  assert "last good checkpoint is kept" in line
  assert {r["epoch"] for r in csv_cells(os.path.join(out, "metrics.csv"))} == {"0"}
  ckpts = os.path.join(out, "checkpoints")
  assert checkpoint.latest_epoch(ckpts) == 1
  cfg, ex = tiny_config("pointmaze", "lamps", **inject), lazyrl.load_exploration(str(pm))
  expected, m = runner.epoch_seeds(cfg, runner.init_seeds(cfg, runner.seed_keys([4, 5, 6]), ex))
  assert np.all(np.asarray(m["nonfinite"]) == 0) and np.all(np.asarray(expected.faults) == 0)
  assert_same_states(runner.final_state(cfg, [4, 5, 6], ex, out), expected)


def test_rollout_flags_nonfinite_predictions():
  """``branched_rollout(with_finite=True)``: ok iff every stored next observation and reward is finite."""
  cfg = tiny_config("pointmaze", "lamps")
  model = model_fit.init_model(cfg, jax.random.key(0), 3, 1)
  policy = lambda obs, key: (jnp.zeros((obs.shape[0], 1)), jnp.zeros(obs.shape[0]))
  spec = {"obs": ((3,), jnp.float32), "action": ((1,), jnp.float32), "reward": ((), jnp.float32),
          "next_obs": ((3,), jnp.float32), "done": ((), jnp.bool_)}
  buf = replay.init(40, spec)
  run = jax.jit(lambda start: rollouts.branched_rollout(
      model, policy, lambda o: jnp.bool_(False), start, jnp.int32(3), buf, jax.random.key(1),
      with_finite=True))
  stored, ok = run(jnp.ones((4, 3)))
  assert bool(ok) and int(stored.size) == 12
  assert np.all(np.isfinite(np.asarray(stored.data["next_obs"])))
  stored, ok = run(jnp.ones((4, 3)).at[2, 1].set(jnp.nan))
  assert not bool(ok)
  assert not np.all(np.isfinite(np.asarray(stored.data["next_obs"])))


@struct.dataclass
class _Faults:
  faults: jax.Array
  finite: jax.Array


def test_check_records_faults_and_the_first_found():
  """``numerics.check`` only reads: bool leaves are flags, float leaves must be finite; it returns
  the faults and the finite flag, and the first call that finds a fault keeps its quantities in
  bits 8+; without ``check_finite`` nothing is recorded."""
  clean = _Faults(faults=jnp.int32(0), finite=jnp.bool_(True))
  cfg = tiny_config("pointmaze", "lamps")
  mask, finite = numerics.check(cfg, clean, model_loss={"loss": jnp.float32(1.0)},
                                model_predictions=jnp.bool_(False))
  assert numerics.fault_names(mask) == ["model_predictions"] and not bool(finite)
  mask, finite = numerics.check(cfg, _Faults(faults=mask, finite=finite), sac_loss=jnp.array([0.0, jnp.inf]),
                                eval_return=jnp.float32(2.0))
  assert numerics.fault_names(mask) == ["model_predictions", "sac_loss"] and not bool(finite)
  assert numerics.fault_names(mask, first=True) == ["model_predictions"]
  mask, finite = numerics.check(cfg, clean, eval_return=jnp.float32(2.0), actor_params={"w": jnp.ones(2)})
  assert int(mask) == 0 and bool(finite)
  off = tiny_config("pointmaze", "lamps", check_finite=False)
  mask, finite = numerics.check(off, clean, sac_loss=jnp.float32(jnp.nan))
  assert int(mask) == 0 and bool(finite)


@struct.dataclass
class _SAC:
  actor_params: dict
  critic_params: dict
  target_critic_params: dict


@struct.dataclass
class _Epoch:
  epoch: jax.Array
  sac: _SAC


def test_fault_injection_wraps_the_piece_that_makes_the_quantity():
  """``faults.wrap``: off, the epoch's pieces are returned as they are; on, each quantity comes out
  of its piece NaN at the injected epoch only, and nothing else does; ``inject_nonfinite_seed``
  picks one index of the seed axis (a lone epoch is index 0)."""
  base = tiny_config("pointmaze", "lamps")
  model = model_fit.init_model(base, jax.random.key(0), 3, 1)
  ones = {"w": jnp.ones(2)}
  metrics = {k: jnp.float32(1.0) for k in sac.UPDATE_METRICS} | {"eval_return": jnp.float32(2.0),
                                                                  "model_fits": jnp.float32(3.0)}
  pieces = mbrl.Components(
      spec=None, env=None, networks=None, update=None,
      fit=lambda state, key: (model, {"model_loss": jnp.float32(1.0), "model_train_epochs": jnp.float32(2.0)}),
      rollout=lambda state, model, start, key: start,  # what the rollouts would start from
      train=lambda state: (state, metrics))
  assert faults.wrap(base, pieces) is pieces
  clean_sac = _SAC(actor_params=ones, critic_params=ones, target_critic_params=ones)
  for quantity in lazyrl.config.NONFINITE_QUANTITIES:
    cfg = tiny_config("pointmaze", "lamps", inject_nonfinite_epoch=1, inject_nonfinite_quantity=quantity)
    wrapped = faults.wrap(cfg, pieces)
    for epoch in (0, 1):
      state = _Epoch(epoch=jnp.int32(epoch), sac=clean_sac)
      fitted, fit_metrics = wrapped.fit(state, None)
      start = wrapped.rollout(state, fitted, jnp.ones(3), None)
      after, m = wrapped.train(state)
      made = {"model_loss": fit_metrics, "model_params": fitted.params, "model_predictions": start,
              "sac_loss": {k: m[k] for k in sac.UPDATE_METRICS}, "actor_params": after.sac.actor_params,
              "critic_params": (after.sac.critic_params, after.sac.target_critic_params),
              "eval_return": m["eval_return"]}
      nan = {q: not bool(all_finite(tree)) for q, tree in made.items()}
      assert nan == {q: epoch == 1 and q == quantity for q in made}, (quantity, epoch, nan)
      assert float(m["model_fits"]) == 3.0 and np.array_equal(np.asarray(fitted.elites), np.asarray(model.elites))
  one = tiny_config("pointmaze", "lamps", inject_nonfinite_epoch=1, inject_nonfinite_quantity="eval_return",
                    inject_nonfinite_seed=1)
  seeds = jax.vmap(lambda e: faults.inject(one, _Epoch(epoch=e, sac=clean_sac), jnp.float32(2.0)),
                   axis_name=faults.SEED_AXIS)(jnp.ones(3, jnp.int32))
  assert np.isnan(np.asarray(seeds)).tolist() == [False, True, False]
  assert float(faults.inject(one, _Epoch(epoch=jnp.int32(1), sac=clean_sac), jnp.float32(2.0))) == 2.0


def test_fault_message_names_seed_epoch_and_quantities():
  bit = {q: 1 << i for i, q in enumerate(lazyrl.config.NONFINITE_QUANTITIES)}
  assert numerics.fault_names(bit["model_params"] | bit["eval_return"]) == ["model_params", "eval_return"]
  ok = {"nonfinite": np.zeros(3), "eval_return": np.ones(3)}
  runner.check_finite(ok, [7, 8, 9], 2)  # no fault: no error
  bad = {"nonfinite": np.array([0.0, bit["critic_params"], 0.0]), "eval_return": np.array([1.0, np.nan, 1.0])}
  with pytest.raises(runner.NumericalFault) as e:
    runner.check_finite(bad, [7, 8, 9], 2)
  assert str(e.value) == ("non-finite values (NaN/inf) in seed 8 at epoch 2: critic_params "
                          "(non-finite metrics: eval_return)")
  cascade = {"nonfinite": np.array([(bit["model_predictions"] << 8) | bit["model_predictions"] | bit["sac_loss"]
                                     | bit["eval_return"]]), "eval_return": np.array([np.nan])}
  with pytest.raises(runner.NumericalFault) as e:
    runner.check_finite(cascade, [3], 0)
  assert str(e.value).endswith("seed 3 at epoch 0: model_predictions (then also sac_loss, eval_return) "
                               "(non-finite metrics: eval_return)")
