"""The command-line scripts' argparse pieces: :class:`ArgumentParser`, whose errors are one line on
stderr (``PROG: error: MESSAGE``) with exit code 2, and value types whose error names the flag."""
from __future__ import annotations

import argparse
import math
import sys


class ArgumentParser(argparse.ArgumentParser):
  """``argparse.ArgumentParser`` whose errors are one line, ``PROG: error: MESSAGE`` on stderr, and
  exit code 2: no usage dump, no traceback. Pass ``prog`` (the script's file name), so that the
  line names the script also when its ``main`` is called from another program."""

  def error(self, message: str):
    sys.stderr.write(f"{self.prog}: error: {message}\n")
    sys.exit(2)


def int_at_least(name: str, low: int, below: int | None = None):
  """An integer >= ``low`` (and < ``below`` when given: a seed must fit 32 bits)."""
  def parse(text: str) -> int:
    try:
      v = int(text)
    except ValueError:
      raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
    if v < low:
      raise argparse.ArgumentTypeError(f"{name} must be >= {low}, got {v}")
    if below is not None and v >= below:
      raise argparse.ArgumentTypeError(f"{name} must be < {below}, got {v}")
    return v
  return parse


def positive_float(name: str):
  """A finite number > 0."""
  def parse(text: str) -> float:
    try:
      v = float(text)
    except ValueError:
      v = math.nan
    if not (v > 0 and math.isfinite(v)):
      raise argparse.ArgumentTypeError(f"{name} must be a positive number, got {text!r}")
    return v
  return parse
