"""Branched model rollouts (MBPO; docs/algorithm.md §1.5 step 4c) and the rollout-length schedule (docs/algorithm.md §1.2)."""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from lazyrl.config import rollout_length_at
from lazyrl.engine import replay
from lazyrl.engine.model_fit import ModelState


def rollout_length(config, epoch: jax.Array) -> jax.Array:
  """The rollout length of a traced epoch (int32): :func:`lazyrl.config.rollout_length_at` with
  ``jax.numpy``, the formula :meth:`lazyrl.config.Config.rollout_length` uses on the host."""
  return rollout_length_at(config.rollout_schedule, epoch, jnp)


def branched_rollout(model: ModelState, policy_sample: Callable, termination: Callable,
                     start_obs: jax.Array, length: jax.Array, buffer: replay.Ring, key: jax.Array,
                     with_finite: bool = False):
  """Rolls ``start_obs`` forward ``length`` steps in the model (:meth:`ModelState.sample`) and
  stores every transition.

  ``policy_sample(obs, key) -> (action, log π)`` acts stochastically. The step on which a rollout
  first terminates is still stored (with ``done``); later steps of that rollout are not. Returns
  the buffer, or with ``with_finite`` ``(buffer, ok)``: ``ok`` is false iff a stored prediction
  (next observation or reward) is NaN or inf (``check_finite``).
  """

  def step(i, carry):
    obs, terminated, buf, key, ok = carry
    key, k_act, k_model = jax.random.split(key, 3)
    action, _ = policy_sample(obs, k_act)
    next_obs, reward = model.sample(obs, action, k_model)
    done = jax.vmap(termination)(next_obs)
    buf = replay.add_batch(buf, dict(obs=obs, action=action, reward=reward, next_obs=next_obs,
                                     done=done), mask=~terminated)
    if with_finite:
      stored = jnp.isfinite(reward) & jnp.all(jnp.isfinite(next_obs), axis=-1)
      ok = ok & jnp.all(stored | terminated)
    return next_obs, terminated | done, buf, key, ok

  init = (start_obs, jnp.zeros(start_obs.shape[:1], bool), buffer, key, jnp.bool_(True))
  _, _, buf, _, ok = jax.lax.fori_loop(0, length, step, init)
  return (buf, ok) if with_finite else buf
