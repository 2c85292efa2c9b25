"""scripts/train.py (``lazyrl.cli.train``): bad input gives one line on stderr, exit code 2, no traceback;
its run flags are ``RunOptions``."""
import importlib.util
import json
import os

import pytest

from engine_helpers import random_arrays

import lazyrl

_spec = importlib.util.spec_from_file_location("train_script", os.path.join(os.path.dirname(__file__), "..", "scripts", "train.py"))
train_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(train_script)


def run(argv, capsys):
  try:
    code = train_script.main(argv)
  except SystemExit as e:
    code = e.code
  err = capsys.readouterr().err.strip().splitlines()
  return code, err


@pytest.fixture(scope="module")
def hc_file(tmp_path_factory):
  p = tmp_path_factory.mktemp("data") / "hc.npz"
  lazyrl.save_exploration(p, random_arrays("halfcheetah"), {"env": "halfcheetah", "source": "test"})
  return str(p)


@pytest.mark.parametrize("argv,needle", [
    (["--env", "cartpole"], "invalid choice: 'cartpole'"),
    (["--env", "ant", "--algo", "pets"], "invalid choice: 'pets'"),
    (["--env", "ant", "--seeds", "0"], "--seeds must be >= 1"),
    (["--env", "ant", "--seeds", "two"], "--seeds must be an integer"),
    (["--env", "ant", "--epochs", "0"], "--epochs must be >= 1"),
    (["--env", "ant", "--set", "bogus=1"], "unknown config field 'bogus'"),
    (["--env", "ant", "--set", "patience=abc"], "'patience' must be an integer"),
    (["--env", "ant", "--set", "num_elites=9"], "num_elites (9) must be <= ensemble_size (7)"),
    (["--env", "ant", "--backend", "warp"], "invalid choice: 'warp'"),
    (["--env", "ant", "--set", "sac_lr=fast"], "'sac_lr' must be a number"),
    (["--env", "ant", "--set", "check_finite=maybe"], "'check_finite' must be a bool"),
    (["--env", "ant", "--set", "rollout_schedule=[1,2]"], "'rollout_schedule' must be 4 integers"),
    (["--env", "ant", "--set", "patience"], "--set expects key=value"),
    (["--env", "ant", "--set", "inject_nonfinite_quantity=loss"], "inject_nonfinite_quantity 'loss' is invalid"),
    (["--env", "ant", "--set", "inject_nonfinite_epoch=-2"], "inject_nonfinite_epoch must be -1 (off)"),
    (["--env", "ant", "--exploration", "/nonexistent/file.npz"], "does not exist"),
    (["--resume", "/nonexistent/run"], "does not exist"),
    (["--resume", "/nonexistent/run", "--shared-exploration"], "--shared-exploration applies to new runs"),
    (["--env", "ant", "--compile-cache", __file__], "exists and is not a directory"),
    (["--env", "ant", "--set", "mjx_solver=newton"], "mjx_solver 'newton' is invalid; valid choices: brax, fast"),
    (["--env", "ant", "--set", "matmul_precision=tf32"], "matmul_precision 'tf32' is invalid"),
    ([], "--env is required"),
])
def test_bad_flags(argv, needle, capsys):
  code, err = run(argv, capsys)
  assert code == 2
  assert len(err) == 1 and needle in err[0], err
  assert not any("Traceback" in line for line in err)


def test_exploration_of_another_env(hc_file, capsys):
  code, err = run(["--env", "hopper", "--exploration", hc_file], capsys)
  assert code == 2 and "made for env 'halfcheetah', not 'hopper'" in err[-1]


def test_truncated_exploration_file(hc_file, tmp_path, capsys):
  bad = tmp_path / "cut.npz"
  bad.write_bytes(open(hc_file, "rb").read()[:500])
  code, err = run(["--env", "halfcheetah", "--exploration", str(bad)], capsys)
  assert code == 2 and "truncated" in err[-1]


def test_refuses_out_dir_with_another_run(hc_file, tmp_path, capsys):
  out = tmp_path / "run"
  out.mkdir()
  (out / "config.json").write_text(json.dumps({"config": {"env": "ant"}, "seeds": [0]}))
  code, err = run(["--env", "halfcheetah", "--exploration", hc_file, "--out", str(out)], capsys)
  assert code == 2 and "holds a different run" in err[-1] and "--overwrite" in err[-1]
  assert json.loads((out / "config.json").read_text())["config"] == {"env": "ant"}  # untouched


def _write_npz(path, arrays, env="halfcheetah"):
  """A dataset file written by hand (save_exploration refuses bad arrays)."""
  import numpy as np  # pylint: disable=import-outside-toplevel
  np.savez(path, metadata=np.asarray(json.dumps({"env": env, "source": "test"})), **arrays)


