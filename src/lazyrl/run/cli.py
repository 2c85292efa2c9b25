"""argparse value types shared by the command-line scripts: the error names the flag, and the
script's parser turns it into one line on stderr with exit code 2."""
from __future__ import annotations

import argparse
import math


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
