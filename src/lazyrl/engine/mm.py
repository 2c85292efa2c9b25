"""Deep LAMPS-MM (experimental): value moment matching for the Gaussian ensemble (paper Alg. 4).

The paper leaves deep LAMPS-MM open (its code started one and never wired it in; docs/algorithm.md Part 1.0).
Here ``algo="lamps-mm"`` is LAMPS whose model loss adds, to the Gaussian NLL of every member,

    mm_weight · Σ_e (1/|K|) Σ_{k∈K} mean_{(s,a,s')∈batch_e} | V_k(s') − E_{s''~M_e(s,a)} V_k(s'') |,

the value-moment loss of Alg. 4 (absolute, as the paper's WideTree; the LDS code squares it)
averaged over the training minibatch and over the value functions V_k of the last
``mm_num_values`` epochs: Follow-The-Regularised-Leader over the aggregated value functions, as
the paper prescribes for FitModel. Details (lazyrl choices):

* V_k is the soft value of epoch k's actor and critic at that epoch's end
  (:func:`lazyrl.engine.values.soft_value` with one sampled action per state,
  reparameterised, α_k of that epoch; deterministic policy: its action). Their parameters live in
  the fixed-size ring :class:`ValueRing` inside the training state, filled at every epoch end
  (slot ``epoch % K``); unfilled slots are masked, so epoch 0's fits have no value term.
* No gradient flows into V_k (its parameters and V_k(s') are ``stop_gradient``); the gradient
  reaches the member's mean and log-variance through s''.
* V_k(s') of the data does not depend on the model, so it is computed once per fit for every
  filled row and every stored V_k (:func:`real_values`, chunks over ``[0, size)``), not at every
  minibatch; each row's one sampled action is thus fixed for the fit.
* ``mm_value_sampling``: ``"one"`` (default) draws one filled V_k per minibatch, uniformly: an
  unbiased estimate of the average over K and of its gradient, as the minibatch is of the average
  over the data, at ~1/K of the cost; ``"all"`` evaluates every filled V_k at every minibatch (the
  exact average). On the CPU a halfcheetah fit with K = 5 costs 2.2 s with ``"one"``, 8.3 s with
  ``"all"`` (``benchmarks/mm_fit_time.py``; benchmarks/README).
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

from lazyrl.engine import ensemble, replay, values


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


# Rows of the data ring per chunk of :func:`real_values`.
REAL_VALUE_CHUNK = 4096


def real_values(networks, ring: ValueRing, data: replay.Ring, key: jax.Array,
                chunk: int = REAL_VALUE_CHUNK) -> jax.Array:
  """``(1 − done)·V_k(s')`` of every row of ``data`` holding data, for every slot k: ``(K, storage)``.

  A loop over chunks of ``chunk`` rows with a dynamic trip count (``⌈size/chunk⌉``), so an early,
  small buffer costs little; rows past ``size`` stay 0 (a fit never reads them). Unfilled slots are
  computed too (their weight is 0 in the loss).
  """
  ring = jax.lax.stop_gradient(ring)
  storage = data.storage
  chunk = min(chunk, storage)
  k_slots = ring.filled.shape[0]

  def one_chunk(i, out):
    # dynamic_slice and dynamic_update_slice clamp the same start, so the last chunk is exact
    start = i * chunk
    nxt = jax.lax.dynamic_slice_in_dim(data.data["next_obs"], start, chunk)
    done = jax.lax.dynamic_slice_in_dim(data.data["done"], start, chunk)
    keys = jax.random.split(jax.random.fold_in(key, i), k_slots)

    def value(actor, critic, alpha, k):
      v = lambda o: values.soft_value(networks, actor, critic, alpha, o, k, 1)
      return values.next_value(v, nxt, done)

    vals = jax.vmap(value)(ring.actor_params, ring.critic_params, ring.alpha, keys)  # (K, chunk)
    return jax.lax.dynamic_update_slice_in_dim(out, vals.astype(out.dtype), start, axis=1)

  trips = (data.size + chunk - 1) // chunk
  return jax.lax.fori_loop(0, trips, one_chunk, jnp.zeros((k_slots, storage), jnp.float32))


def make_value_moment_loss(config, networks, termination, ring: ValueRing, data: replay.Ring,
                           key: jax.Array, real: jax.Array | None = None):
  """The LAMPS-MM extra loss for :func:`lazyrl.engine.model_fit.fit` (module docstring):
  ``loss(model, x, rows, valid, key)``, ``model`` the ensemble being trained (its ``forward``).

  ``key`` draws the actions of :func:`real_values`, computed here, once per fit, unless ``real``
  (its ``(K, storage)`` result) is given (``benchmarks/floor.py`` times the two apart)."""
  ring = jax.lax.stop_gradient(ring)
  weights = ring.filled.astype(jnp.float32)
  samples = config.mm_model_samples
  real_all = jax.lax.stop_gradient(real_values(networks, ring, data, key) if real is None else real)

  def loss(model, x, rows, valid, key):
    obs = data.data["obs"][rows]
    e, b, d = obs.shape
    mean, logvar = model.forward(x)                                      # (E, B, out)
    k_eps, k_v = jax.random.split(key)
    eps = jax.random.normal(k_eps, (samples, e, b, d), mean.dtype)
    draws = ensemble.draw_next_obs(obs, mean, logvar, eps).reshape(samples, e * b, d)
    w = valid.astype(jnp.float32)

    def one_value(actor, critic, alpha, real, k):
      v_model = lambda o: values.soft_value(networks, actor, critic, alpha, o, k, 1)
      expected = values.expected_value(v_model, draws, termination)    # (E·B,)
      err = jnp.abs(real[rows] - expected.reshape(e, b))
      return jnp.sum(err * w, axis=-1) / jnp.maximum(jnp.sum(w), 1.0)  # (E,)

    if config.mm_value_sampling == "one":  # one filled V_k, uniformly (none filled: weight 0)
      k_pick, k_one = jax.random.split(k_v)
      any_filled = jnp.any(ring.filled)
      slot = jax.random.categorical(k_pick, jnp.where(ring.filled | ~any_filled, 0.0, -jnp.inf))
      pick = lambda tree: jax.tree.map(lambda leaf: leaf[slot], tree)
      per_member = one_value(pick(ring.actor_params), pick(ring.critic_params), ring.alpha[slot],
                             real_all[slot], k_one) * any_filled.astype(jnp.float32)
    else:
      per = jax.vmap(one_value)(ring.actor_params, ring.critic_params, ring.alpha, real_all,
                                jax.random.split(k_v, weights.shape[0]))  # (K, E)
      per_member = jnp.sum(weights[:, None] * per, axis=0) / jnp.maximum(jnp.sum(weights), 1.0)
    return config.mm_weight * jnp.sum(per_member)

  return loss