@pytest.mark.parametrize("damage,needle", [
    (lambda a: a.update(observations=a["observations"][:, :5], next_observations=a["next_observations"][:, :5]),
     "observations are 5-D but env 'halfcheetah' has 17-D observations"),
    (lambda a: a.update(actions=a["actions"][:-1]), "'actions' has shape (59, 6), expected (60, D)"),
    (lambda a: a["rewards"].__setitem__(3, float("nan")), "'rewards' holds non-finite values"),
    (lambda a: a["observations"].__setitem__((0, 0), float("inf")), "'observations' holds non-finite values"),
])
def test_exploration_file_with_bad_arrays(damage, needle, tmp_path, capsys):
  arrays = random_arrays("halfcheetah")
  damage(arrays)
  bad = tmp_path / "bad.npz"
  _write_npz(bad, arrays)
  code, err = run(["--env", "halfcheetah", "--exploration", str(bad), "--out", str(tmp_path / "run")], capsys)
  assert code == 2 and needle in err[-1], err
  assert not any("Traceback" in line for line in err)
  assert not (tmp_path / "run").exists()  # nothing was created


def test_resume_of_a_directory_that_is_not_a_run(tmp_path, capsys):
  code, err = run(["--resume", str(tmp_path)], capsys)
  assert code == 2 and len(err) == 1 and "is not a lazyrl run directory (no config.json)" in err[0]


def test_resume_of_a_damaged_run_file(tmp_path, capsys):
  (tmp_path / "config.json").write_text('{"config": {"env": "ant"')  # cut short
  code, err = run(["--resume", str(tmp_path)], capsys)
  assert code == 2 and len(err) == 1 and "config.json is damaged" in err[0]
  assert (tmp_path / "config.json").read_text() == '{"config": {"env": "ant"'


def test_a_larger_exploration_dataset_is_used_whole(capsys):
  """``--exploration pointmaze:50000`` with the preset's expert_size 10000 trains on all 50000 rows
  (``lazyrl.run.launch.expert_size_from_dataset``, what train.py calls)."""
  from lazyrl import config as cfg
  from lazyrl.datasets.format import from_arrays
  from lazyrl.run import launch
  config = cfg.make_config("pointmaze", "mbpo-sysid", num_sac_updates_per_step=3)
  big = from_arrays(random_arrays("pointmaze", n=config.nu_size + 500), {"env": "pointmaze", "source": "test"})
  grown = launch.expert_size_from_dataset(config, big)
  assert grown.nu_size == config.nu_size + 500 and grown.num_sac_updates_per_step == 3
  assert grown == cfg.make_config("pointmaze", "mbpo-sysid", num_sac_updates_per_step=3, expert_size=10500)
  assert "expert_size=10500" in capsys.readouterr().err
  small = from_arrays(random_arrays("pointmaze", n=100), {"env": "pointmaze", "source": "test"})
  assert launch.expert_size_from_dataset(config, small) is config


def test_launch_new_runs_and_their_folders(tmp_path):
  """``lazyrl.run.launch.new_runs``: one config per algorithm, one run folder (or ENV-ALGO folders)."""
  from lazyrl import config as cfg
  from lazyrl.run import launch
  one = launch.new_runs("hopper", ["lamps"], range(2, 4), {"patience": 3}, out=str(tmp_path / "r"))
  assert one.configs == (cfg.make_config("hopper", "lamps", patience=3),) and one.seeds == (2, 3)
  assert one.dirs == (one.out,) == (str(tmp_path / "r"),) and not one.resume and one.sized
  two = launch.new_runs("hopper", ["lamps", "mbpo"], [0], out=str(tmp_path / "c"))
  assert two.dirs == (str(tmp_path / "c" / "hopper-lamps"), str(tmp_path / "c" / "hopper-mbpo"))
  assert two.epochs == max(c.num_epochs for c in two.configs) and two.uses_exploration
  assert not launch.new_runs("hopper", ["mbpo"], [0], {"expert_size": 5}).sized
  assert not launch.new_runs("hopper", ["mbpo"], [0]).uses_exploration


