"""The three terms of the PDAM decomposition (paper Lemma 4.1) as small pure estimators.

Paper (cost notation, exact form before bounding; see :mod:`lazyrl.finite_mdp`): for a learned
policy π̂, a comparator π' (whose state-action distribution is the exploration data ν) and a model
M̂, with V̂ = V^π̂_M̂ and Q̂ = Q^π̂_M̂,

    J_c(π̂) − J_c(π') = 1/(1−γ)·E_ν[V̂_c(s) − Q̂_c(s, a)]
                      + γ/(1−γ)·E_ν[Δ_c(s, a)] − γ/(1−γ)·E_{d^π̂}[Δ_c(s, a)],
    Δ_c = E_{s''~M̂(s,a)} V̂_c(s'') − E_{s'~M*(s,a)} V̂_c(s').

lazyrl maximises reward (r = −c, V = −V_c, Q = −Q_c). Each term below is written with the sign
that keeps its meaning in reward terms:

* ``disadvantage`` = E_{(s,a)~ν}[Q(s, a) − V(s)]: how much better the exploration actions are than
  the learned policy, by the learned critic (> 0: π̂ is worse than ν's actions). It equals the
  paper's E_ν[V̂_c − Q̂_c] exactly (the sign flip of V and Q cancels).
* ``gap_policy`` = E_{(s,a,s')~d^π̂}[V(s') − E_{s''~M̂(s,a)} V(s'')]: real next states' value minus
  the model's, on the learner's own data (> 0: the model is pessimistic there).
* ``gap_exploration`` = E_{(s,a,s')~ν}[E_{s''~M̂(s,a)} V(s'') − V(s')]: the model's next-state value
  minus the real one, on ν (> 0: the model is optimistic there).

In these terms the identity reads (see :func:`regret`)

    J(π') − J(π̂) = [disadvantage − γ·(gap_policy + gap_exploration)] / (1 − γ),

i.e. the reward regret of π̂ against the comparator; the paper's second term is
−γ/(1−γ)·gap_exploration and its third −γ/(1−γ)·gap_policy. The identity is exact when V, Q and
the model expectations are exact, the model and the real world share the reward, and the batches
are drawn from the discounted occupancies (``tests/test_pdam.py`` checks it on finite MDPs). In
deep training the critic only approximates V^π̂_M̂ (soft, with the entropy bonus), the model's
reward is learned (a reward-error term is not estimated) and the buffers are not discounted
occupancies, so the three logged terms are diagnostics, not an exact decomposition.

Every estimator takes callables (``q(obs, action)``, ``v(obs)``, ``model_value(obs, action)`` =
E_{s''~M̂(s,a)}[V(s'')]) and a batch, and an optional per-row ``weight`` (a weighted mean; with
weights equal to the exact occupancy of every (s, a, s') triple an estimator is the exact
expectation). Terminal real next states (``done``) have value 0, as in the critic's target.
"""
from __future__ import annotations

from typing import Callable, Optional

import jax
import jax.numpy as jnp

Array = jax.Array


def weighted_mean(x: Array, weight: Optional[Array] = None) -> Array:
  """``mean(x)``, or ``Σ w·x / Σ w`` over the leading axis when ``weight`` is given."""
  if weight is None:
    return jnp.mean(x)
  w = jnp.asarray(weight, x.dtype)
  return jnp.sum(w * x) / jnp.sum(w)


def next_value(v: Callable, next_obs: Array, done: Optional[Array] = None) -> Array:
  """``(1 − done)·V(s')`` (terminal next states are worth 0)."""
  value = v(next_obs)
  if done is None:
    return value
  return jnp.where(jnp.asarray(done, bool), jnp.zeros_like(value), value)


def disadvantage(q: Callable, v: Callable, obs: Array, action: Array,
                 weight: Optional[Array] = None) -> Array:
  """E_{(s,a)~ν}[Q(s, a) − V(s)] (module docstring; = the paper's E_ν[V̂_c − Q̂_c])."""
  return weighted_mean(q(obs, action) - v(obs), weight)


def gap_policy(v: Callable, model_value: Callable, obs: Array, action: Array, next_obs: Array,
               done: Optional[Array] = None, weight: Optional[Array] = None) -> Array:
  """E_{(s,a,s')~policy data}[V(s') − E_{s''~M̂(s,a)} V(s'')] (module docstring)."""
  return weighted_mean(next_value(v, next_obs, done) - model_value(obs, action), weight)


def gap_exploration(v: Callable, model_value: Callable, obs: Array, action: Array, next_obs: Array,
                    done: Optional[Array] = None, weight: Optional[Array] = None) -> Array:
  """E_{(s,a,s')~ν}[E_{s''~M̂(s,a)} V(s'') − V(s')] (module docstring)."""
  return weighted_mean(model_value(obs, action) - next_value(v, next_obs, done), weight)


def regret(disadvantage_: Array, gap_policy_: Array, gap_exploration_: Array, gamma: float) -> Array:
  """J(π') − J(π̂) = [disadvantage − γ·(gap_policy + gap_exploration)]/(1 − γ) (Lemma 4.1, reward signs)."""
  return (disadvantage_ - gamma * (gap_policy_ + gap_exploration_)) / (1.0 - gamma)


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


def gaussian_next_obs(obs: Array, mean: Array, logvar: Array, eps: Array) -> Array:
  """Reparameterised next-observation draws of Gaussian members predicting ``[Δobs, reward]``.

  ``s'' = s + μ_Δ + exp(ℓ_Δ/2)·ε``; ``mean``/``logvar`` ``(..., obs+1)`` (the reward column is
  dropped), ``eps`` broadcastable to ``mean[..., :-1]``; differentiable in ``mean`` and ``logvar``.
  """
  return obs + mean[..., :-1] + jnp.exp(0.5 * logvar[..., :-1]) * eps


def expected_value(v: Callable, next_obs: Array, termination: Optional[Callable] = None) -> Array:
  """E_{s''}[(1 − done(s''))·V(s'')] from draws ``next_obs`` of shape ``(D, B, obs)``: ``(B,)``.

  ``D`` indexes the draws (ensemble members × samples); their plain mean is the expectation under
  the uniform mixture of the members (``random_model`` propagation picks a member uniformly).
  """
  d, b = next_obs.shape[:2]
  flat = next_obs.reshape((d * b,) + next_obs.shape[2:])
  done = None if termination is None else jax.vmap(termination)(flat)
  return jnp.mean(next_value(v, flat, done).reshape(d, b), axis=0)
