#!/usr/bin/env python
"""Figure 2 (a)-(e), the exact domains: ``lazyrl.cli.exact_domains``, the program of ``lazyrl exact``."""
import sys

from lazyrl.cli.exact_domains import main, parse_args  # noqa: F401  (parse_args: the tests read it here)

if __name__ == "__main__":
  sys.exit(main())
