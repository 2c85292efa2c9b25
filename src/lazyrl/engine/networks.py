"""SAC networks of pytorch_sac_pranz24 as used by mbrl-lib (docs/algorithm.md §1.4), in Flax.

All ``Dense`` layers use Xavier-uniform weights (gain 1) and zero biases. Brax's actions live in
``[-1, 1]``, so the action scale is 1 and the bias 0.
"""
from __future__ import annotations

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
TANH_EPS = 1e-6
DET_NOISE_STD, DET_NOISE_CLIP = 0.1, 0.25


def _dense(features: int) -> nn.Dense:
  return nn.Dense(features, kernel_init=nn.initializers.xavier_uniform(),
                  bias_init=nn.initializers.zeros)


class Critic(nn.Module):
  """One critic: Linear -> ReLU -> Linear -> ReLU -> Linear(1)."""

  hidden_size: int

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    h = nn.relu(_dense(self.hidden_size)(x))
    h = nn.relu(_dense(self.hidden_size)(h))
    return _dense(1)(h)[..., 0]


class QNetwork(nn.Module):
  """Twin critic Q_i(s, a), i = 1, 2, as one module whose parameters carry a leading axis of 2, so
  each layer of both critics is one (batched) matmul."""

  hidden_size: int

  @nn.compact
  def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
    x = jnp.concatenate([obs, action], axis=-1)
    twins = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                    in_axes=None, out_axes=-1, axis_size=2)
    return twins(self.hidden_size)(x)  # (..., 2)


class GaussianPolicy(nn.Module):
  """Trunk Linear -> ReLU -> Linear -> ReLU; heads ``mean`` and ``log_std`` (clamped to [-20, 2])."""

  hidden_size: int
  action_size: int

  @nn.compact
  def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    h = nn.relu(_dense(self.hidden_size)(obs))
    h = nn.relu(_dense(self.hidden_size)(h))
    mean = _dense(self.action_size)(h)
    log_std = jnp.clip(_dense(self.action_size)(h), LOG_STD_MIN, LOG_STD_MAX)
    return mean, log_std


class DeterministicPolicy(nn.Module):
  """Same trunk, one head; action = tanh(head) (docs/algorithm.md §1.4, used for pointmaze)."""

  hidden_size: int
  action_size: int

  @nn.compact
  def __call__(self, obs: jax.Array) -> jax.Array:
    h = nn.relu(_dense(self.hidden_size)(obs))
    h = nn.relu(_dense(self.hidden_size)(h))
    return _dense(self.action_size)(h)


def tanh_gaussian_sample(mean: jax.Array, log_std: jax.Array, key: jax.Array, action_scale: float = 1.0
                         ) -> tuple[jax.Array, jax.Array]:
  """Reparameterised tanh-Gaussian action and its log-probability (pranz24 ``GaussianPolicy.sample``).

  ``x = mean + std·ξ``, ``a = tanh(x)``,
  ``log π = Σ_dims [log N(x; mean, std) − log(action_scale·(1 − a²) + 1e-6)]``: the log-probability
  of the original's action ``action_scale·a`` (``EnvSpec.action_scale``; the env itself receives
  ``a``, which Brax maps to the actuators' range). The ``1e-6`` guard is pranz24's
  (``distrax.Tanh``'s exact log-det differs from it when saturated).
  """
  base = distrax.Normal(mean, jnp.exp(log_std))
  x = base.sample(seed=key)
  a = jnp.tanh(x)
  jacobian = 1.0 - a ** 2 if action_scale == 1.0 else action_scale * (1.0 - a ** 2)
  log_prob = jnp.sum(base.log_prob(x) - jnp.log(jacobian + TANH_EPS), axis=-1)
  return a, log_prob


class Networks:
  """The actor and critic modules of one config, with the three ways of acting."""

  def __init__(self, obs_size: int, action_size: int, hidden_size: int, deterministic: bool,
               action_scale: float = 1.0):
    self.obs_size, self.action_size, self.deterministic = obs_size, action_size, deterministic
    self.action_scale = float(action_scale)  # EnvSpec.action_scale: enters log π only
    self.critic = QNetwork(hidden_size)
    self.actor = (DeterministicPolicy(hidden_size, action_size) if deterministic
                  else GaussianPolicy(hidden_size, action_size))

  def init(self, key: jax.Array):
    ka, kc = jax.random.split(key)
    obs = jnp.zeros((1, self.obs_size))
    act = jnp.zeros((1, self.action_size))
    return self.actor.init(ka, obs), self.critic.init(kc, obs, act)

  def sample(self, actor_params, obs: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Stochastic action and log π for a batch ``(B, obs)``.

    Deterministic policy: ``tanh(head)`` plus **one** noise vector N(0, 0.1²) clamped to ±0.25,
    shared by the whole batch and not clipped to the action box; log π := 0 (docs/algorithm.md §1.4).
    """
    if self.deterministic:
      a = jnp.tanh(self.actor.apply(actor_params, obs))
      noise = jnp.clip(DET_NOISE_STD * jax.random.normal(key, (self.action_size,)),
                       -DET_NOISE_CLIP, DET_NOISE_CLIP)
      return a + noise, jnp.zeros(a.shape[:-1])
    mean, log_std = self.actor.apply(actor_params, obs)
    return tanh_gaussian_sample(mean, log_std, key, self.action_scale)

  def mean_action(self, actor_params, obs: jax.Array) -> jax.Array:
    """``tanh(mean)`` (Gaussian) or ``tanh(head)`` (deterministic): what the real env receives."""
    if self.deterministic:
      return jnp.tanh(self.actor.apply(actor_params, obs))
    mean, _ = self.actor.apply(actor_params, obs)
    return jnp.tanh(mean)

  def q_values(self, critic_params, obs: jax.Array, action: jax.Array) -> jax.Array:
    """Both critics' Q(s, a): ``(..., 2)``."""
    return self.critic.apply(critic_params, obs, action)

  def min_q(self, critic_params, obs: jax.Array, action: jax.Array) -> jax.Array:
    """The twin critic's min Q(s, a): ``(...,)``."""
    return jnp.min(self.q_values(critic_params, obs, action), axis=-1)
