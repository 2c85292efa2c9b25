"""The three terms of the PDAM decomposition (paper Lemma 4.1) as small pure estimators.

Paper (cost notation, exact form before bounding; see :mod:`lazyrl.exact.finite_mdp`): for a learned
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
expectation). Terminal real next states (``done``) have value 0, as in the critic's target. The
values themselves (min Q, the soft value V, next-state values and their expectation over model
draws) are :mod:`lazyrl.engine.values`, which LAMPS-MM's model loss shares.

Diagnostics of deep training
----------------------------

At the end of every epoch :func:`pdam_metrics` estimates, from ``pdam_batch_size`` rows each:

* ``pdam_disadvantage``    = E_{(s,a)~ν}[Q(s, a) − V(s)],
* ``pdam_gap_policy``      = E_{(s,a,s')~learner's real data}[V(s') − E_{s''~M̂(s,a)} V(s'')],
* ``pdam_gap_exploration`` = E_{(s,a,s')~ν}[E_{s''~M̂(s,a)} V(s'') − V(s')],

in the reward signs above.

* Q(s, a) = min of the current twin critic (not the target).
* V(s) = :func:`lazyrl.engine.values.soft_value`: E_{a~π(s)}[min Q(s, a) − α log π(a|s)] by
  ``pdam_action_samples`` sampled actions of the current actor (SAC's soft value, the critic's own
  target); for the deterministic policy V(s) = min Q(s, π(s)) with the policy's action itself (no
  exploration noise).
* E_{s''~M̂(s,a)} V(s''): the current ensemble's elites (``ModelState.predict``), as the rollouts
  use them (a uniformly chosen elite; all elites are averaged): one reparameterised draw
  s'' = s + μ + σ·ε per elite per row, terminal s'' (the env's model termination function) worth 0;
  terminal real s' worth 0.
* ν = the exploration data; MBPO has none, so its ν batch comes from the model's training data
  (the learner's own past real data) and its "exploration" terms mean that.

Costs a few critic/actor passes over ``pdam_batch_size·(2 + num_elites)·pdam_action_samples``
states per epoch; its PRNG key is folded off the state's key, so training numbers are unchanged.
"""
from __future__ import annotations

from typing import Callable, Optional

import jax
import jax.numpy as jnp

from lazyrl.engine import ensemble, model_fit, replay, values

Array = jax.Array

METRICS = ("pdam_disadvantage", "pdam_gap_policy", "pdam_gap_exploration")
KEY_TAG = 0x50444D  # fold_in tag of the diagnostics' key ("PDM")


def weighted_mean(x: Array, weight: Optional[Array] = None) -> Array:
  """``mean(x)``, or ``Σ w·x / Σ w`` over the leading axis when ``weight`` is given."""
  if weight is None:
    return jnp.mean(x)
  w = jnp.asarray(weight, x.dtype)
  return jnp.sum(w * x) / jnp.sum(w)


def disadvantage(q: Callable, v: Callable, obs: Array, action: Array,
                 weight: Optional[Array] = None) -> Array:
  """E_{(s,a)~ν}[Q(s, a) − V(s)] (module docstring; = the paper's E_ν[V̂_c − Q̂_c])."""
  return weighted_mean(q(obs, action) - v(obs), weight)


def gap_policy(v: Callable, model_value: Callable, obs: Array, action: Array, next_obs: Array,
               done: Optional[Array] = None, weight: Optional[Array] = None) -> Array:
  """E_{(s,a,s')~policy data}[V(s') − E_{s''~M̂(s,a)} V(s'')] (module docstring)."""
  return weighted_mean(values.next_value(v, next_obs, done) - model_value(obs, action), weight)


def gap_exploration(v: Callable, model_value: Callable, obs: Array, action: Array, next_obs: Array,
                    done: Optional[Array] = None, weight: Optional[Array] = None) -> Array:
  """E_{(s,a,s')~ν}[E_{s''~M̂(s,a)} V(s'') − V(s')] (module docstring)."""
  return weighted_mean(model_value(obs, action) - values.next_value(v, next_obs, done), weight)


def regret(disadvantage_: Array, gap_policy_: Array, gap_exploration_: Array, gamma: float) -> Array:
  """J(π') − J(π̂) = [disadvantage − γ·(gap_policy + gap_exploration)]/(1 − γ) (Lemma 4.1, reward signs)."""
  return (disadvantage_ - gamma * (gap_policy_ + gap_exploration_)) / (1.0 - gamma)


# --- the epoch-end diagnostics of deep training (module docstring) ---


def elite_next_obs(model: model_fit.ModelState, obs: Array, action: Array, key: Array) -> Array:
  """One reparameterised s'' per elite per row: ``(num_elites, B, obs)``."""
  mean, logvar = model.predict(obs, action)
  eps = jax.random.normal(key, mean[..., :-1].shape, mean.dtype)
  return ensemble.draw_next_obs(obs, mean, logvar, eps)


def pdam_metrics(config, networks, termination, sac_state, model: model_fit.ModelState, nu,
                 model_data: replay.Ring, real_data: replay.Ring, key: jax.Array) -> dict[str, jax.Array]:
  """The three PDAM terms of the current critic, actor and ensemble (module docstring).

  ``nu``: the exploration arrays (may be empty, then ``model_data`` — the model's training data —
  is used); ``real_data``: the learner's real transitions (the "policy buffer").
  """
  n = config.pdam_batch_size
  k_nu, k_pol, k_q, k_pv, k_pm, k_pd, k_ev, k_em, k_ed = jax.random.split(key, 9)
  if nu["obs"].shape[0] > 0:
    b = replay.sample_rows(nu, k_nu, n)
  else:
    b = replay.sample(model_data, k_nu, n)
  p = replay.sample(real_data, k_pol, n)

  def v(k):  # V with its own action-noise key
    return lambda obs: values.soft_value(networks, sac_state.actor_params, sac_state.critic_params,
                                         sac_state.alpha, obs, k, config.pdam_action_samples)

  def model_value(k_draw, k_v):
    return lambda obs, action: values.expected_value(
        v(k_v), elite_next_obs(model, obs, action, k_draw), termination)

  q = values.min_q(networks, sac_state.critic_params)
  return {
      "pdam_disadvantage": disadvantage(q, v(k_q), b["obs"], b["action"]),
      "pdam_gap_policy": gap_policy(v(k_pv), model_value(k_pd, k_pm), p["obs"], p["action"],
                                         p["next_obs"], p["done"]),
      "pdam_gap_exploration": gap_exploration(v(k_ev), model_value(k_ed, k_em), b["obs"],
                                                   b["action"], b["next_obs"], b["done"]),
  }
