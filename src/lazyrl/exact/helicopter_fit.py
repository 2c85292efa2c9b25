"""Helicopter model fitting (docs/algorithm.md §2.7): ℓ(θ) = mean_i |step(x_i, u_i; θ) − x'_i|², BFGS.

:func:`fit_loss` evaluates ℓ directly through :func:`lazyrl.exact.envs.helicopter.step`. :func:`fit_model`
minimises the *same* function written through sufficient statistics, which makes one evaluation
O(1) in the data-set size: in §2.2 the position and orientation updates do not depend on θ, the
angular-rate error of axis k is the linear form z_kᵀf_i with z_k = [dt·θ_α/I_k, dt·θ_β/I_k,
dt·θ_γ/I_k, 1] and f_i = [1, ω_k, u_k, ω_k − ω'_k], and the velocity error is W_i z_v with
z_v = [dt·θ13..18/m, dt·g, 1] and W_i = [R(q_i)M_i, e₃, v_i − v'_i] (F_b = M_iθ13..18, rotation is
linear in its vector). So ℓ(θ) = (z_vᵀG_v z_v + Σ_k z_kᵀG_k z_k + c)/N with Gram matrices
G = Σ_i (·)ᵀ(·) computed once per fit; gradients are exact (`jax.grad`); tests check ℓ against the
direct form.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from lazyrl.exact.fitting import minimize_with_restarts
from lazyrl.exact.envs import helicopter as heli

_RATE_PARAMS = ((4, 5, 6), (7, 8, 9), (10, 11, 12))  # (θ_α, θ_β, θ_γ) of τ_k, divided by I_k = θ_{1+k}


def fit_loss(params, data: dict, mask, dt: float = heli.DT, correct_rotation: bool = False):
  """ℓ(θ) = mean over valid rows of |step(x, u; θ) − x'|² (docs/algorithm.md §2.7), evaluated directly."""
  pred = jax.vmap(lambda x, u: heli.step(x, u, params, dt, None, correct_rotation))(data["x"], data["u"])
  err = jnp.sum((pred - data["x_next"]) ** 2, axis=-1)
  return jnp.sum(jnp.where(mask, err, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


@struct.dataclass
class FitStatistics:
  G_v: jax.Array  # [8, 8]
  G_w: jax.Array  # [3, 4, 4]
  const: jax.Array  # Σ θ-independent squared errors (position, orientation)
  count: jax.Array


def fit_statistics(data: dict, mask, dt: float = heli.DT, correct_rotation: bool = False) -> FitStatistics:
  """Gram matrices of the valid rows (see the module docstring)."""
  x, u, xn = data["x"], jnp.clip(data["u"], -heli.CONTROL_LIMIT, heli.CONTROL_LIMIT), data["x_next"]
  w = mask.astype(x.dtype)
  v, pos, om, a = x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:12]
  q = heli.quat_from_axis_angle(a, correct_rotation)
  vb = heli.express_in_frame(v, q)
  zero, one = jnp.zeros_like(vb[:, 0]), jnp.ones_like(vb[:, 0])
  M = jnp.stack([
      jnp.stack([vb[:, 0], zero, zero, zero, zero, zero], -1),
      jnp.stack([zero, one, vb[:, 1], zero, zero, zero], -1),
      jnp.stack([zero, zero, zero, one, vb[:, 2], u[:, 3]], -1),
  ], axis=1)  # [N, 3, 6]: F_b = M θ13..18
  RM = heli.rotate_vector(jnp.swapaxes(M, 1, 2), q[:, None, :])  # [N, 6, 3]: rotated columns
  e3 = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], x.dtype), v.shape)
  W = jnp.concatenate([RM, e3[:, None, :], (v - xn[:, 0:3])[:, None, :]], axis=1)  # [N, 8, 3]
  G_v = jnp.einsum("n,nij,nkj->ik", w, W, W)
  F = jnp.stack([jnp.stack([one, om[:, k], u[:, k], om[:, k] - xn[:, 6 + k]], -1) for k in range(3)], 1)
  G_w = jnp.einsum("n,nki,nkj->kij", w, F, F)
  composed = heli.quat_multiply(q, heli.quat_from_axis_angle(om * dt, correct_rotation))
  if correct_rotation:
    a_pred = heli.axis_angle_from_quat(composed, correct=True)
  else:
    a_pred = a + heli.axis_angle_from_quat(composed)
  const = jnp.sum(w * (jnp.sum((pos + dt * v - xn[:, 3:6]) ** 2, -1) + jnp.sum((a_pred - xn[:, 9:12]) ** 2, -1)))
  return FitStatistics(G_v, G_w, const, jnp.sum(mask))


def fit_loss_from_statistics(params, stats: FitStatistics, dt: float = heli.DT):
  """ℓ(θ) from :func:`fit_statistics`; equal to :func:`fit_loss` up to rounding."""
  m, g = params[0], params[19]
  one = jnp.ones((1,), params.dtype)
  z_v = jnp.concatenate([dt * params[13:19] / m, (dt * g)[None], one])
  total = z_v @ stats.G_v @ z_v + stats.const
  for k, idx in enumerate(_RATE_PARAMS):
    z_k = jnp.concatenate([dt * params[jnp.array(idx)] / params[1 + k], one])
    total = total + z_k @ stats.G_w[k] @ z_k
  return total / jnp.maximum(stats.count, 1)


def fit_model(data: dict, mask, nominal, key, num_restarts: int = 4, restart_scale: float = 0.1,
              gtol: float = 1e-3, maxiter: int | None = None, dt: float = heli.DT,
              correct_rotation: bool = False, method: str = "lbfgs"):
  """`fit_model(dataset, nominal)`: quasi-Newton (|∇|_∞ < 1e-3) from θ_nom and from ``num_restarts``
  points θ_nom + 0.1·N(0, I), keeping the lowest final loss (docs/algorithm.md §2.7). Returns (θ, ℓ(θ))."""
  stats = fit_statistics(data, mask, dt, correct_rotation)
  loss = lambda th: fit_loss_from_statistics(th, stats, dt)
  return minimize_with_restarts(loss, nominal, key, num_restarts, restart_scale, gtol, maxiter, method)
