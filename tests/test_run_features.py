"""What a run does around training: TensorBoard events, a diverging seed frozen alone, the
progress bar (paced, with an epoch that sends nothing to the host), and ``--resume`` to the epoch count the run was started with.

The runs are ``scripts/train.py`` (its ``main`` in this process) on the tiny pointmaze config of
``engine_helpers`` (the cheapest program), 3 seeds. "Equal" compares every ``metrics.csv`` cell
except the wall-clock ``wall_s`` as text; the run with a fault injected, another program,
to float32 rounding.
"""
import importlib.util
import json
import os
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lazyrl
from lazyrl.run import checkpoint, launch, rundir, runner
from lazyrl.run import tensorboard as tb
from lazyrl.run.options import RunOptions

from engine_helpers import TINY, csv_cells, exploration_file, run_main, set_args, tiny_config
from tb_events import scalars, texts

_spec = importlib.util.spec_from_file_location(
    "train_script_features", os.path.join(os.path.dirname(__file__), "..", "scripts", "train.py"))
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)

SEEDS = [0, 1, 2]
INJECT = dict(inject_nonfinite_epoch=1, inject_nonfinite_quantity="model_predictions", inject_nonfinite_seed=1)


def assert_rows_close(got, want):
  """Rows of metrics.csv with the same cells, numbers equal to a relative 1e-4."""
  assert [sorted(r) for r in got] == [sorted(r) for r in want]
  for g, w in zip(got, want):
    for k in w:
      try:
        a, b = float(g[k]), float(w[k])
      except ValueError:
        assert g[k] == w[k], k
        continue
      np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6, err_msg=f"{k} at epoch {w.get('epoch')}")


def cli(argv, capsys):
  """``train.py``'s main in this process: (exit code, stderr lines)."""
  return run_main(train_script.main, argv, capsys)


@pytest.fixture(scope="module")
def pm_file(tmp_path_factory):
  return exploration_file(tmp_path_factory.mktemp("data"), "pointmaze")


@pytest.fixture(scope="module")
def base_argv(pm_file):
  return ["--env", "pointmaze", "--seeds", str(len(SEEDS)), "--exploration", pm_file, "--no-progress"] + set_args(TINY)


@pytest.fixture(scope="module")
def reference(base_argv, tmp_path_factory):
  """An uninterrupted 4-epoch run; tests read it, never change it."""
  out = str(tmp_path_factory.mktemp("runs") / "reference")
  assert train_script.main(base_argv + ["--epochs", "4", "--out", out]) == 0
  return out


def test_tensorboard_holds_every_metric_of_metrics_csv(reference):
  rows = csv_cells(os.path.join(reference, "metrics.csv"))
  assert sorted(os.listdir(os.path.join(reference, "tb"))) == [f"seed-{s}" for s in SEEDS]
  for seed in SEEDS:
    d = tb.seed_dir(reference, seed)
    got = scalars(d)
    mine = [r for r in rows if r["seed"] == str(seed)]
    metrics = set(mine[0]) - {"seed", "env_steps"}  # env_steps is the x axis (real steps for LAMPS)
    assert metrics <= set(got), sorted(metrics - set(got))
    for name in metrics | {"wall_s"}:
      assert [s for s, _ in got[name]] == [20, 40, 60, 80]  # one point per epoch, no step twice
    for name in metrics:
      want = [float(np.float32(float(r[name]))) for r in mine]
      np.testing.assert_array_equal([v for _, v in got[name]], want, err_msg=name)
    (step, text), = texts(d)["config"]
    assert step == 0 and '"env": "pointmaze"' in text


