"""The package version (one place; ``lazyrl.__version__`` and the run records read it)."""
__version__ = "0.1.0"
