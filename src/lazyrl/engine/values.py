"""Values of the learner: the twin critic's min Q, SAC's soft value V and the value of next states.

Shared by the PDAM diagnostics (:mod:`lazyrl.engine.pdam`) and LAMPS-MM's value-moment model loss
(:mod:`lazyrl.engine.mm`). ``q(obs, action)`` and ``v(obs)`` are callables returning one value per
row; terminal next states (``done``) are worth 0, as in the critic's target.
"""
from __future__ import annotations

from typing import Callable, Optional

import jax
import jax.numpy as jnp

Array = jax.Array


def min_q(networks, critic_params) -> Callable:
  """``q(obs, action) -> (B,)``: min of the twin critic."""
  return lambda obs, action: networks.min_q(critic_params, obs, action)


def policy_value(q: Callable, sample: Callable, obs: Array, key: Array, num_actions: int,
                 alpha: Array | float = 0.0) -> Array:
  """Soft value V(s) = E_{a~π(s)}[Q(s, a) − α·log π(a|s)], by ``num_actions`` sampled actions.

  ``sample(obs, key) -> (action, log π)`` draws one action per row. For a deterministic policy
  pass a ``sample`` that returns the policy's action itself and log π = 0 (then V = Q(s, π(s))
  and one action suffices).
  """
  def one(k):
    a, logp = sample(obs, k)
    return q(obs, a) - alpha * logp

  return jnp.mean(jax.vmap(one)(jax.random.split(key, num_actions)), axis=0)


def soft_value(networks, actor_params, critic_params, alpha, obs, key, num_actions: int) -> Array:
  """V(s) = E_{a~π}[min Q(s, a) − α log π(a|s)] (``num_actions`` draws); deterministic: min Q(s, π(s))."""
  q = min_q(networks, critic_params)
  if networks.deterministic:
    return q(obs, networks.mean_action(actor_params, obs))
  sample = lambda o, k: networks.sample(actor_params, o, k)
  return policy_value(q, sample, obs, key, num_actions, alpha)


def next_value(v: Callable, next_obs: Array, done: Optional[Array] = None) -> Array:
  """``(1 − done)·V(s')`` (terminal next states are worth 0)."""
  value = v(next_obs)
  if done is None:
    return value
  return jnp.where(jnp.asarray(done, bool), jnp.zeros_like(value), value)


def expected_value(v: Callable, next_obs: Array, termination: Optional[Callable] = None) -> Array:
  """E_{s''}[(1 − done(s''))·V(s'')] from draws ``next_obs`` of shape ``(D, B, obs)``: ``(B,)``.

  ``D`` indexes the draws (ensemble members × samples); their plain mean is the expectation under
  the uniform mixture of the members (``random_model`` propagation picks a member uniformly).
  ``termination`` (the env's model termination function of one state) marks terminal draws.
  """
  d, b = next_obs.shape[:2]
  flat = next_obs.reshape((d * b,) + next_obs.shape[2:])
  done = None if termination is None else jax.vmap(termination)(flat)
  return jnp.mean(next_value(v, flat, done).reshape(d, b), axis=0)