def test_a_diverging_seed_stops_only_itself(reference, base_argv, tmp_path, capsys):
  """NaN predictions in seed 1 of 3 at epoch 1 of 3: seeds 0 and 2 train all epochs with the
  uninjected run's metrics, seed 1 is frozen at its state after epoch 0, exit code 3 at the end."""
  out = str(tmp_path / "faulty")
  code, err = cli(base_argv + ["--epochs", "3", "--out", out] + set_args(INJECT), capsys)
  assert code == 3, err
  assert not any("Traceback" in line for line in err)
  line = err[-1]
  assert line.startswith("train.py: error: non-finite values (NaN/inf) in seed 1 at epoch 1: model_predictions")
  assert "seed 1 frozen at the last good state" in line and "the other seeds trained to the end" in line
  assert any(x.startswith("lazyrl: non-finite values (NaN/inf) in seed 1 at epoch 1") and "the other seeds go on" in x
             for x in err[:-1])
  rows = csv_cells(os.path.join(out, "metrics.csv"))
  ref = csv_cells(os.path.join(reference, "metrics.csv"))
  assert [(r["seed"], r["epoch"]) for r in rows] == [(str(s), str(e)) for e in range(3) for s in SEEDS]
  # The injected run is another program, which XLA may fuse differently: its rows match the
  # uninjected run's to float32 rounding, not bit for bit.
  for seed in ("0", "2"):
    assert_rows_close([r for r in rows if r["seed"] == seed], [r for r in ref if r["seed"] == seed and r["epoch"] != "3"])
  one = [r for r in rows if r["seed"] == "1"]
  assert_rows_close(one[:1], [r for r in ref if r["seed"] == "1"][:1])
  assert one[0]["frozen"] == "0.0"
  for r in one[1:]:  # frozen: its last good row again, with the fault's mask
    assert r["frozen"] == "1.0" and float(r["nonfinite"]) > 0
    assert {k: v for k, v in r.items() if k not in ("epoch", "frozen", "nonfinite")} == \
        {k: v for k, v in one[0].items() if k not in ("epoch", "frozen", "nonfinite")}
  # the final checkpoint holds seed 1 as it was after epoch 0 (all but the shared epoch counter)
  cfg = tiny_config("pointmaze", "lamps", **INJECT)
  ex = lazyrl.load_exploration(base_argv[base_argv.index("--exploration") + 1])
  final = runner.final_state(cfg, SEEDS, ex, out)
  after0, _ = runner.epoch_seeds(cfg, runner.init_seeds(cfg, runner.seed_keys(SEEDS), ex))
  raw = lambda x: np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
  for a, b in zip(jax.tree.leaves(final.replace(epoch=after0.epoch)), jax.tree.leaves(after0)):
    np.testing.assert_array_equal(raw(a)[1], raw(b)[1])
  assert np.asarray(final.epoch).tolist() == [3, 3, 3] and np.asarray(final.faults).tolist() == [0, 0, 0]
  # TensorBoard: seed 1 stops at its last good step
  assert [s for s, _ in scalars(tb.seed_dir(out, 1))["eval_return"]] == [20]
  assert [s for s, _ in scalars(tb.seed_dir(out, 0))["eval_return"]] == [20, 40, 60]


def test_resume_finishes_the_run_that_was_started(reference, base_argv, tmp_path, capsys, monkeypatch):
  """Started with --epochs 4 and interrupted after its first epoch, ``--resume DIR`` trains to 4
  epochs, with the metrics of the uninterrupted run; ``--epochs 5`` then changes the length."""
  out = str(tmp_path / "run")
  real_step = runner.Run.step

  def interrupted(self, epochs):
    if self.epoch == 1:
      raise KeyboardInterrupt
    return real_step(self, epochs)

  monkeypatch.setattr(runner.Run, "step", interrupted)
  code, err = cli(base_argv + ["--epochs", "4", "--out", out], capsys)
  assert code == 130 and "resume with --resume" in err[-1]
  assert rundir.read_run(out)["epochs"] == 4
  assert checkpoint.latest_epoch(os.path.join(out, "checkpoints")) == 1
  monkeypatch.setattr(runner.Run, "step", real_step)
  # a run recorded before a config field existed resumes with that field's default
  path = os.path.join(out, rundir.RUN_FILE)
  with open(path) as f:
    record = json.load(f)
  del record["config"]["inject_nonfinite_seed"]
  with open(path, "w") as f:
    json.dump(record, f)

  code, err = cli(["--resume", out, "--no-progress"], capsys)
  assert code == 0, err
  assert any("4 epochs" in x for x in err) and not any("changes the run length" in x for x in err)
  assert csv_cells(os.path.join(out, "metrics.csv")) == csv_cells(os.path.join(reference, "metrics.csv"))
  assert checkpoint.latest_epoch(os.path.join(out, "checkpoints")) == 4
  for s in SEEDS:  # TensorBoard: both processes, no step twice in the files
    assert [st for st, _ in scalars(tb.seed_dir(out, s), purge=False)["eval_return"]] == [20, 40, 60, 80]

  code, err = cli(["--resume", out, "--epochs", "5", "--no-progress"], capsys)
  assert code == 0, err
  assert sum("--epochs 5 changes the run length" in x and "from the 4 epochs" in x for x in err) == 1
  assert rundir.read_run(out)["epochs"] == 5
  assert {r["epoch"] for r in csv_cells(os.path.join(out, "metrics.csv"))} == {"0", "1", "2", "3", "4"}
  code, err = cli(["--resume", out, "--no-progress"], capsys)  # done: nothing left to train
  assert code == 0 and checkpoint.latest_epoch(os.path.join(out, "checkpoints")) == 5


