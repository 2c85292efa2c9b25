"""The testing aid that makes one quantity of the epoch NaN (never set in real runs).

``inject_nonfinite_epoch`` (0-based; the default -1 is off) and ``inject_nonfinite_quantity`` (one of
``NONFINITE_QUANTITIES``) make that quantity NaN in every float leaf at that epoch, in every seed
or, with ``inject_nonfinite_seed=i``, in the seed at index i of the vmapped batch
(:func:`lazyrl.engine.mbrl.lamps_step_seeds` names its axis :data:`SEED_AXIS`; with seeds spread
over devices, the index within each device's seeds; a lone ``lamps_step`` is index 0).

The aid is a wrapper around the epoch's pieces, not a part of the epoch:
:func:`lazyrl.engine.mbrl.components` hands the pieces it builds (the fields ``fit``, ``rollout``
and ``train`` of :class:`lazyrl.engine.mbrl.Components`) to :func:`wrap`, which returns them
unchanged while the aid is off, so the compiled epoch then holds nothing of it. With the aid on,
:func:`wrap` replaces the one piece that makes the quantity by one that returns it NaN (:func:`inject`)
at the injected epoch, before :func:`lazyrl.engine.numerics.check` reads it; the NaN then spreads
as a real one would:

* ``model_loss`` / ``model_params``: the fit's metrics (they become the state's ``model_metrics``)
  / the fitted ensemble's parameters, at every fit of the epoch (piece ``fit``);
* ``model_predictions``: the rollout start states (piece ``rollout``): NaN inputs, NaN predictions;
* ``sac_loss`` (the metrics of :data:`lazyrl.engine.sac.UPDATE_METRICS`), ``actor_params``,
  ``critic_params`` (with the target critic), ``eval_return``: what the epoch's end check reads
  (piece ``train``, the epoch before that check): the metrics, or the networks the state carries
  into the next epoch (the evaluation and the diagnostics ran with the clean ones).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from lazyrl.engine import sac

SEED_AXIS = "seed"  # the name of the seed axis of lamps_step_seeds' vmap


def hit(config, state) -> jax.Array:
  """Whether ``config`` injects into this epoch of ``state`` (and this seed of the batch)."""
  at = state.epoch == config.inject_nonfinite_epoch
  if config.inject_nonfinite_seed < 0:
    return at
  try:
    index = jax.lax.axis_index(SEED_AXIS)
  except NameError:  # not under lamps_step_seeds' vmap: one seed, index 0
    index = 0
  return at & (index == config.inject_nonfinite_seed)


def inject(config, state, tree):
  """``tree`` with NaN in every float leaf if ``config`` injects into this epoch (and seed) of
  ``state`` (:func:`hit`), else ``tree``'s values; other leaves unchanged."""
  now = hit(config, state)
  return jax.tree.map(lambda v: jnp.where(now, jnp.nan, v) if jnp.issubdtype(v.dtype, jnp.inexact) else v,
                      tree)


def wrap(config, pieces):
  """``pieces`` (a :class:`lazyrl.engine.mbrl.Components`) with the piece that makes
  ``inject_nonfinite_quantity`` replaced by one that injects into it (module docstring); ``pieces``
  itself while the aid is off (``inject_nonfinite_epoch`` -1)."""
  if config.inject_nonfinite_epoch < 0:
    return pieces
  quantity = config.inject_nonfinite_quantity
  if quantity in ("model_loss", "model_params"):
    fit = pieces.fit

    def injected_fit(state, key):
      model, metrics = fit(state, key)
      if quantity == "model_loss":
        return model, inject(config, state, metrics)
      return model.replace(params=inject(config, state, model.params)), metrics

    return pieces._replace(fit=injected_fit)
  if quantity == "model_predictions":
    rollout = pieces.rollout

    def injected_rollout(state, model, start, key):
      return rollout(state, model, inject(config, state, start), key)

    return pieces._replace(rollout=injected_rollout)
  train = pieces.train

  def injected_train(state):
    out, metrics = train(state)
    if quantity == "sac_loss":
      return out, metrics | inject(config, state, {k: metrics[k] for k in sac.UPDATE_METRICS})
    if quantity == "eval_return":
      return out, metrics | {"eval_return": inject(config, state, metrics["eval_return"])}
    s = out.sac
    if quantity == "actor_params":
      return out.replace(sac=s.replace(actor_params=inject(config, state, s.actor_params))), metrics
    critic, target = inject(config, state, (s.critic_params, s.target_critic_params))
    return out.replace(sac=s.replace(critic_params=critic, target_critic_params=target)), metrics

  return pieces._replace(train=injected_train)
