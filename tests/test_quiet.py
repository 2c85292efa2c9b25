"""A quiet start (``lazyrl.util.quiet``): ``import lazyrl`` and building an env print nothing, while
lazyrl's own warnings and errors, and the third-party packages' other warnings, still show."""
from __future__ import annotations

import io
import os
import subprocess
import sys
import warnings

import pytest

from lazyrl.util import quiet


def _python(code: str, cwd, *flags: str, **env) -> subprocess.CompletedProcess:
  return subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True, timeout=600, cwd=cwd,
                        env=dict(os.environ, JAX_PLATFORMS="cpu", **env))


def _warp_installed() -> bool:
  r = subprocess.run([sys.executable, "-c", "import importlib.util as u; print(u.find_spec('warp') is not None)"],
                     capture_output=True, text=True, timeout=60)
  return r.stdout.strip() == "True"


def test_import_prints_nothing(tmp_path):
  out = _python("import lazyrl", tmp_path, "-W", "default")  # DeprecationWarnings shown too
  assert out.returncode == 0, out.stderr
  assert out.stdout == "" and out.stderr == "", (out.stdout, out.stderr)


def test_the_noise_is_there_without_the_filter(tmp_path):
  """What is filtered is real: with LAZYRL_QUIET_IMPORTS=0 it comes back."""
  out = _python("import lazyrl", tmp_path, "-W", "default", LAZYRL_QUIET_IMPORTS="0")
  assert out.returncode == 0, out.stderr
  if not _warp_installed():
    assert "Failed to import warp: " in out.stdout
  assert "JAXopt is no longer maintained" in out.stderr


def test_building_an_env_prints_nothing(tmp_path):
  """halfcheetah's MJCF sets ``settotalmass`` (MuJoCo's warning) and Brax warns on every model load."""
  out = _python("import lazyrl; lazyrl.make_env('halfcheetah'); lazyrl.make_env('hopper')", tmp_path, "-W", "default")
  assert out.returncode == 0, out.stderr
  assert out.stdout == "" and out.stderr == "", (out.stdout, out.stderr)
  assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # MuJoCo's default handler would write it here


def test_other_warnings_and_errors_still_show(tmp_path):
  code = "\n".join([
      "import warnings, lazyrl, mujoco",
      "warnings.warn_explicit('a lazyrl warning', UserWarning, 'runner.py', 1, module='lazyrl.run.runner')",
      "warnings.warn_explicit('another Brax warning', UserWarning, 'mjcf.py', 1, module='brax.io.mjcf')",
      "warnings.warn_explicit('another JAXopt warning', DeprecationWarning, 'x.py', 1, module='jaxopt')",
      "print('Failed to import something else: kept')",
      "mujoco.get_mju_user_warning()('another MuJoCo warning')",
      "lazyrl.make_config('cartpole')",
  ])
  out = _python(code, tmp_path, "-W", "default")
  assert out.returncode == 1
  for needle in ("UserWarning: a lazyrl warning", "UserWarning: another Brax warning",
                 "DeprecationWarning: another JAXopt warning", "WARNING: another MuJoCo warning",
                 "lazyrl.errors.LazyRLError: unknown env 'cartpole'"):
    assert needle in out.stderr, (needle, out.stderr)
  assert out.stdout == "Failed to import something else: kept\n"


def test_line_filter_drops_only_the_known_lines():
  target = io.StringIO()
  f = quiet.LineFilter(target, quiet.PRINTED_LINES)
  print("Failed to import warp:", "No module named 'warp'", file=f)  # print writes in pieces
  f.write("kept 1\nFailed to import mujoco_warp: x\nkept 2\nFailed to import warp")
  assert target.getvalue() == "kept 1\nkept 2\n"
  f.release()  # an unfinished line is passed on unless it starts like one to drop (this lacks ": ")
  assert target.getvalue() == "kept 1\nkept 2\nFailed to import warp"
  assert f.dropped == ["Failed to import warp: No module named 'warp'", "Failed to import mujoco_warp: x"]


def test_context_restores_stdout_and_passes_other_output(capsys):
  before = sys.stdout
  with quiet.third_party_imports():
    print("Failed to import warp: gone")
    print("a line of mine")
  assert sys.stdout is before
  assert capsys.readouterr().out == "a line of mine\n"
  with pytest.raises(RuntimeError):
    with quiet.third_party_imports():
      raise RuntimeError("boom")
  assert sys.stdout is before


def test_mujoco_handler_chains_to_an_earlier_one(capsys):
  seen = []
  handler = quiet.mujoco_warning_handler(seen.append)
  handler("compiler attribute 'settotalmass' is deprecated and will be removed")
  handler("Nan, Inf or huge value in QACC")
  assert seen == ["Nan, Inf or huge value in QACC"]
  quiet.mujoco_warning_handler(None)("something else")
  assert capsys.readouterr().err == "WARNING: something else\n"


def test_warning_filters_are_narrow():
  with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    quiet.install_warning_filters()
    warnings.warn_explicit("Brax System, piplines and environments are not actively being maintained.",
                           UserWarning, "mjcf.py", 1, module="brax.io.mjcf")
    warnings.warn_explicit("Brax System, piplines and environments are not actively being maintained.",
                           UserWarning, "mine.py", 1, module="lazyrl.envs.locomotion")
    warnings.warn_explicit("JAXopt is no longer maintained.", DeprecationWarning, "x.py", 1, module="jaxopt")
    warnings.warn_explicit("JAXopt is no longer maintained.", UserWarning, "x.py", 1, module="jaxopt")
  assert [(str(w.message)[:5], w.category) for w in caught] == [("Brax ", UserWarning), ("JAXop", UserWarning)]
