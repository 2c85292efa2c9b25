"""lazyrl's user cache directory, and JAX's persistent compilation cache inside it.

``cache_dir()`` holds the default exploration datasets (made on first use) and, with
:func:`enable_compilation_cache`, the compiled XLA programs of earlier runs, so that a second run of
the same config (a resume, another seed range, a rerun after a crash) skips the epoch's compile.
"""
from __future__ import annotations

import os
import pathlib

COMPILE_CACHE_ENV = "LAZYRL_COMPILE_CACHE"


def cache_dir() -> pathlib.Path:
  """``$LAZYRL_CACHE_DIR`` if set, else ``~/.cache/lazyrl``."""
  d = os.environ.get("LAZYRL_CACHE_DIR")
  return pathlib.Path(d).expanduser() if d else pathlib.Path.home() / ".cache" / "lazyrl"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> str | None:
  """Turns on JAX's persistent compilation cache and returns its directory (``None``: off).

  The directory is ``path``, else ``$LAZYRL_COMPILE_CACHE``, else ``cache_dir()/jax-compile``;
  ``"off"`` (either way) leaves the cache off. A cache that JAX already has (``jax.config``'s
  ``jax_compilation_cache_dir``, e.g. from ``JAX_COMPILATION_CACHE_DIR``) is kept as it is. Only
  programs that took at least a second to compile are stored. Entries are keyed by the program,
  the device and the jax version, so a stale entry is never used; delete the folder to free disk.
  """
  import jax  # pylint: disable=import-outside-toplevel
  chosen = os.fspath(path) if path is not None else os.environ.get(COMPILE_CACHE_ENV)
  if chosen == "off":
    return None
  current = jax.config.jax_compilation_cache_dir
  if current:
    return current
  chosen = chosen or os.fspath(cache_dir() / "jax-compile")
  jax.config.update("jax_compilation_cache_dir", chosen)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
  return chosen
