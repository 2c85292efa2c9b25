#!/usr/bin/env python
"""Make an exploration dataset ν: ``lazyrl.cli.make_exploration``, the program of
``lazyrl make-exploration``. Run from a source checkout without an install, it imports lazyrl from
the checkout's ``src/``."""
import importlib.util
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if importlib.util.find_spec("lazyrl") is None and os.path.isdir(os.path.join(ROOT, "src", "lazyrl")):
  sys.path.insert(0, os.path.join(ROOT, "src"))

from lazyrl.cli.make_exploration import main  # noqa: E402

if __name__ == "__main__":
  sys.exit(main())
