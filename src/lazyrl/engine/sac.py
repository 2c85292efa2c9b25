"""SAC of pytorch_sac_pranz24 (docs/algorithm.md §1.4): state, loss factories and one update step.

The losses are built by small factory functions (as in ``brax/training/agents/sac/losses.py``):
:func:`make_critic_loss`, :func:`make_actor_loss` (standard SAC), and the LAMPS disadvantage actor
loss of ``lazyrl.engine.disadvantage``. :func:`update` is one ``update_parameters`` /
``adv_update_parameters`` call: critic step, then actor step against the *updated* critic, then
α step, then the Polyak target update when ``updates % target_update_interval == 0``.
"""
from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from lazyrl.engine import disadvantage
from lazyrl.engine.networks import Networks

# The metrics of one update (make_update's ``metrics``).
UPDATE_METRICS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "batch_reward")


@struct.dataclass
class SACState:
  actor_params: Any
  critic_params: Any
  target_critic_params: Any
  actor_opt_state: Any
  critic_opt_state: Any
  log_alpha: jax.Array
  alpha_opt_state: Any
  alpha: jax.Array     # the attribute α: sac_alpha until the first α step, then exp(log α)
  updates: jax.Array   # int32, SAC updates made so far


def make_optimizer(config) -> optax.GradientTransformation:
  return optax.adam(config.sac_lr)


def init_sac(config, networks: Networks, key: jax.Array) -> SACState:
  """Fresh networks; target critic = hard copy; log α = 0 but α = ``sac_alpha`` (pranz24 quirk)."""
  actor_params, critic_params = networks.init(key)
  opt = make_optimizer(config)
  log_alpha = jnp.zeros((), jnp.float32)
  alpha = jnp.float32(0.0 if config.deterministic_policy else config.sac_alpha)
  return SACState(actor_params=actor_params, critic_params=critic_params,
                  target_critic_params=critic_params, actor_opt_state=opt.init(actor_params),
                  critic_opt_state=opt.init(critic_params), log_alpha=log_alpha,
                  alpha_opt_state=opt.init(log_alpha), alpha=alpha, updates=jnp.int32(0))


def make_critic_loss(config, networks: Networks) -> Callable:
  """``MSE(Q1(s,a), y) + MSE(Q2(s,a), y)``, ``y = r + (1−d)·γ·(min Q̄(s', a') − α log π(a'|s'))``."""

  def critic_loss(critic_params, actor_params, target_critic_params, alpha, batch, key):
    next_action, next_logp = networks.sample(actor_params, batch["next_obs"], key)
    q_next = networks.min_q(target_critic_params, batch["next_obs"], next_action)
    mask = 1.0 - batch["done"].astype(jnp.float32)
    y = jax.lax.stop_gradient(batch["reward"] + mask * config.sac_gamma * (q_next - alpha * next_logp))
    q = networks.q_values(critic_params, batch["obs"], batch["action"])
    return jnp.mean((q[..., 0] - y) ** 2) + jnp.mean((q[..., 1] - y) ** 2)

  return critic_loss


def make_actor_loss(config, networks: Networks) -> Callable:
  """Standard SAC actor loss ``mean(α log π(ã|s) − min Q(s, ã))``, ã reparameterised (docs/algorithm.md §1.4 step 3)."""

  def actor_loss(actor_params, critic_params, target_critic_params, alpha, batch, key):
    action, logp = networks.sample(actor_params, batch["obs"], key)
    q = networks.min_q(critic_params, batch["obs"], action)
    return jnp.mean(alpha * logp - q), logp

  return actor_loss


def make_alpha_loss(config) -> Callable:
  """``−mean(log α · (log π + target_entropy))`` with log π detached."""

  def alpha_loss(log_alpha, logp):
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + config.target_entropy))

  return alpha_loss


def polyak(target, params, tau):
  """The target critic's Polyak average ``(1 − τ)·target + τ·params`` (docs/algorithm.md §1.4; τ = 0 leaves it)."""
  return jax.tree.map(lambda t, p: (1.0 - tau) * t + tau * p, target, params)


def make_update(config, networks: Networks) -> Callable:
  """Returns ``update(sac_state, critic_batch, actor_batch, key) -> (sac_state, metrics)``, the
  metrics of :data:`UPDATE_METRICS` (losses, α after the step, the policy's entropy, the critic
  batch's mean reward).

  The critic trains on ``critic_batch`` (model rollouts, or real data D with ``real_data_ratio``).
  ``config.actor_loss``: ``"disadvantage"`` is LAMPS's disadvantage actor loss on ``actor_batch``
  (its states and stored actions); ``"sac"`` the standard SAC actor loss on ``critic_batch``'s
  states (``actor_batch`` unused).
  """
  advantage = config.actor_loss == "disadvantage"
  opt = make_optimizer(config)
  critic_grad = jax.value_and_grad(make_critic_loss(config, networks))
  actor_fn = (disadvantage.make_disadvantage_actor_loss(config, networks) if advantage
              else make_actor_loss(config, networks))
  actor_grad = jax.value_and_grad(actor_fn, has_aux=True)
  alpha_grad = jax.value_and_grad(make_alpha_loss(config))
  tune = config.sac_automatic_entropy_tuning and not config.deterministic_policy

  def update(s: SACState, critic_batch, actor_batch, key):
    k_critic, k_actor = jax.random.split(key)
    c_loss, c_grads = critic_grad(s.critic_params, s.actor_params, s.target_critic_params, s.alpha,
                                  critic_batch, k_critic)
    c_updates, critic_opt_state = opt.update(c_grads, s.critic_opt_state, s.critic_params)
    critic_params = optax.apply_updates(s.critic_params, c_updates)

    batch = actor_batch if advantage else critic_batch
    (a_loss, logp), a_grads = actor_grad(s.actor_params, critic_params, s.target_critic_params,
                                         s.alpha, batch, k_actor)
    if config.sac_update_actor:
      a_updates, actor_opt_state = opt.update(a_grads, s.actor_opt_state, s.actor_params)
      actor_params = optax.apply_updates(s.actor_params, a_updates)
    else:  # a control run (Config.sac_update_actor): the actor keeps its parameters
      actor_params, actor_opt_state = s.actor_params, s.actor_opt_state

    log_alpha, alpha_opt_state, alpha = s.log_alpha, s.alpha_opt_state, s.alpha
    al_loss = jnp.float32(0.0)
    if tune:
      al_loss, g = alpha_grad(s.log_alpha, logp)
      up, alpha_opt_state = opt.update(g, s.alpha_opt_state, s.log_alpha)
      log_alpha = optax.apply_updates(s.log_alpha, up)
      alpha = jnp.exp(log_alpha)

    due = (s.updates % config.sac_target_update_interval) == 0
    tau = jnp.where(due, config.sac_tau, 0.0)
    target = polyak(s.target_critic_params, critic_params, tau)
    new = SACState(actor_params=actor_params, critic_params=critic_params, target_critic_params=target,
                   actor_opt_state=actor_opt_state, critic_opt_state=critic_opt_state,
                   log_alpha=log_alpha, alpha_opt_state=alpha_opt_state, alpha=alpha,
                   updates=s.updates + 1)
    metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "alpha_loss": al_loss, "alpha": alpha,
               "entropy": -jnp.mean(logp), "batch_reward": jnp.mean(critic_batch["reward"])}
    return new, metrics

  return update
