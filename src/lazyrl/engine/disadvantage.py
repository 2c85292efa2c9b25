"""The LAMPS disadvantage actor loss (paper Alg. "Deep LAMPS"; docs/algorithm.md §1.4 ``adv_update_parameters``).

``L_π = mean_{(s_e, a_e)} [ α·log π(ã|s_e) + ( min Q̄(s_e, a_e) − min Q(s_e, ã) ) ]``, ``ã ~ π(s_e)``
reparameterised, the baseline ``min Q̄(s_e, a_e)`` from the **target** critic with the stored action
and no gradient. Minimising it minimises the learned policy's disadvantage against the
exploration (or policy-buffer) actions on those states; the baseline changes the loss value, not
its gradient, which equals the standard SAC actor gradient on the states ``s_e``.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp


def make_disadvantage_actor_loss(config, networks) -> Callable:
  """Returns ``loss(actor_params, critic_params, target_critic_params, alpha, batch, key)``.

  ``batch`` holds the actor states ``obs`` and their stored actions ``action``. Returns
  ``(loss, log π(ã|s))``.
  """

  def actor_loss(actor_params, critic_params, target_critic_params, alpha, batch, key):
    action, logp = networks.sample(actor_params, batch["obs"], key)
    q_pi = networks.min_q(critic_params, batch["obs"], action)
    baseline = jax.lax.stop_gradient(networks.min_q(target_critic_params, batch["obs"], batch["action"]))
    return jnp.mean(alpha * logp + (baseline - q_pi)), logp

  return actor_loss
