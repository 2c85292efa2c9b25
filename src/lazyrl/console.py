"""The ``lazyrl`` command: the command-line programs of :mod:`lazyrl.cli` as sub-commands.

    lazyrl train --env ant --seeds 5                 # lazyrl.cli.train (scripts/train.py)
    lazyrl compare runs/a runs/b --out cmp           # lazyrl.cli.compare_runs
    lazyrl make-exploration --env ant --out ant.npz  # lazyrl.cli.make_exploration
    lazyrl exact helicopter --seeds 10 --out DIR     # lazyrl.cli.exact_domains
    lazyrl --help                                    # the commands

Each command calls its module's ``main(argv)`` with the remaining arguments, so ``lazyrl train X``
and ``python scripts/train.py X`` are one program (same flags, output and exit codes), from any
install of the package (a wheel, or ``pip install -e .``). A command's module is imported only
when it runs; ``--help`` reads the modules' docstrings without running them. An unknown command is
one line on stderr and exit code 2.
"""
from __future__ import annotations

import ast
import importlib
import importlib.metadata
import importlib.util
import sys
from typing import Callable, Sequence

# command: its module
COMMANDS: dict[str, str] = {
    "train": "lazyrl.cli.train",
    "compare": "lazyrl.cli.compare_runs",
    "make-exploration": "lazyrl.cli.make_exploration",
    "exact": "lazyrl.cli.exact_domains",
}
PROG = "lazyrl"


def summary(module: str) -> str:
  """The first line of a module's docstring, read from its file without running it."""
  path = importlib.util.find_spec(module).origin
  with open(path, encoding="utf-8") as f:
    doc = ast.get_docstring(ast.parse(f.read(), path)) or ""
  return doc.strip().splitlines()[0] if doc.strip() else ""


def usage() -> str:
  width = max(map(len, COMMANDS))
  lines = [f"usage: {PROG} COMMAND [ARGS ...]", "",
           "Lazy model-based RL (LAMPS, LAMPS-MM and their baselines) in JAX on Brax/MJX.", "",
           "commands:"]
  for name, module in COMMANDS.items():
    lines.append(f"  {name:<{width}}  {summary(module).replace('``', '')}")
  lines += ["", f"'{PROG} COMMAND --help' gives a command's flags; '{PROG} --version' the version."]
  return "\n".join(lines)


def load_main(command: str) -> Callable[[Sequence[str]], int | None]:
  """The ``main`` function of ``command``'s module."""
  return importlib.import_module(COMMANDS[command]).main


def version() -> str:
  try:
    return importlib.metadata.version("lazyrl")
  except importlib.metadata.PackageNotFoundError:
    return "unknown"


def main(argv: Sequence[str] | None = None) -> int:
  """``lazyrl COMMAND ARGS``: runs the command's ``main(ARGS)``; its exit code."""
  argv = list(sys.argv[1:] if argv is None else argv)
  choices = ", ".join(COMMANDS)
  if argv and argv[0] in ("-h", "--help", "help"):
    print(usage())
    return 0
  if argv and argv[0] == "--version":
    print(f"{PROG} {version()}")
    return 0
  if not argv or argv[0] not in COMMANDS:
    problem = "a command is required" if not argv else f"unknown command {argv[0]!r}"
    print(f"{PROG}: error: {problem}; valid choices: {choices}" + ("" if argv else f" ('{PROG} --help' for more)"),
          file=sys.stderr)
    return 2
  code = load_main(argv[0])(argv[1:])
  return 0 if code is None else code


if __name__ == "__main__":
  sys.exit(main())
