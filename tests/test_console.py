"""The ``lazyrl`` console command (``lazyrl.console``): the programs of ``lazyrl.cli`` as sub-commands,
the same ``main`` as ``scripts/*.py``, and ``lazyrl train`` from a wheel installed apart from the
source tree."""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig

import jax
import numpy as np
import pytest

from engine_helpers import TINY, random_arrays, run_main, set_args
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


def _script(name):
  spec = importlib.util.spec_from_file_location(f"console_script_{name}", os.path.join(ROOT, "scripts", f"{name}.py"))
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def test_commands_run_the_package_programs_as_the_scripts_do(capsys):
  for name, module in console.COMMANDS.items():
    main = console.load_main(name)
    assert main.__module__ == module and module.startswith("lazyrl.cli.")
    assert _script(module.rsplit(".", 1)[1]).main is main  # scripts/X.py is the same program
  # the program's own errors and exit codes come through unchanged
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


@pytest.mark.wheel
def test_lazyrl_train_from_a_wheel(tmp_path):
  """``lazyrl train`` of a wheel installed apart from the source tree: the wheel is built from a
  copy of the sources (no network: this environment's setuptools, no build isolation) and
  installed without its dependencies into a fresh venv, which finds them through ``PYTHONPATH``
  (this environment's site-packages, where lazyrl is at most an editable link to the source tree,
  which ``PYTHONPATH`` does not follow). The run trains one epoch on the dataset rolled out from
  the expert shipped in the wheel. ``-m "not wheel"`` skips it."""
  src = tmp_path / "src-copy"  # what the wheel is built from: setuptools writes build/ beside it
  shutil.copytree(os.path.join(ROOT, "src"), src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
  for name in ("pyproject.toml", "README.md"):
    shutil.copy(os.path.join(ROOT, name), src / name)
  pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
  built = subprocess.run(pip + ["wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", str(tmp_path / "dist"),
                                str(src)], capture_output=True, text=True, timeout=600)
  assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
  wheel, = (tmp_path / "dist").glob("lazyrl-*.whl")
  venv = tmp_path / "venv"
  subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
  python = venv / "bin" / "python"
  installed = subprocess.run(pip + ["--python", str(python), "install", "--no-deps", "--no-index", str(wheel)],
                             capture_output=True, text=True, timeout=600)
  assert installed.returncode == 0, installed.stdout[-3000:] + installed.stderr[-3000:]

  env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
  env.update(PYTHONPATH=os.pathsep.join(dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))),
             JAX_PLATFORMS="cpu")
  cache = jax.config.jax_compilation_cache_dir
  if cache:  # programs compiled by earlier runs of this test
    env.update(JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="2")
  where = subprocess.run([str(python), "-c", "import lazyrl; print(lazyrl.__file__)"], capture_output=True,
                         text=True, timeout=300, env=env, cwd=tmp_path)
  assert where.returncode == 0, where.stderr[-3000:]
  assert where.stdout.strip().startswith(str(venv) + os.sep), where.stdout  # not the source tree
  out = tmp_path / "run"
  run = subprocess.run([str(venv / "bin" / "lazyrl"), "train", "--env", "inverted_pendulum", "--epochs", "1",
                        "--seeds", "1", "--no-progress", "--out", str(out)] + set_args(TINY),
                       capture_output=True, text=True, timeout=1200, env=env, cwd=tmp_path)
  assert run.returncode == 0, run.stderr[-3000:]
  assert run.stderr.splitlines()[-1] == f"done: {out / 'metrics.csv'}"
  assert [r.split(",")[:2] for r in (out / "metrics.csv").read_text().splitlines()[1:]] == [["0", "0"]]
