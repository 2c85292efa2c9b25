"""Several runs in one process (``runner.train_interleaved``, ``train.py --algo A B``): the same
numbers as separate runs, lockstep epochs, the budget stop, resume of the parent folder."""
import importlib.util
import os

import pytest

from lazyrl.run import launch, runner
from lazyrl.run import metrics_log as lzlog
from lazyrl.run.faults import SeedFaults
from lazyrl.run.options import RunOptions

from engine_helpers import TINY, exploration, exploration_file, run_main, set_args, tiny_config

SEEDS = [0, 1, 2]  # the seeds of the other run tests: their programs are shared through the compilation cache
ALGOS = ("lamps", "mbpo-sysid")
QUIET = RunOptions(progress=False)
drop = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731

_spec = importlib.util.spec_from_file_location("train_script", os.path.join(os.path.dirname(__file__), "..", "scripts", "train.py"))
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)


@pytest.fixture(scope="module")
def separate(tmp_path_factory):
  """Each algorithm trained alone for 2 epochs with ``launch.train`` (the reference): its rows."""
  out = tmp_path_factory.mktemp("separate")
  ex = exploration("pointmaze")
  rows = {}
  for a in ALGOS:
    assert launch.train(launch.config_runs([tiny_config("pointmaze", a)], SEEDS, str(out / a)), ex, 2, QUIET)
    rows[a] = lzlog.read_csv(str(out / a / "metrics.csv"))
  return rows


def test_interleaved_equals_separate_runs(separate, tmp_path):
  ex = exploration("pointmaze")
  runs = [runner.Run.new(tiny_config("pointmaze", a), SEEDS, ex, str(tmp_path / a), options=QUIET) for a in ALGOS]
  assert all(isinstance(r, runner.Trainable) for r in runs)
  assert runner.train_interleaved(runs, 2, QUIET) is True  # precompiled, one after another
  for a, run in zip(ALGOS, runs):
    assert run.epoch == 2
    assert drop(run.rows) == drop(separate[a])  # bitwise on CPU: the AOT-compiled epoch is the same program
    assert drop(lzlog.read_csv(str(tmp_path / a / "metrics.csv"))) == drop(separate[a])


def test_budget_stops_every_run_at_the_same_epoch_and_resume_continues(separate, tmp_path):
  ex = exploration("pointmaze")
  runs = [runner.Run.new(tiny_config("pointmaze", a), SEEDS, ex, str(tmp_path / a), options=QUIET) for a in ALGOS]
  budget = RunOptions(progress=False, budget_minutes=1e-9)
  assert runner.train_interleaved(runs, 2, budget) is False  # one round, then stop
  assert [r.epoch for r in runs] == [1, 1]
  resumed = [runner.Run.resume(tiny_config("pointmaze", a), SEEDS, ex, str(tmp_path / a), options=QUIET)
             for a in ALGOS]
  assert [r.epoch for r in resumed] == [1, 1]  # checkpoint_every=1: epoch 1 was saved
  assert runner.train_interleaved(resumed, 2, QUIET) is True
  for a, run in zip(ALGOS, resumed):
    assert drop(run.rows) == drop(separate[a])


def test_train_py_with_several_algorithms_and_resume_of_the_parent(separate, tmp_path, capsys):
  ex_file = exploration_file(tmp_path, "pointmaze")
  tiny = set_args(TINY)
  out = tmp_path / "cmp"
  argv = ["--env", "pointmaze", "--algo", *ALGOS, "--seeds", str(len(SEEDS)), "--epochs", "1", "--exploration", str(ex_file),
          "--out", str(out), "--no-progress", "--compile-cache", "off"] + tiny
  assert train_script.main(argv) == 0
  assert sorted(os.listdir(out)) == [f"pointmaze-{a}" for a in ALGOS]
  assert "compare_runs.py" in capsys.readouterr().err
  assert train_script.main(["--resume", str(out), "--epochs", "2", "--no-progress", "--compile-cache", "off"]) == 0
  for a in ALGOS:
    assert drop(lzlog.read_csv(str(out / f"pointmaze-{a}" / "metrics.csv"))) == drop(separate[a])


@pytest.mark.parametrize("argv,needle", [
    (["--env", "hopper", "--algo", "lamps", "lamps"], "--algo lists an algorithm twice"),
    (["--env", "hopper", "--budget-minutes", "0"], "--budget-minutes must be a positive number, got '0'"),
    (["--env", "hopper", "--budget-minutes", "soon"], "--budget-minutes must be a positive number, got 'soon'"),
])
def test_bad_flags(argv, needle, capsys):
  code, err = run_main(train_script.main, argv, capsys)
  assert code == 2 and len(err) == 1 and needle in err[0], err



class _FakeRun:
  """A stand-in for a Run: what train_interleaved uses of one (``runner.Trainable``)."""

  def __init__(self, algo, fail_at=None):
    self.config, self.title = tiny_config("hopper", algo), f"{algo} on hopper"
    self.epoch, self.fail_at, self.closed = 0, fail_at, False
    self.faults = SeedFaults([0])

  def precompile(self):
    return 0.0

  def step(self, epochs):
    if self.epoch == self.fail_at:
      raise runner.NumericalFault(f"non-finite values (NaN/inf) in seed 0 at epoch {self.epoch}: model_loss")
    self.epoch += 1
    return {}

  def close(self):
    self.closed = True


def test_a_fault_names_its_run_and_the_others_keep_their_epochs():
  a, b = _FakeRun("lamps"), _FakeRun("lamps-mm", fail_at=1)
  assert isinstance(a, runner.Trainable)
  with pytest.raises(runner.NumericalFault, match=r"^lamps-mm on hopper: non-finite values .* at epoch 1"):
    runner.train_interleaved([a, b], 5, QUIET, precompile=False)
  assert (a.epoch, b.epoch) == (2, 1)  # lockstep: a finished round 1's epoch before b failed
  assert a.closed and b.closed
  one = _FakeRun("lamps", fail_at=0)
  with pytest.raises(runner.NumericalFault, match=r"^non-finite"):  # a single run: the message as it was
    runner.train_interleaved([one], 5, QUIET, precompile=False)


def test_frozen_seeds_of_several_runs_are_named_at_the_end():
  """Runs whose seeds froze train to the end; then one fault names each run's faults."""
  a, b, c = _FakeRun("lamps"), _FakeRun("lamps-mm"), _FakeRun("mbpo")
  for run in (a, c):
    run.faults.messages.append("non-finite values (NaN/inf) in seed 0 at epoch 1: model_loss")
    run.faults.freeze(0, state=None, row={})
  with pytest.raises(runner.NumericalFault) as e:
    runner.train_interleaved([a, b, c], 3, QUIET, precompile=False)
  assert e.value.frozen and [r.epoch for r in (a, b, c)] == [3, 3, 3]
  assert str(e.value).startswith("lamps on hopper: non-finite values (NaN/inf) in seed 0 at epoch 1: model_loss "
                                 "(seed 0 frozen at the last good state")
  assert "; mbpo on hopper: " in str(e.value) and "lamps-mm" not in str(e.value)
