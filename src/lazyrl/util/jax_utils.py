"""Small control-flow helpers for code that is jitted and vmapped over seeds."""
from __future__ import annotations

import contextlib
import functools
from typing import Callable, TypeVar

import jax
import jax.numpy as jnp

T = TypeVar("T")


def maybe(pred: jax.Array, fn: Callable[[T], T], x: T) -> T:
  """``fn(x)`` if ``pred`` else ``x``, running ``fn`` only when some batch element needs it.

  ``lax.cond`` with a predicate that is batched by ``vmap`` turns into a ``select`` that always
  runs both branches; a one-trip ``while_loop`` instead runs its body iff any element's predicate
  holds (and keeps the others unchanged). The engine's branches (model fits, SAC update blocks)
  fire on the same steps for every seed, so this costs nothing beyond the work that is due.
  """
  def body(carry):
    _, value = carry
    return jnp.bool_(False), fn(value)

  return jax.lax.while_loop(lambda c: c[0], body, (jnp.asarray(pred, bool), x))[1]


def tree_where(pred: jax.Array, on_true: T, on_false: T) -> T:
  """``jnp.where(pred, a, b)`` leaf by leaf over two pytrees of one structure."""
  return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def strong(tree: T) -> T:
  """Removes weak types (e.g. Brax's Python-float metrics) so scan carries keep one signature."""
  return jax.tree.map(lambda v: jax.lax.convert_element_type(v, jnp.asarray(v).dtype), tree)


def all_finite(tree) -> jax.Array:
  """Every float leaf of ``tree`` is finite (other leaves are ignored)."""
  leaves = [jnp.all(jnp.isfinite(v)) for v in jax.tree.leaves(tree)
            if jnp.issubdtype(jnp.asarray(v).dtype, jnp.inexact)]
  return jnp.all(jnp.stack(leaves)) if leaves else jnp.bool_(True)


# Config.matmul_precision -> jax.default_matmul_precision; "default" keeps JAX's own setting, which
# computes float32 matmuls in TF32 on NVIDIA GPUs from Ampere on and in float32 on the CPU (and
# follows JAX_DEFAULT_MATMUL_PRECISION where that is set). "bfloat16" rounds both operands to bf16
# and accumulates in float32 (XLA's BF16_BF16_F32 dot algorithm): JAX's own name "bfloat16" is its
# DEFAULT precision, i.e. TF32 on such GPUs, the same program as "default".
MATMUL_PRECISIONS = ("default", "float32", "tensorfloat32", "bfloat16")
_JAX_PRECISION = {"float32": "float32", "tensorfloat32": "tensorfloat32", "bfloat16": "BF16_BF16_F32"}


def matmul_precision(config):
  """The context in which ``config``'s computations are traced: its ``matmul_precision``."""
  p = config.matmul_precision
  return contextlib.nullcontext() if p == "default" else jax.default_matmul_precision(_JAX_PRECISION[p])


def at_config_precision(fn: Callable) -> Callable:
  """Decorates ``fn(config, ...)`` so that it is traced under :func:`matmul_precision` of ``config``."""
  @functools.wraps(fn)
  def wrapped(config, *args, **kwargs):
    with matmul_precision(config):
      return fn(config, *args, **kwargs)

  return wrapped
