"""The traced programs of earlier processes: the init and the epoch kept as ``jax.export`` modules.

JAX's persistent compilation cache (:mod:`lazyrl.util.cache`) skips XLA's compile on a second run
of the same config, but not the tracing in Python that comes before it (the epoch of a hopper run
takes longer to trace than its cached compile takes to load). With a directory set
(:func:`set_directory`; :func:`lazyrl.util.cache.enable_compilation_cache` sets
``<compile cache>/lazyrl-programs``), the first process of a config exports its init and epoch
(``jax.export``: the lowered StableHLO with its argument and result trees) to a file, and every
process runs them through ``Exported.call``, so that a later one skips the tracing: both run the
same module, so a run's numbers do not depend on whether its programs came from the file.

A file is named by a hash of what the program depends on: the kind, the config, the argument
shapes and dtypes and tree, the jax and jaxlib versions, the backend and its device kind, and
the library's source. A stale file is never used; one that cannot be read is replaced. Delete the
folder to free disk.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import pathlib
import pickle
import re
import sys
import threading
from typing import Any, Callable

import jax
from jax import export

FOLDER = "lazyrl-programs"  # the programs' folder inside the compilation cache's directory
_STATE: dict[str, Any] = {"dir": None}
_LOCK = threading.Lock()
_LOADED: dict[str, tuple[export.Exported, Callable]] = {}


def set_directory(path: str | os.PathLike | None) -> None:
  """Keeps the programs in ``path`` (None: off, every process traces its own)."""
  _STATE["dir"] = None if path is None else os.fspath(path)


def directory() -> str | None:
  return _STATE["dir"]


@functools.lru_cache(maxsize=1)
def source_hash() -> str:
  """A hash of every ``.py`` file of the lazyrl package (a program depends on all of them)."""
  root = pathlib.Path(__file__).resolve().parents[1]
  h = hashlib.sha256()
  for p in sorted(root.rglob("*.py")):
    h.update(str(p.relative_to(root)).encode())
    h.update(p.read_bytes())
  return h.hexdigest()


def entry_name(kind: str, config, args) -> str:
  """The file name of the program ``kind`` of ``config`` for arguments shaped like ``args``."""
  import jaxlib  # pylint: disable=import-outside-toplevel
  leaves, tree = jax.tree.flatten(args)
  dev = jax.devices()[0]
  # the tree's text without object addresses (MJX's model holds numpy arrays as static fields)
  spec = dict(kind=kind, config=config.to_dict(), tree=re.sub(r" at 0x[0-9a-fA-F]+", "", str(tree)),
              leaves=[(tuple(x.shape), str(x.dtype)) for x in leaves],
              jax=jax.__version__, jaxlib=jaxlib.__version__, platform=dev.platform,
              device=dev.device_kind, source=source_hash())
  digest = hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:32]
  return f"{kind}-{config.env}-{config.algo}-{digest}.exported"


def _read(path: str) -> export.Exported | None:
  try:
    with open(path, "rb") as f:
      got = pickle.load(f)
  except Exception:  # pylint: disable=broad-except  # none yet, or a damaged or foreign file: export again
    return None
  return got if isinstance(got, export.Exported) else None


def _write(path: str, exported: export.Exported) -> None:
  """Atomically (a crash leaves the old file or none, never half of one). A file that cannot be
  written (a read-only folder, a full disk) costs the next process its tracing, nothing else: one
  line on stderr."""
  tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
  try:
    blob = pickle.dumps(dataclasses.replace(exported, _get_vjp=None))  # no VJP: never differentiated
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(tmp, "wb") as f:
      f.write(blob)
    os.replace(tmp, path)
  except (OSError, TypeError, AttributeError, pickle.PicklingError) as e:
    print(f"lazyrl: the traced program was not kept in {os.path.dirname(path)} ({type(e).__name__}: {e}); "
          f"the next process traces it again", file=sys.stderr, flush=True)
    with contextlib.suppress(OSError):
      os.remove(tmp)


def program(kind: str, config, fn: Callable, args, donate: tuple[int, ...] = ()) -> tuple[export.Exported, Callable]:
  """``(exported, call)`` of ``fn(*args)``: read from the directory, else traced, exported and
  written there; ``call`` is ``jax.jit(exported.call)`` with ``donate`` donated, one per file and
  process. ``args`` may be arrays or ``jax.ShapeDtypeStruct`` s."""
  path = os.path.join(directory(), entry_name(kind, config, args))
  with _LOCK:
    if path in _LOADED:
      return _LOADED[path]
  exported = _read(path)
  if exported is None:
    exported = export.export(jax.jit(fn))(*args)
    _write(path, exported)
  got = (exported, jax.jit(exported.call, donate_argnums=donate))
  with _LOCK:
    return _LOADED.setdefault(path, got)


def result_shapes(exported: export.Exported):
  """The results of ``exported`` as a tree of ``jax.ShapeDtypeStruct`` (what ``jax.eval_shape`` gives)."""
  return jax.tree.unflatten(exported.out_tree, [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in exported.out_avals])
