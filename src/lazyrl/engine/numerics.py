"""NaN / inf inside the compiled epoch (``check_finite``), and the testing aid that causes them.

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
(with the target critic), ``eval_return``.

Testing aid (never set in real runs): ``inject_nonfinite_epoch`` / ``inject_nonfinite_quantity``
make one quantity NaN at one epoch (:func:`inject`, through :func:`check`), in every seed or, with
``inject_nonfinite_seed=i``, in the seed at index i of the vmapped batch
(:func:`lazyrl.engine.mbrl.lamps_step_seeds` names its axis :data:`SEED_AXIS`; with seeds spread
over devices, the index within each device's seeds; a lone ``lamps_step`` is index 0); the
default epoch -1 adds nothing to the compiled program. The fitted ensemble and, for ``model_predictions``, the
rollout start states get theirs before the rollouts use them, so NaN inputs give NaN predictions.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from lazyrl.config import NONFINITE_QUANTITIES
from lazyrl.util.jax_utils import all_finite

SEED_AXIS = "seed"  # the name of the seed axis of lamps_step_seeds' vmap


def fault_names(mask: int, first: bool = False) -> list[str]:
  """The quantities set in a ``nonfinite`` metric value (``first``: those found first)."""
  bits = int(mask) >> 8 if first else int(mask)
  return [q for i, q in enumerate(NONFINITE_QUANTITIES) if bits & (1 << i)]


def inject(config, state, quantity: str, tree):
  """Testing aid: ``tree`` with NaN in every float leaf if ``config`` injects ``quantity`` into this
  epoch of ``state`` (``inject_nonfinite_quantity`` at ``inject_nonfinite_epoch``, in the seed
  ``inject_nonfinite_seed`` or, -1, every seed), else ``tree``.

  With the default epoch -1, or another quantity, this returns ``tree`` itself and adds nothing
  to the compiled program. Idempotent (NaN stays NaN), so :func:`check` may see a quantity again.
  """
  if config.inject_nonfinite_epoch < 0 or config.inject_nonfinite_quantity != quantity:
    return tree
  hit = state.epoch == config.inject_nonfinite_epoch
  if config.inject_nonfinite_seed >= 0:
    try:
      index = jax.lax.axis_index(SEED_AXIS)
    except NameError:  # not under lamps_step_seeds' vmap: one seed, index 0
      index = 0
    hit = hit & (index == config.inject_nonfinite_seed)
  return jax.tree.map(lambda v: jnp.where(hit, jnp.nan, v) if jnp.issubdtype(v.dtype, jnp.inexact) else v,
                      tree)


def _ok(tree) -> jax.Array:
  """Its float leaves are finite and its bool leaves (flags computed where the values were) true."""
  flags = [jnp.all(v) for v in jax.tree.leaves(tree) if jnp.asarray(v).dtype == jnp.bool_]
  return all_finite(tree) & jnp.all(jnp.stack(flags)) if flags else all_finite(tree)


def _record(faults: jax.Array, bits: jax.Array) -> jax.Array:
  """``faults`` with ``bits`` added (low byte: every quantity seen so far); the bits of the first
  check that found any are also kept, shifted by 8, so a cascade's origin stays known."""
  first = jnp.where((faults & 0xFF) == 0, bits, 0)
  return faults | bits | (first << 8)


def check(config, state, **quantities):
  """Records which of ``quantities`` hold NaN / inf; returns ``(state, quantities)``.

  Each keyword is a name of ``NONFINITE_QUANTITIES`` and its value a pytree: first the testing
  aid's NaN goes into its float leaves (:func:`inject`), then it is at fault if a float leaf is not
  finite or a bool leaf (a flag computed where the values were, e.g. the rollouts'
  ``predictions_ok``) is false. The faults of one call are recorded together, so they count as
  found at once. Returns the state with ``faults`` and ``finite`` updated (unchanged without
  ``check_finite``) and the quantities as the testing aid left them.
  """
  unknown = set(quantities) - set(NONFINITE_QUANTITIES)
  if unknown:
    raise ValueError(f"unknown quantities {sorted(unknown)}; valid: {NONFINITE_QUANTITIES}")
  quantities = {q: inject(config, state, q, tree) for q, tree in quantities.items()}
  if not config.check_finite:
    return state, quantities
  bits = jnp.int32(0)
  for q, tree in quantities.items():
    bits = bits | jnp.where(_ok(tree), 0, 1 << NONFINITE_QUANTITIES.index(q)).astype(jnp.int32)
  faults = _record(state.faults, bits)
  return state.replace(faults=faults, finite=faults == 0), quantities
