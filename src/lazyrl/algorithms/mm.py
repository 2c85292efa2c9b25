"""Deep LAMPS-MM (experimental): value moment matching for the Gaussian ensemble (paper Alg. 4).

The paper leaves deep LAMPS-MM open (its code started one and never wired it in; spec Part 1.0).
Here ``algo="lamps-mm"`` is LAMPS whose model loss adds, to the Gaussian NLL of every member,

    mm_weight · Σ_e (1/|K|) Σ_{k∈K} mean_{(s,a,s')∈batch_e} | V_k(s') − E_{s''~M_e(s,a)} V_k(s'') |,

the value-moment loss of Alg. 4 (absolute, as the paper's WideTree; the LDS code squares it)
averaged over the training minibatch and over the value functions V_k of the last
``mm_num_values`` epochs: Follow-The-Regularised-Leader over the aggregated value functions, as
the paper prescribes for FitModel. Details (lazyrl choices):

* V_k is the soft value of epoch k's actor and critic at that epoch's end
  (:func:`lazyrl.algorithms.diagnostics.soft_value` with one sampled action per state,
  reparameterised, α_k of that epoch; deterministic policy: its action). Their parameters live in
  the fixed-size ring :class:`ValueRing` inside the training state, filled at every epoch end
  (slot ``epoch % K``); unfilled slots are masked, so epoch 0's fits have no value term.
* No gradient flows into V_k (its parameters and V_k(s') are ``stop_gradient``); the gradient
  reaches the member's mean and log-variance through s''.
* E_{s''~M_e}[V_k(s'')] uses ``mm_model_samples`` reparameterised draws s'' = s + μ_e + σ_e·ε
  (inside the absolute value; with one draw the term is E|V(s') − V(s'')| ≥ |V(s') − E V(s'')|,
  which also rewards a smaller variance). Terminal s'' (model termination fn) and terminal s'
  (stored ``done``) are worth 0.
* The loss is in the units of V (not normalised); ``mm_weight`` is untuned. Validation scores,
  early stopping and elite selection stay the mean-prediction MSE.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from lazyrl import pdam
from lazyrl.algorithms.diagnostics import soft_value
from lazyrl.data import replay
from lazyrl.models import ensemble


@struct.dataclass
class ValueRing:
  """The last K value functions (actor + critic parameters, α), leaves stacked on a K axis."""

  actor_params: Any
  critic_params: Any
  alpha: jax.Array   # (K,)
  filled: jax.Array  # (K,) bool


def init_ring(num_values: int, actor_params, critic_params) -> ValueRing:
  stack = lambda tree: jax.tree.map(lambda x: jnp.zeros((num_values,) + x.shape, x.dtype), tree)
  return ValueRing(actor_params=stack(actor_params), critic_params=stack(critic_params),
                   alpha=jnp.zeros((num_values,), jnp.float32), filled=jnp.zeros((num_values,), bool))


def push(ring: ValueRing, epoch: jax.Array, actor_params, critic_params, alpha) -> ValueRing:
  """Stores one value function in slot ``epoch % K`` (the oldest)."""
  slot = jnp.asarray(epoch, jnp.int32) % ring.filled.shape[0]
  put = lambda r, x: jax.tree.map(lambda a, b: a.at[slot].set(b), r, x)
  return ValueRing(actor_params=put(ring.actor_params, actor_params),
                   critic_params=put(ring.critic_params, critic_params),
                   alpha=ring.alpha.at[slot].set(alpha), filled=ring.filled.at[slot].set(True))


def make_value_moment_loss(config, networks, termination, ring: ValueRing, data: replay.Ring):
  """The LAMPS-MM extra loss for :func:`lazyrl.models.training.fit` (module docstring)."""
  ring = jax.lax.stop_gradient(ring)
  lo, hi = config.model_min_logvar, config.model_max_logvar
  weights = ring.filled.astype(jnp.float32)
  samples = config.mm_model_samples

  def loss(params, x, rows, valid, key):
    obs, nxt, done = data.data["obs"][rows], data.data["next_obs"][rows], data.data["done"][rows]
    e, b, d = obs.shape
    mean, logvar = ensemble.forward(params, x, lo, hi)                   # (E, B, out)
    k_eps, k_v = jax.random.split(key)
    eps = jax.random.normal(k_eps, (samples, e, b, d), mean.dtype)
    draws = pdam.gaussian_next_obs(obs, mean, logvar, eps).reshape(samples, e * b, d)
    w = valid.astype(jnp.float32)

    def one_value(actor, critic, alpha, k):
      k_real, k_model = jax.random.split(k)
      v_real = lambda o: soft_value(networks, actor, critic, alpha, o, k_real, 1)
      v_model = lambda o: soft_value(networks, actor, critic, alpha, o, k_model, 1)
      real = jax.lax.stop_gradient(pdam.next_value(v_real, nxt.reshape(e * b, d), done.reshape(e * b)))
      model = pdam.expected_value(v_model, draws, termination)         # (E·B,)
      err = jnp.abs(real - model).reshape(e, b)
      return jnp.sum(err * w, axis=-1) / jnp.maximum(jnp.sum(w), 1.0)  # (E,)

    per = jax.vmap(one_value)(ring.actor_params, ring.critic_params, ring.alpha,
                              jax.random.split(k_v, weights.shape[0]))  # (K, E)
    per_member = jnp.sum(weights[:, None] * per, axis=0) / jnp.maximum(jnp.sum(weights), 1.0)
    return config.mm_weight * jnp.sum(per_member)

  return loss
