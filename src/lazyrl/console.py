"""The ``lazyrl`` command: the repository's scripts as sub-commands.

    lazyrl train --env ant --seeds 5                 # scripts/train.py
    lazyrl compare runs/a runs/b --out cmp           # scripts/compare_runs.py
    lazyrl make-exploration --env ant --out ant.npz  # scripts/make_exploration.py
    lazyrl exact helicopter --seeds 10 --out DIR     # scripts/exact_domains.py
    lazyrl --help                                    # the commands

Each command calls its script's ``main(argv)`` with the remaining arguments, so ``lazyrl train X``
and ``python scripts/train.py X`` are one program (same flags, output and exit codes). The scripts
are loaded by path from the ``scripts/`` folder of the source tree lazyrl is installed from
(``pip install -e .``), or from ``$LAZYRL_SCRIPTS_DIR``. An unknown command, or a script that is
not there, is one line on stderr and exit code 2.

This module imports nothing of lazyrl itself (the scripts do), so it sits outside the package's
layers.
"""
from __future__ import annotations

import ast
import importlib.metadata
import importlib.util
import os
import sys
from typing import Callable, Sequence

# command: its script in scripts/
COMMANDS: dict[str, str] = {
    "train": "train.py",
    "compare": "compare_runs.py",
    "make-exploration": "make_exploration.py",
    "exact": "exact_domains.py",
}
SCRIPTS_ENV = "LAZYRL_SCRIPTS_DIR"
PROG = "lazyrl"


def scripts_dir() -> str:
  """``$LAZYRL_SCRIPTS_DIR``, else ``scripts/`` beside ``src/`` of this source tree."""
  env = os.environ.get(SCRIPTS_ENV)
  if env:
    return env
  src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # .../src
  return os.path.join(os.path.dirname(src), "scripts")


def script_path(command: str) -> str:
  return os.path.join(scripts_dir(), COMMANDS[command])


def summary(path: str) -> str:
  """The first line of a script's docstring (read without running it), or why there is none."""
  try:
    with open(path, encoding="utf-8") as f:
      doc = ast.get_docstring(ast.parse(f.read(), path)) or ""
  except (OSError, SyntaxError, UnicodeDecodeError):
    return f"(not found: {path})"
  return doc.strip().splitlines()[0] if doc.strip() else ""


def usage() -> str:
  width = max(map(len, COMMANDS))
  lines = [f"usage: {PROG} COMMAND [ARGS ...]", "",
           "Lazy model-based RL (LAMPS, LAMPS-MM and their baselines) in JAX on Brax/MJX.", "",
           "commands:"]
  for name in COMMANDS:
    lines.append(f"  {name:<{width}}  {summary(script_path(name)).replace('``', '')}")
  lines += ["", f"Each runs its script ({', '.join(COMMANDS.values())}) in {scripts_dir()}.",
            f"'{PROG} COMMAND --help' gives a command's flags; '{PROG} --version' the version."]
  return "\n".join(lines)


class ConsoleError(Exception):
  """A one-line message for stderr (exit code 2)."""


def load_main(command: str) -> Callable[[Sequence[str]], int | None]:
  """The ``main`` function of ``command``'s script, loaded by path."""
  path = script_path(command)
  if not os.path.isfile(path):
    raise ConsoleError(
        f"'{PROG} {command}' runs scripts/{COMMANDS[command]} of lazyrl's source tree, which is not at "
        f"{path}; install lazyrl from a source checkout (pip install -e .) or set {SCRIPTS_ENV}")
  name = "lazyrl_script_" + COMMANDS[command][:-3]
  spec = importlib.util.spec_from_file_location(name, path)
  module = importlib.util.module_from_spec(spec)
  sys.modules[name] = module  # dataclasses and pickling look the module up by name
  try:
    spec.loader.exec_module(module)
  except BaseException:
    sys.modules.pop(name, None)
    raise
  main = getattr(module, "main", None)
  if not callable(main):
    raise ConsoleError(f"{path} has no main(argv) function")
  return main


def version() -> str:
  try:
    return importlib.metadata.version("lazyrl")
  except importlib.metadata.PackageNotFoundError:
    return "unknown"


def main(argv: Sequence[str] | None = None) -> int:
  """``lazyrl COMMAND ARGS``: runs the command's script ``main(ARGS)``; its exit code."""
  argv = list(sys.argv[1:] if argv is None else argv)
  choices = ", ".join(COMMANDS)
  if argv and argv[0] in ("-h", "--help", "help"):
    print(usage())
    return 0
  if argv and argv[0] == "--version":
    print(f"{PROG} {version()}")
    return 0
  try:
    if not argv:
      raise ConsoleError(f"a command is required; valid choices: {choices} ('{PROG} --help' for more)")
    if argv[0] not in COMMANDS:
      raise ConsoleError(f"unknown command {argv[0]!r}; valid choices: {choices}")
    script_main = load_main(argv[0])
  except ConsoleError as e:
    print(f"{PROG}: error: {e}", file=sys.stderr)
    return 2
  code = script_main(argv[1:])
  return 0 if code is None else code


if __name__ == "__main__":
  sys.exit(main())
