"""NaN / inf inside the compiled epoch (``check_finite``): the check, and the fault mask it keeps.

The epoch checks the quantities of ``NONFINITE_QUANTITIES`` where they are made: the model fit and
its rollouts (``model_loss``, ``model_params``, ``model_predictions``), then the epoch's end
(``sac_loss``, ``actor_params``, ``critic_params``, ``eval_return``). ``TrainingState.faults``
(int32), logged as the ``nonfinite`` metric, keeps bit i once ``NONFINITE_QUANTITIES[i]`` held a
NaN or inf, and bit 8 + i for the quantities of the first check that found any: a NaN spreads
within the epoch (predictions → rollouts → networks → real actions → model data), so the first
ones name its origin. :func:`fault_names` decodes the mask; there is no host callback.

What :func:`lazyrl.engine.mbrl.lamps_step` passes as each quantity: ``model_loss`` the fit's
metrics (losses, scores, epochs), ``model_params`` the fitted ensemble, ``model_predictions`` the
rollouts' flag that every stored next observation and reward is finite, ``sac_loss`` the epoch's
mean SAC losses, entropy and batch reward with the final α, ``actor_params``, ``critic_params``
(with the target critic), ``eval_return``. :func:`check` only reads them. The testing aid that
makes one of them NaN is :mod:`lazyrl.engine.faults`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from lazyrl.config import NONFINITE_QUANTITIES
from lazyrl.util.jax_utils import all_finite


def fault_names(mask: int, first: bool = False) -> list[str]:
  """The quantities set in a ``nonfinite`` metric value (``first``: those found first)."""
  bits = int(mask) >> 8 if first else int(mask)
  return [q for i, q in enumerate(NONFINITE_QUANTITIES) if bits & (1 << i)]


def _ok(tree) -> jax.Array:
  """Its float leaves are finite and its bool leaves (flags computed where the values were) true."""
  flags = [jnp.all(v) for v in jax.tree.leaves(tree) if jnp.asarray(v).dtype == jnp.bool_]
  return all_finite(tree) & jnp.all(jnp.stack(flags)) if flags else all_finite(tree)


def _record(faults: jax.Array, bits: jax.Array) -> jax.Array:
  """``faults`` with ``bits`` added (low byte: every quantity seen so far); the bits of the first
  check that found any are also kept, shifted by 8, so a cascade's origin stays known."""
  first = jnp.where((faults & 0xFF) == 0, bits, 0)
  return faults | bits | (first << 8)


def check(config, state, **quantities) -> tuple[jax.Array, jax.Array]:
  """Which of ``quantities`` hold NaN / inf: returns the state's ``(faults, finite)`` with them recorded.

  Each keyword is a name of ``NONFINITE_QUANTITIES`` and its value a pytree, at fault if a float
  leaf is not finite or a bool leaf (a flag computed where the values were, e.g. the rollouts'
  ``predictions_ok``) is false. The faults of one call are recorded together, so they count as
  found at once. Without ``check_finite``: ``state.faults`` and ``state.finite`` as they are.
  """
  unknown = set(quantities) - set(NONFINITE_QUANTITIES)
  if unknown:
    raise ValueError(f"unknown quantities {sorted(unknown)}; valid: {NONFINITE_QUANTITIES}")
  if not config.check_finite:
    return state.faults, state.finite
  bits = jnp.int32(0)
  for q, tree in quantities.items():
    bits = bits | jnp.where(_ok(tree), 0, 1 << NONFINITE_QUANTITIES.index(q)).astype(jnp.int32)
  faults = _record(state.faults, bits)
  return faults, faults == 0
