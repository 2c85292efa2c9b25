#!/usr/bin/env python
"""Train LAMPS (or a baseline) on one env: ``lazyrl.cli.train``, the program of ``lazyrl train``."""
import sys

from lazyrl.cli.train import main

if __name__ == "__main__":
  sys.exit(main())
