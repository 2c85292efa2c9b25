"""Test-session settings: CPU, faster XLA compiles, a persistent compilation cache, and a guard
that keeps long-lived test workers under Linux's memory-map limit.

Compiling an MJX epoch dominates the suite's time on a 2-core machine, so tests share compiled
programs (``engine_helpers`` caches them per config), XLA's backend optimisation is turned down
and XLA:CPU's older emitters are used where this jaxlib has them (``tests/xla_flags.py``).

**Memory maps.** XLA:CPU links every compiled program into the process through LLVM ORC, which
maps each of its sections separately: one tiny-config epoch program holds about 4,300 mappings
(``/proc/self/maps``; ``benchmarks/memory_maps.py``) for as long as it is alive
(llvm/llvm-project#63236). A pytest-xdist worker
that keeps every program of the files it ran passes ``vm.max_map_count`` (65530 by default) after
a dozen such programs, and the next ``mmap`` fails inside LLVM's RuntimeDyld: the worker dies with
SIGSEGV or SIGABRT in the middle of a compile or a persistent-cache write, on whichever test comes
next. :func:`_stay_under_the_memory_map_limit` drops JAX's compiled-program caches before a test
once the worker holds more than ``LAZYRL_TEST_MAP_FRACTION`` (default 0.4) of the limit; the
programs are then recompiled, or loaded from the persistent cache, when needed again.
"""
import gc
import os

from xla_flags import suite_flags

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "XLA_FLAGS" not in os.environ:  # set once in pytest's main process; xdist workers inherit it
  os.environ["XLA_FLAGS"] = suite_flags()
os.environ.setdefault("MUJOCO_GL", "disable")

import jax  # noqa: E402
import pytest  # noqa: E402

from engine_helpers import memory_maps  # noqa: E402

_cache = os.environ.get("LAZYRL_TEST_JAX_CACHE", os.path.expanduser("~/.cache/lazyrl/jax-test-cache"))
if _cache:
  jax.config.update("jax_compilation_cache_dir", _cache)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


def memory_map_limit() -> int:
  try:
    with open("/proc/sys/vm/max_map_count") as f:
      return int(f.read())
  except (OSError, ValueError):
    return 65530


_MAP_BUDGET = int(memory_map_limit() * float(os.environ.get("LAZYRL_TEST_MAP_FRACTION", "0.4")))
_MAP_LOG = os.environ.get("LAZYRL_TEST_MAP_LOG")  # a path: one line per test, maps before and after


@pytest.fixture(autouse=True)
def _stay_under_the_memory_map_limit(request):
  before = memory_maps()
  cleared = before > _MAP_BUDGET
  if cleared:
    jax.clear_caches()
    gc.collect()
  yield
  if _MAP_LOG:
    with open(_MAP_LOG, "a") as f:
      f.write(f"{os.getpid()} {request.node.nodeid} before={before} cleared={int(cleared)} "
              f"after={memory_maps()}\n")
