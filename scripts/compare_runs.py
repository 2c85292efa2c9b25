#!/usr/bin/env python
"""Side-by-side summary of several train.py runs: ``lazyrl.cli.compare_runs``, the program of
``lazyrl compare``."""
import sys

from lazyrl.cli.compare_runs import main

if __name__ == "__main__":
  sys.exit(main())
