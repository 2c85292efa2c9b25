"""A quiet start: the known noise of lazyrl's third-party packages is filtered, nothing else.

``import lazyrl`` imports MuJoCo's MJX, Brax, JAXopt and TensorFlow Probability, and building an env
compiles Brax's MJCF models. Left alone they print, on every start:

* ``Failed to import warp: ...`` and ``Failed to import mujoco_warp: ...`` on stdout, from
  ``mujoco/mjx/warp/__init__.py`` when MuJoCo Warp is not installed (lazyrl does not use it);
* JAXopt's "no longer maintained" ``DeprecationWarning`` and TFP's use of the deprecated
  ``jax.core.pytype_aval_mappings`` (``DeprecationWarning``), at import;
* Brax's "not actively being maintained" ``UserWarning`` (``brax.io.mjcf``), on each env built;
* MuJoCo's ``WARNING: compiler attribute 'settotalmass' is deprecated ...`` on stderr (and into a
  ``MUJOCO_LOG.TXT`` in the working directory), when Brax's halfcheetah model is compiled.

:func:`third_party_imports` wraps lazyrl's own imports (``lazyrl/__init__.py``): during it, stdout
lines starting with the two ``Failed to import`` prefixes are dropped and every other line passes
through. :func:`install` adds the Python warning filters (each by message, category and module, so
the same package's other warnings still show) and a MuJoCo warning handler that drops the
``settotalmass`` message and writes any other MuJoCo warning to stderr as ``WARNING: <message>``
(handing it to a handler set before lazyrl's import, if there was one). lazyrl's own warnings and
errors are never filtered. ``LAZYRL_QUIET_IMPORTS=0`` turns all of it off.
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import warnings
from typing import Callable, Iterator, TextIO

# (message regex matched at the start of the message, category, module regex matched whole)
WARNING_FILTERS: tuple[tuple[str, type[Warning], str], ...] = (
    (r"Brax System, piplines and environments are not actively being maintained", UserWarning,
     r"brax\.io\.mjcf\Z"),
    (r"JAXopt is no longer maintained", DeprecationWarning, r"jaxopt\Z"),
    (r"jax\.core\.pytype_aval_mappings is deprecated", DeprecationWarning,
     r"tensorflow_probability\..*\Z"),
)
# stdout lines printed by ``mujoco/mjx/warp/__init__.py`` at import
PRINTED_LINES: tuple[str, ...] = ("Failed to import warp: ", "Failed to import mujoco_warp: ")
# MuJoCo warnings (``mju_warning``) from compiling Brax's bundled models
MUJOCO_WARNINGS: tuple[str, ...] = ("compiler attribute 'settotalmass' is deprecated",)

ENV_VAR = "LAZYRL_QUIET_IMPORTS"
_mujoco_handler_installed = False


def enabled() -> bool:
  """False when ``LAZYRL_QUIET_IMPORTS`` is ``0``, ``false``, ``no`` or ``off``."""
  return os.environ.get(ENV_VAR, "1").strip().lower() not in ("0", "false", "no", "off")


class LineFilter(io.TextIOBase):
  """A text stream that passes whole lines to ``target`` except those starting with ``drop``."""

  def __init__(self, target: TextIO, drop: tuple[str, ...]):
    super().__init__()
    self._target, self._drop, self._pending = target, drop, ""
    self.dropped: list[str] = []

  def writable(self) -> bool:
    return True

  def write(self, s: str) -> int:
    self._pending += s
    *lines, self._pending = self._pending.split("\n")
    for line in lines:
      if line.startswith(self._drop):
        self.dropped.append(line)
      else:
        self._target.write(line + "\n")
    return len(s)

  def flush(self) -> None:
    self._target.flush()

  def release(self) -> None:
    """Passes on an unfinished last line (no newline yet), unless it is one to drop."""
    if self._pending and not self._pending.startswith(self._drop):
      self._target.write(self._pending)
    self._pending = ""
    self._target.flush()

  def __getattr__(self, name):  # encoding, isatty, fileno, ... of the real stream
    return getattr(self._target, name)


def install_warning_filters() -> None:
  """Adds :data:`WARNING_FILTERS` in front of the warning filters (idempotent)."""
  for message, category, module in WARNING_FILTERS:
    warnings.filterwarnings("ignore", message=message, category=category, module=module)


def mujoco_warning_handler(previous: Callable[[str], None] | None) -> Callable[[str], None]:
  """A ``mju_user_warning`` callback dropping :data:`MUJOCO_WARNINGS`, passing the rest on."""

  def handler(message: str) -> None:
    if message.startswith(MUJOCO_WARNINGS):
      return
    if previous is not None:
      previous(message)
    else:
      sys.stderr.write(f"WARNING: {message}\n")
      sys.stderr.flush()

  handler.lazyrl_quiet = True
  return handler


def install_mujoco_handler() -> None:
  """Sets :func:`mujoco_warning_handler` as MuJoCo's warning callback (once per process)."""
  global _mujoco_handler_installed
  if _mujoco_handler_installed:
    return
  import mujoco  # pylint: disable=import-outside-toplevel
  previous = mujoco.get_mju_user_warning()
  if not getattr(previous, "lazyrl_quiet", False):
    mujoco.set_mju_user_warning(mujoco_warning_handler(previous))
  _mujoco_handler_installed = True


def install() -> None:
  """The warning filters and the MuJoCo handler; nothing when :func:`enabled` is False."""
  if enabled():
    install_warning_filters()
    install_mujoco_handler()


@contextlib.contextmanager
def third_party_imports() -> Iterator[None]:
  """Imports inside it print no :data:`PRINTED_LINES`; :func:`install` runs on entry."""
  if not enabled() or sys.stdout is None:
    yield
    return
  install_warning_filters()
  target = sys.stdout
  stream = LineFilter(target, PRINTED_LINES)
  sys.stdout = stream
  try:
    install_mujoco_handler()
    yield
  finally:
    if sys.stdout is stream:
      sys.stdout = target
    stream.release()
