"""PDAM diagnostics of deep training (paper Lemma 4.1; estimators and signs in :mod:`lazyrl.pdam`).

At the end of every epoch :func:`pdam_metrics` estimates, from ``pdam_batch_size`` rows each:

* ``pdam_disadvantage``    = E_{(s,a)~ν}[Q(s, a) − V(s)],
* ``pdam_gap_policy``      = E_{(s,a,s')~policy buffer}[V(s') − E_{s''~M̂(s,a)} V(s'')],
* ``pdam_gap_exploration`` = E_{(s,a,s')~ν}[E_{s''~M̂(s,a)} V(s'') − V(s')],

reward signs (lazyrl maximises reward; ``lazyrl.pdam`` relates them to the paper's cost terms:
J(π') − J(π̂) = [disadvantage − γ(gap_policy + gap_exploration)]/(1 − γ) when everything is exact).

* Q(s, a) = min of the current twin critic (not the target).
* V(s) = :func:`soft_value`: E_{a~π(s)}[min Q(s, a) − α log π(a|s)] by ``pdam_action_samples``
  sampled actions of the current actor (SAC's soft value, the critic's own target); for the
  deterministic policy V(s) = min Q(s, π(s)) with the policy's action itself (no exploration noise).
* E_{s''~M̂(s,a)} V(s''): the current ensemble's elites, as the rollouts use them (a uniformly
  chosen elite; all elites are averaged): one reparameterised draw s'' = s + μ + σ·ε per elite per
  row, terminal s'' (the env's model termination function) worth 0; terminal real s' worth 0.
* ν = the exploration data; MBPO has none, so its ν batch comes from the model-training buffer
  (the learner's own past real data) and its "exploration" terms mean that.

Costs a few critic/actor passes over ``pdam_batch_size·(2 + num_elites)·pdam_action_samples``
states per epoch; its PRNG key is folded off the state's key, so training numbers are unchanged.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from lazyrl import pdam
from lazyrl.data import replay
from lazyrl.models import ensemble

METRICS = ("pdam_disadvantage", "pdam_gap_policy", "pdam_gap_exploration")
KEY_TAG = 0x50444D  # fold_in tag of the diagnostics' key ("PDM")


def min_q(networks, critic_params):
  """``q(obs, action) -> (B,)``: min of the twin critic."""
  return lambda obs, action: jnp.min(networks.q_values(critic_params, obs, action), axis=-1)


def soft_value(networks, actor_params, critic_params, alpha, obs, key, num_actions: int):
  """V(s) = E_{a~π}[min Q(s, a) − α log π(a|s)] (``num_actions`` draws); deterministic: min Q(s, π(s))."""
  q = min_q(networks, critic_params)
  if networks.deterministic:
    return q(obs, networks.mean_action(actor_params, obs))
  sample = lambda o, k: networks.sample(actor_params, o, k)
  return pdam.policy_value(q, sample, obs, key, num_actions, alpha)


def elite_next_obs(config, model, obs, action, key):
  """One reparameterised s'' per elite per row: ``(num_elites, B, obs)``."""
  x = model.normalizer(jnp.concatenate([obs, action], axis=-1))
  mean, logvar = ensemble.forward(ensemble.take_members(model.params, model.elites), x,
                                  config.model_min_logvar, config.model_max_logvar)
  eps = jax.random.normal(key, mean[..., :-1].shape, mean.dtype)
  return pdam.gaussian_next_obs(obs, mean, logvar, eps)


def pdam_metrics(config, networks, termination, sac_state, model, nu, real: replay.Ring,
                 policy: replay.Ring, key: jax.Array) -> dict[str, jax.Array]:
  """The three PDAM terms of the current critic, actor and ensemble (module docstring).

  ``nu``: the exploration arrays (may be empty, then ``real`` — the model-training buffer — is
  used); ``policy``: the learner's real transitions.
  """
  n = config.pdam_batch_size
  k_nu, k_pol, k_q, k_pv, k_pm, k_pd, k_ev, k_em, k_ed = jax.random.split(key, 9)
  if nu["obs"].shape[0] > 0:
    b = {k: v[jax.random.randint(k_nu, (n,), 0, nu["obs"].shape[0])] for k, v in nu.items()}
  else:
    b = replay.sample(real, k_nu, n)
  p = replay.sample(policy, k_pol, n)

  def v(k):  # V with its own action-noise key
    return lambda obs: soft_value(networks, sac_state.actor_params, sac_state.critic_params,
                                  sac_state.alpha, obs, k, config.pdam_action_samples)

  def model_value(k_draw, k_v):
    return lambda obs, action: pdam.expected_value(
        v(k_v), elite_next_obs(config, model, obs, action, k_draw), termination)

  q = min_q(networks, sac_state.critic_params)
  return {
      "pdam_disadvantage": pdam.disadvantage(q, v(k_q), b["obs"], b["action"]),
      "pdam_gap_policy": pdam.gap_policy(v(k_pv), model_value(k_pd, k_pm), p["obs"], p["action"],
                                         p["next_obs"], p["done"]),
      "pdam_gap_exploration": pdam.gap_exploration(v(k_ev), model_value(k_ed, k_em), b["obs"],
                                                   b["action"], b["next_obs"], b["done"]),
  }
