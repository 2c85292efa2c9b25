"""The ``lazyrl`` console command (``lazyrl.console``): the scripts as sub-commands, same ``main``."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from engine_helpers import random_arrays, run_main
import lazyrl
from lazyrl import console

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMMANDS = ("train", "compare", "make-exploration", "exact")


def test_help_lists_the_commands(capsys):
  assert console.main(["--help"]) == 0
  out = capsys.readouterr().out
  for name in COMMANDS:
    assert f"\n  {name} " in out, out
  assert "Train LAMPS (or a baseline) on one env" in out  # the script's own docstring
  assert console.main(["--version"]) == 0 and capsys.readouterr().out.strip() == f"lazyrl {lazyrl.__version__}"


@pytest.mark.parametrize("argv,needle", [
    (["bogus"], "lazyrl: error: unknown command 'bogus'; valid choices: train, compare, make-exploration, exact"),
    ([], "lazyrl: error: a command is required; valid choices: train, compare, make-exploration, exact"),
])
def test_bad_command_is_one_line(argv, needle, capsys):
  code, err = run_main(console.main, argv, capsys)
  assert code == 2 and len(err) == 1 and err[0].startswith(needle), err


def test_commands_run_the_scripts_main(capsys):
  for name, file in console.COMMANDS.items():
    main = console.load_main(name)
    assert os.path.samefile(main.__code__.co_filename, os.path.join(ROOT, "scripts", file))
  # the script's own errors and exit codes come through unchanged
  code, err = run_main(console.main, ["train", "--env", "cartpole"], capsys)
  assert code == 2 and len(err) == 1 and "invalid choice: 'cartpole'" in err[0], err
  code, err = run_main(console.main, ["exact", "--help"], capsys)
  assert code == 0


def test_make_exploration_check_through_the_command(tmp_path, capsys):
  path = tmp_path / "pm.npz"
  lazyrl.save_exploration(path, random_arrays("pointmaze"), {"env": "pointmaze", "source": "test"})
  assert console.main(["make-exploration", "--env", "pointmaze", "--check", str(path)]) == 0
  assert json.loads(capsys.readouterr().out.strip())["env"] == "pointmaze"
  code, err = run_main(console.main, ["make-exploration", "--env", "hopper", "--check", str(path)], capsys)
  assert code == 2 and len(err) == 1 and "made for env 'pointmaze', not 'hopper'" in err[0], err


def test_missing_scripts_are_one_line(tmp_path, monkeypatch, capsys):
  monkeypatch.setenv(console.SCRIPTS_ENV, str(tmp_path))
  code, err = run_main(console.main, ["train", "--env", "ant"], capsys)
  assert code == 2 and len(err) == 1, err
  assert err[0].startswith("lazyrl: error: 'lazyrl train' runs scripts/train.py of lazyrl's source tree, "
                           f"which is not at {tmp_path / 'train.py'}")
  assert console.main(["--help"]) == 0
  assert f"(not found: {tmp_path / 'train.py'})" in capsys.readouterr().out
  (tmp_path / "train.py").write_text('"""A script without main."""\n')
  code, err = run_main(console.main, ["train"], capsys)
  assert code == 2 and err == [f"lazyrl: error: {tmp_path / 'train.py'} has no main(argv) function"]


def _entry_point():
  path = os.path.join(os.path.dirname(sys.executable), "lazyrl")
  if not os.path.exists(path):
    pytest.skip("the lazyrl entry point is not installed (pip install -e '.[dev]')")
  return path


def test_installed_entry_point(tmp_path):
  exe = _entry_point()
  env = dict(os.environ, JAX_PLATFORMS="cpu")
  out = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
  assert out.returncode == 0 and all(f"  {c} " in out.stdout for c in COMMANDS), out
  assert out.stderr == "", out.stderr  # a quiet start
  out = subprocess.run([exe, "trian"], capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
  assert out.returncode == 2 and out.stdout == "", out
  assert out.stderr.splitlines() == ["lazyrl: error: unknown command 'trian'; valid choices: train, compare, "
                                     "make-exploration, exact"]
  out = subprocess.run([exe, "compare", "--help"], capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
  assert out.returncode == 0 and "compare_runs.py" in out.stdout, out
  arrays = random_arrays("pointmaze")
  np.savez(tmp_path / "bad.npz", metadata=np.asarray(json.dumps({"env": "pointmaze"})),
           **dict(arrays, rewards=np.full(60, np.nan)))
  out = subprocess.run([exe, "train", "--env", "pointmaze", "--exploration", str(tmp_path / "bad.npz"),
                        "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=300, env=env,
                       cwd=tmp_path)
  assert out.returncode == 2 and len(out.stderr.splitlines()) == 1, out
  assert "'rewards' holds non-finite values" in out.stderr
