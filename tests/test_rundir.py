"""One writer per run folder (``lazyrl.run.rundir.RunDir``): a second process on a folder that a run
still writes is one line and exit code 2, changing nothing; the lock dies with its process, so a
run killed with SIGKILL resumes at once, and its TensorBoard files then hold every epoch once.

The processes are real ``scripts/train.py`` runs on the tiny pointmaze config of ``engine_helpers``
(3 seeds), their programs shared with the other run tests through the compilation cache.
"""
import importlib.util
import os
import signal
import subprocess
import sys
import time

import jax
import pytest

from lazyrl.config import make_config
from lazyrl.errors import LazyRLError
from lazyrl.run import checkpoint, rundir
from lazyrl.run import tensorboard as tb

from engine_helpers import TINY, csv_cells, exploration_file, run_main, set_args
from tb_events import scalars

TRAIN = os.path.join(os.path.dirname(__file__), "..", "scripts", "train.py")
_spec = importlib.util.spec_from_file_location("train_script_rundir", TRAIN)
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)

SEEDS = [0, 1, 2]


def _record(seeds=(0,)):
  return rundir.run_record(make_config("pointmaze", "lamps"), seeds, None)


def test_a_second_holder_in_this_process_is_refused_until_the_first_closes(tmp_path):
  out = str(tmp_path / "run")
  first = rundir.RunDir.create(out, _record())
  assert open(os.path.join(out, rundir.LOCK_FILE)).read() == f"{os.getpid()}\n"
  with pytest.raises(rundir.RunDirInUse, match=rf"^run folder {out} is in use by this process \(pid {os.getpid()}\)$"):
    rundir.RunDir.open(out)
  first.close()
  assert open(os.path.join(out, rundir.LOCK_FILE)).read() == ""  # released: nothing in it
  again, record = rundir.RunDir.open(out)
  assert record["seeds"] == [0]
  again.close()
  again.close()  # closing twice does nothing


def test_a_lock_file_left_behind_blocks_nothing(tmp_path):
  out = str(tmp_path / "run")
  rundir.RunDir.create(out, _record()).close()
  with open(os.path.join(out, rundir.LOCK_FILE), "w") as f:
    f.write("999999999\n")  # a dead process's pid, no lock held
  folder, _ = rundir.RunDir.open(out)
  assert open(os.path.join(out, rundir.LOCK_FILE)).read() == f"{os.getpid()}\n"
  folder.close()


def test_a_refused_new_run_changes_nothing(tmp_path):
  """The lock comes before the folder is touched: ``--overwrite`` of a held folder removes nothing."""
  out = str(tmp_path / "run")
  holder = rundir.RunDir.create(out, _record())
  with open(os.path.join(out, rundir.METRICS_FILE), "w") as f:
    f.write("seed,epoch\n")
  with pytest.raises(rundir.RunDirInUse):
    rundir.RunDir.create(out, _record(seeds=(5,)), overwrite=True)
  assert rundir.read_run(out)["seeds"] == [0] and os.path.exists(os.path.join(out, rundir.METRICS_FILE))
  holder.close()


def test_no_lock_file_in_a_folder_that_is_not_a_run(tmp_path):
  with pytest.raises(LazyRLError, match="is not a lazyrl run directory"):
    rundir.RunDir.open(str(tmp_path))
  assert os.listdir(tmp_path) == []


@pytest.fixture(scope="module")
def base_argv(tmp_path_factory):
  ex = exploration_file(tmp_path_factory.mktemp("data"), "pointmaze")
  return ["--env", "pointmaze", "--seeds", str(len(SEEDS)), "--exploration", ex, "--no-progress"] + set_args(TINY)


def _spawn(argv, log_path, **env_extra):
  env = dict(os.environ, **env_extra)
  cache = jax.config.jax_compilation_cache_dir
  if cache:  # the subprocesses load the programs the other run tests compiled
    env.update(JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="2")
  return subprocess.Popen([sys.executable, TRAIN, *argv], stdout=open(log_path, "w"), stderr=subprocess.STDOUT,
                          env=env)


def _wait_for(proc, text, log_path, timeout=900.0):
  t0 = time.monotonic()
  while text not in open(log_path).read():
    if proc.poll() is not None or time.monotonic() - t0 > timeout:
      proc.kill()
      raise AssertionError(f"no {text!r} (exit {proc.returncode}):\n" + open(log_path).read()[-3000:])
    time.sleep(0.05)


def test_a_second_process_is_refused_and_a_killed_run_resumes(base_argv, tmp_path, capsys):
  """A run pausing inside the write of checkpoint 2 holds its folder: a ``--resume`` of it and a
  new run into it (``--overwrite`` too) are refused in other processes with one line naming the
  holder, files unchanged. SIGKILL the holder: the resume works, and the TensorBoard files of the
  two processes hold each epoch once."""
  out = tmp_path / "run"
  holder = _spawn(base_argv + ["--epochs", "3", "--out", str(out)], tmp_path / "holder.log",
                  **{checkpoint.PAUSE_ENV: "2:600"})
  try:
    _wait_for(holder, "step 2 written, pausing", tmp_path / "holder.log")
    files = {p: open(os.path.join(out, p), "rb").read() for p in (rundir.RUN_FILE, rundir.METRICS_FILE)}
    line = f"train.py: error: run folder {out} is in use by another process (pid {holder.pid})"
    for i, argv in enumerate((["--resume", str(out), "--no-progress"],
                              base_argv + ["--epochs", "3", "--out", str(out), "--overwrite"])):
      second = subprocess.run([sys.executable, TRAIN, *argv], capture_output=True, text=True, timeout=900,
                              env=dict(os.environ, JAX_PLATFORMS="cpu"))
      assert second.returncode == 2 and second.stderr.splitlines()[-1] == line, second.stderr[-3000:]
      assert not any("Traceback" in x for x in second.stderr.splitlines()), second.stderr[-3000:]
      assert holder.poll() is None  # the holder still runs
    assert {p: open(os.path.join(out, p), "rb").read() for p in files} == files
  finally:
    holder.send_signal(signal.SIGKILL)
    holder.wait()
  assert holder.returncode == -signal.SIGKILL
  assert open(os.path.join(out, rundir.LOCK_FILE)).read() == f"{holder.pid}\n"  # left behind, unlocked

  code, err = run_main(train_script.main, ["--resume", str(out), "--no-progress"], capsys)
  assert code == 0, err
  assert checkpoint.latest_epoch(os.path.join(out, "checkpoints")) == 3
  assert {r["epoch"] for r in csv_cells(out / rundir.METRICS_FILE)} == {"0", "1", "2"}
  for s in SEEDS:  # epoch 0 from the killed process (the checkpoint's row), epochs 1 and 2 from the resume
    d = tb.seed_dir(str(out), s)
    assert [st for st, _ in scalars(d, purge=False)["eval_return"]] == [20, 40, 60]
    assert len(tb.event_files(d)) == 1