class _FakeRun:
  def __init__(self, epoch_length, epoch=0):
    self.config = SimpleNamespace(epoch_length=epoch_length, algo="lamps")
    self.epoch, self.title = epoch, "lamps on pointmaze"


def test_progress_bar_is_exact_at_epoch_ends_and_paced_by_the_previous_epoch(monkeypatch):
  """``run.bar.Bar``: a run's first epoch here does not move the count; the next one moves at the
  previous epoch's pace, never past 95% before it ends; every epoch's end sets the exact count."""
  from lazyrl.run import bar as barmod
  clock = [100.0]
  monkeypatch.setattr(barmod.time, "perf_counter", lambda: clock[0])
  run = _FakeRun(epoch_length=200, epoch=1)
  b = barmod.Bar([run], epochs=4)
  try:
    assert b.bar.n == 200 and b.position(clock[0]) == 200      # one epoch done before this process
    b.start(run)
    clock[0] += 30.0
    assert b.position(clock[0]) == 200                         # no pace known yet
    run.epoch = 2
    b.done(run, {"eval_return": np.array([1.0, 2.0]), "env_steps": np.array([40.0, 40.0])})
    assert b.bar.n == 400 and b.epoch_s[id(run)] == pytest.approx(30.0)
    b.start(run)
    clock[0] += 15.0
    assert b.position(clock[0]) == 400 + 100                   # half of the previous epoch's time
    clock[0] += 60.0
    assert b.position(clock[0]) == 400 + int(200 * barmod.PACED_SHARE)
    run.epoch = 3
    b.done(run, {"eval_return": np.array([1.0, 2.0]), "env_steps": np.array([40.0, 40.0])})
    assert b.bar.n == 600 and b.position(clock[0]) == 600
  finally:
    b.close()


def test_the_epoch_sends_nothing_to_the_host(pm_file):
  """No host callback in the compiled epoch: JAX's persistent cache keeps it, so a second process
  of the same config loads it instead of compiling (``RunOptions.progress`` changes nothing)."""
  cfg = tiny_config("pointmaze", "lamps")
  ex = lazyrl.load_exploration(pm_file)
  shapes = runner.state_shapes(cfg, SEEDS, ex)
  text = runner.epoch_seeds.lower(cfg, shapes).as_text()
  assert "callback" not in text.lower()


def test_progress_bar_changes_no_number(reference, pm_file, tmp_path):
  """``RunOptions.progress``: the same rows as the reference run without a bar."""
  cfg = tiny_config("pointmaze", "lamps")
  ex = lazyrl.load_exploration(pm_file)
  launch.train(launch.config_runs([cfg], SEEDS, str(tmp_path / "p")), ex, 2,
               RunOptions(tensorboard=False, progress=True))
  ref = csv_cells(os.path.join(reference, "metrics.csv"))
  assert csv_cells(str(tmp_path / "p" / "metrics.csv")) == [r for r in ref if r["epoch"] in ("0", "1")]


def test_no_tensorboard_and_the_cpu_note(base_argv, tmp_path, capsys):
  out = str(tmp_path / "quiet")
  code, err = cli(base_argv + ["--epochs", "1", "--out", out, "--no-tensorboard"], capsys)
  assert code == 0, err
  assert not os.path.exists(os.path.join(out, "tb"))
  assert err[1] == "lazyrl: compiling the epoch…" and err[2].startswith("lazyrl: compiled lamps on pointmaze (")
  plan = launch.new_runs("hopper", ["lamps"], [0], out=str(tmp_path / "h"))
  note = launch.cpu_note(plan)
  if jax.default_backend() == "cpu":
    assert "halfcheetah 7.5 min, ant 30 min" in note and "inverted_pendulum" in note and "reacher" in note
  assert launch.cpu_note(launch.new_runs("pointmaze", ["lamps"], [0], out=str(tmp_path / "m"))) is None
