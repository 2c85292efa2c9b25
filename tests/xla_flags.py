"""XLA:CPU compile flags of the test suite (``tests/conftest.py``) and of
``benchmarks/compile_flags.py``, which measures them. Imports no JAX: the flags must be set before
XLA starts.

The fusion emitters, XLA:CPU's default code generator, compile a tiny-config init and epoch
2.2-2.3x slower than the older emitters they replaced (one core of a 2-core CPU: pointmaze 48 -> 21 s,
halfcheetah 100 -> 45 s; the epochs run as fast: benchmarks/compile_flags.py), and compiling is
most of the suite's time. The tiny configs run in milliseconds either way.
"""
import os
import subprocess
import sys

FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
OLDER_EMITTERS = "--xla_cpu_use_fusion_emitters=false"


def xla_accepts(flags: str) -> bool:
  """Whether this jaxlib's XLA starts under ``flags``: it aborts the process on a flag it does not
  know, and a later XLA may drop the older emitters' switch (tried in a subprocess)."""
  probe = "import jax.numpy as jnp; jnp.zeros(1).block_until_ready()"
  env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
  return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True).returncode == 0


def suite_flags() -> str:
  """The suite's flags: :data:`FAST_COMPILE`, with :data:`OLDER_EMITTERS` where XLA accepts them."""
  with_older = f"{FAST_COMPILE} {OLDER_EMITTERS}"
  return with_older if xla_accepts(with_older) else FAST_COMPILE