def test_launch_resume_runs(tmp_path):
  """``lazyrl.run.launch.resume_runs``: the runs of a folder, which must share env and seeds."""
  from lazyrl import config as cfg
  from lazyrl.errors import LazyRLError
  from lazyrl.run import launch

  def run_dir(path, env, algo, seeds):
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"config": cfg.make_config(env, algo).to_dict(), "seeds": seeds}))
    return str(path)

  a = run_dir(tmp_path / "p" / "hopper-lamps", "hopper", "lamps", [0, 1])
  b = run_dir(tmp_path / "p" / "hopper-mbpo", "hopper", "mbpo", [0, 1])
  got = launch.resume_runs(str(tmp_path / "p"))
  assert got.resume and not got.sized and got.out == str(tmp_path / "p") and got.dirs == (a, b)
  assert [c.algo for c in got.configs] == ["lamps", "mbpo"] and got.seeds == (0, 1)
  single = launch.resume_runs(a, env="hopper")
  assert single.out == a and single.dirs == (a,)
  with pytest.raises(LazyRLError, match="--env ant conflicts with the run in"):
    launch.resume_runs(a, env="ant")
  run_dir(tmp_path / "p" / "hopper-mbpo-sysid", "hopper", "mbpo-sysid", [0])
  with pytest.raises(LazyRLError, match="differ in env or seeds; resume them one by one"):
    launch.resume_runs(str(tmp_path / "p"))


def test_resume_runs_reads_records_from_before_actor_loss(tmp_path):
  """A run folder whose ``config.json`` predates ``actor_loss`` resumes with the loss it trained
  with: LAMPS's disadvantage loss, or the standard one where it recorded ``policy_exp_ratio > 1``."""
  from lazyrl import config as cfg
  from lazyrl.run import launch

  for name, ratio in (("hopper-lamps", 0.0), ("hopper-lamps-standard", 2.0)):
    old = cfg.make_config("hopper", "lamps").to_dict()
    del old["actor_loss"]
    (tmp_path / "p" / name).mkdir(parents=True)
    (tmp_path / "p" / name / "config.json").write_text(
        json.dumps({"config": dict(old, policy_exp_ratio=ratio), "seeds": [0]}))
  got = launch.resume_runs(str(tmp_path / "p"))
  assert got.configs == (cfg.make_config("hopper", "lamps"), cfg.make_config("hopper", "lamps", actor_loss="sac"))


def test_one_argument_parser_for_the_scripts(capsys):
  """``lazyrl.run.cli.ArgumentParser``: ``PROG: error: MESSAGE``, one line, exit code 2; the
  scripts define no parser class of their own."""
  from lazyrl.run.cli import ArgumentParser
  p = ArgumentParser(prog="x.py")
  p.add_argument("--n", type=int)
  with pytest.raises(SystemExit) as e:
    p.parse_args(["--n", "two"])
  assert e.value.code == 2
  assert capsys.readouterr().err.splitlines() == ["x.py: error: argument --n: invalid int value: 'two'"]
  root = os.path.join(os.path.dirname(__file__), "..")
  for folder in ("scripts", os.path.join("src", "lazyrl", "cli")):
    for name in sorted(os.listdir(os.path.join(root, folder))):
      if name.endswith(".py"):
        text = open(os.path.join(root, folder, name)).read()
        assert "(argparse.ArgumentParser)" not in text and "argparse.ArgumentParser(" not in text, name


def test_the_scripts_are_the_package_programs():
  """``scripts/X.py`` runs ``lazyrl.cli.X.main``: the program lives in the package."""
  from lazyrl.cli import train
  assert train_script.main is train.main
  root = os.path.join(os.path.dirname(__file__), "..", "scripts")
  for name in sorted(os.listdir(root)):
    if name.endswith(".py"):
      text = open(os.path.join(root, name)).read()
      assert f"from lazyrl.cli.{name[:-3]} import main" in text and len(text.splitlines()) < 20, name


def test_run_flags_are_the_run_options_by_name():
  """Every field of ``RunOptions`` but ``started`` is a train.py flag of its name; the defaults
  agree, and a flag's value reaches its field."""
  import dataclasses
  from lazyrl.cli import train
  from lazyrl.run.options import RunOptions
  parser = train.build_parser()
  names = {f.name for f in dataclasses.fields(RunOptions)} - {"started"}
  assert names <= set(vars(parser.parse_args([])))
  assert train.run_options(parser.parse_args([])) == RunOptions()
  got = train.run_options(parser.parse_args(["--no-progress", "--no-tensorboard", "--checkpoint-every", "3",
                                             "--budget-minutes", "1.5", "--overwrite", "--stop-on-nonfinite",
                                             "--devices", "2", "--compile-cache", "off"]), started=7.0)
  assert got == RunOptions(progress=False, tensorboard=False, checkpoint_every=3, budget_minutes=1.5, started=7.0,
                           overwrite=True, stop_on_nonfinite=True, devices=2, compile_cache="off")
  assert got.deadline(100.0) == 7.0 + 90.0 and RunOptions().deadline(100.0) is None
