"""Gaussian MLP ensemble of mbrl-lib (docs/algorithm.md §1.3): parameters, forward pass, losses, sampling.

The ensemble is a list of layers whose weights carry a leading member axis, ``W: (E, in, out)``,
so a forward pass is one batched matmul per layer for all members (no vmap of small matmuls).
Inputs are ``[obs, action]`` normalised by :class:`Normalizer`; targets are ``[next_obs - obs,
reward]``. Log-variances are soft-bounded to ``[min_logvar, max_logvar]``. These are the pure
functions of the parameters; the epoch holds the ensemble as :class:`lazyrl.engine.model_fit.ModelState`
(parameters, normalizer, elites and the bounds), whose methods are these functions.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

Params = list[dict[str, jax.Array]]  # per layer: {"w": (E, in, out), "b": (E, 1, out)}


@struct.dataclass
class Normalizer:
  """Per-dimension input statistics (mbrl-lib ``Normalizer``; σ < 1e-12 is replaced by 1)."""

  mean: jax.Array
  std: jax.Array

  def __call__(self, x: jax.Array) -> jax.Array:
    return (x - self.mean) / self.std


def fit_normalizer(x: jax.Array, mask: jax.Array) -> Normalizer:
  """Mean and unbiased standard deviation of the rows of ``x`` where ``mask`` (two-pass)."""
  w = mask.astype(x.dtype)[:, None]
  n = jnp.maximum(jnp.sum(w), 1.0)
  mean = jnp.sum(x * w, axis=0) / n
  var = jnp.sum(((x - mean) * w) ** 2, axis=0) / jnp.maximum(n - 1.0, 1.0)
  std = jnp.sqrt(var)
  return Normalizer(mean=mean, std=jnp.where(std < 1e-12, 1.0, std))


def identity_normalizer(dim: int) -> Normalizer:
  return Normalizer(mean=jnp.zeros((dim,), jnp.float32), std=jnp.ones((dim,), jnp.float32))


def init_params(key: jax.Array, ensemble_size: int, in_size: int, out_size: int,
                hidden_size: int, num_layers: int) -> Params:
  """mbrl-lib ``truncated_normal_init``: W ~ N(0, 1/(2·sqrt(in)))² truncated at ±2 std, b = 0.

  ``num_layers`` hidden layers of ``hidden_size``, then a linear layer to ``2·out_size``.
  """
  sizes = [in_size] + [hidden_size] * num_layers + [2 * out_size]
  keys = jax.random.split(key, len(sizes) - 1)
  params = []
  for k, (i, o) in zip(keys, zip(sizes[:-1], sizes[1:])):
    std = 1.0 / (2.0 * jnp.sqrt(i))
    w = std * jax.random.truncated_normal(k, -2.0, 2.0, (ensemble_size, i, o), jnp.float32)
    params.append({"w": w, "b": jnp.zeros((ensemble_size, 1, o), jnp.float32)})
  return params


def bound_logvar(raw: jax.Array, min_logvar: float, max_logvar: float) -> jax.Array:
  """ℓ = max − softplus(max − ℓ_raw); ℓ = min + softplus(ℓ − min) (docs/algorithm.md §1.3)."""
  lv = max_logvar - jax.nn.softplus(max_logvar - raw)
  return min_logvar + jax.nn.softplus(lv - min_logvar)


def forward(params: Params, x: jax.Array, min_logvar: float, max_logvar: float
            ) -> tuple[jax.Array, jax.Array]:
  """Mean and bounded log-variance of every member.

  Args:
    x: normalised inputs, ``(E, B, in)`` (member e sees row block e) or ``(B, in)`` (all see it).
  Returns:
    ``(mean, logvar)``, each ``(E, B, out)``.
  """
  e = params[0]["w"].shape[0]
  h = jnp.broadcast_to(x, (e,) + x.shape) if x.ndim == 2 else x
  for layer in params[:-1]:
    h = jax.nn.silu(jnp.einsum("ebi,eio->ebo", h, layer["w"]) + layer["b"])
  out = jnp.einsum("ebi,eio->ebo", h, params[-1]["w"]) + params[-1]["b"]
  mean, raw = jnp.split(out, 2, axis=-1)
  return mean, bound_logvar(raw, min_logvar, max_logvar)


def nll_loss(params: Params, x: jax.Array, y: jax.Array, mask: jax.Array,
             min_logvar: float, max_logvar: float) -> jax.Array:
  """Gaussian NLL of mbrl-lib ``GaussianMLP._nll_loss`` (docs/algorithm.md §1.3), summed over members.

  ``Σ_e mean_{rows, dims}[(μ_e − y)²·exp(−ℓ_e) + ℓ_e] + 0.01·(Σ max_lv − Σ min_lv)``; the mean
  runs over rows where ``mask`` (padding rows of a last, short minibatch are excluded).

  Args:
    x, y: ``(E, B, in)``, ``(E, B, out)``; mask: ``(B,)``.
  """
  mean, logvar = forward(params, x, min_logvar, max_logvar)
  per = (mean - y) ** 2 * jnp.exp(-logvar) + logvar          # (E, B, out)
  w = mask.astype(per.dtype)
  per_member = jnp.sum(jnp.mean(per, axis=-1) * w, axis=-1) / jnp.maximum(jnp.sum(w), 1.0)
  out = y.shape[-1]
  return jnp.sum(per_member) + 0.01 * out * (max_logvar - min_logvar)


def mse_score(params: Params, x: jax.Array, y: jax.Array, mask: jax.Array,
              min_logvar: float, max_logvar: float) -> jax.Array:
  """Per-member MSE of the mean prediction over masked rows and all output dims: ``(E,)``."""
  mean, _ = forward(params, x, min_logvar, max_logvar)
  per = jnp.mean((mean - y) ** 2, axis=-1)                   # (E, B)
  w = mask.astype(per.dtype)
  return jnp.sum(per * w, axis=-1) / jnp.maximum(jnp.sum(w), 1.0)


def take_members(params: Params, members: jax.Array) -> Params:
  """The sub-ensemble of the given member indices (e.g. the elites)."""
  return [{k: v[members] for k, v in layer.items()} for layer in params]


def predict(params: Params, normalizer: Normalizer, members: jax.Array, obs: jax.Array,
            action: jax.Array, min_logvar: float, max_logvar: float) -> tuple[jax.Array, jax.Array]:
  """Mean and bounded log-variance of the members ``members`` (indices, e.g. the elites) for raw
  ``obs`` and ``action``.

  Args:
    obs, action: ``(B, ·)`` (every member predicts every row) or ``(M, B, ·)`` (member m
      predicts row block m).
  Returns:
    ``(mean, logvar)``, each ``(M, B, obs + 1)``.
  """
  return forward(take_members(params, members), normalizer(inputs(obs, action)), min_logvar, max_logvar)


def sample_next(params: Params, normalizer: Normalizer, elites: jax.Array, obs: jax.Array,
                action: jax.Array, key: jax.Array, min_logvar: float, max_logvar: float
                ) -> tuple[jax.Array, jax.Array]:
  """mbrl-lib ``ModelEnv.step(sample=True)`` with ``random_model`` propagation (docs/algorithm.md §1.3).

  The batch is randomly permuted and split evenly among the elites; each elite predicts its share
  (:func:`predict`), and the output is ``μ + exp(ℓ/2)·ε`` for every dim, reward included.

  Returns:
    ``(next_obs, reward)`` of shapes ``(B, obs)`` and ``(B,)``.
  """
  b = obs.shape[0]
  k = elites.shape[0]
  perm_key, noise_key = jax.random.split(key)
  perm = jax.random.permutation(perm_key, b)
  block = lambda a: a[perm].reshape(k, b // k, -1)   # elite e's rows
  mean, logvar = predict(params, normalizer, elites, block(obs), block(action), min_logvar, max_logvar)
  draw = mean + jnp.exp(0.5 * logvar) * jax.random.normal(noise_key, mean.shape, mean.dtype)
  draw = jnp.zeros((b, draw.shape[-1]), draw.dtype).at[perm].set(draw.reshape(b, -1))
  return obs + draw[:, :-1], draw[:, -1]


def draw_next_obs(obs: jax.Array, mean: jax.Array, logvar: jax.Array, eps: jax.Array) -> jax.Array:
  """Reparameterised next-observation draws of members predicting ``[Δobs, reward]``.

  ``s'' = s + μ_Δ + exp(ℓ_Δ/2)·ε``; ``mean``/``logvar`` ``(..., obs+1)`` (the reward column is
  dropped), ``eps`` broadcastable to ``mean[..., :-1]``; differentiable in ``mean`` and ``logvar``.
  """
  return obs + mean[..., :-1] + jnp.exp(0.5 * logvar[..., :-1]) * eps


def inputs(obs: jax.Array, action: jax.Array) -> jax.Array:
  """Model inputs ``[obs, action]`` (before the normalizer)."""
  return jnp.concatenate([obs, action], axis=-1)


def targets(obs: jax.Array, next_obs: jax.Array, reward: jax.Array) -> jax.Array:
  """Training targets ``[next_obs − obs, reward]`` (``target_is_delta``, learned rewards)."""
  return jnp.concatenate([next_obs - obs, reward[..., None]], axis=-1)
