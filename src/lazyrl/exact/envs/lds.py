"""Time-varying linear system, time-invariant model class (docs/algorithm.md Part 3), pure JAX.

Real world: x ∈ R⁵, u ∈ R¹, H = 100, x₀ = 0.1·1₅, A_t = 0.5·I (t even) / 1.5·I (t odd), B_t = e₁,
no noise. Cost Σ_t 0.5·u_tᵀR u_t + 0.5·x_tᵀQ x_t + 0.5·x_Hᵀ Qf x_H with Q = 0, R = 1, Qf = I.
Model class: time-invariant (A, B), θ = [vec_rowmajor(A), B] ∈ R³⁰, initial model (I, e₁).
Policies are the Riccati gains of a model (`riccati_ltv`), values V_t(x) = xᵀP_t x.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lazyrl.exact.control.lqr import riccati_ltv

STATE_DIM = 5
ACTION_DIM = 1
HORIZON = 100
PARAM_DIM = STATE_DIM * STATE_DIM + STATE_DIM * ACTION_DIM
X0_SCALE = 0.1
MM_REGULARIZER = 0.01  # LAMPS-MM's 0.01·‖θ‖²


def _dtype():
  return jnp.zeros(()).dtype


def x0():
  """x₀ = 0.1·1₅."""
  return X0_SCALE * jnp.ones(STATE_DIM, _dtype())


def true_dynamics(horizon: int = HORIZON):
  """Real world (`construct_real_world`): A_t [H,5,5] = 0.5·I (even t), 1.5·I (odd t); B_t = e₁."""
  scale = jnp.where(jnp.arange(horizon) % 2 == 0, 0.5, 1.5).astype(_dtype())
  A = scale[:, None, None] * jnp.eye(STATE_DIM, dtype=_dtype())
  B = jnp.broadcast_to(jnp.eye(STATE_DIM, ACTION_DIM, dtype=_dtype()), (horizon, STATE_DIM, ACTION_DIM))
  return A, B


def cost_matrices():
  """(Q, R, Qf) = (0₅ₓ₅, 1, I₅) (docs/algorithm.md Part 3)."""
  dt = _dtype()
  return jnp.zeros((STATE_DIM, STATE_DIM), dt), jnp.ones((ACTION_DIM, ACTION_DIM), dt), jnp.eye(STATE_DIM, dtype=dt)


def initial_params():
  """θ₀ = [vec(I₅), e₁] (the initial model, and every fit's starting point)."""
  return jnp.concatenate([jnp.eye(STATE_DIM, dtype=_dtype()).ravel(), jnp.eye(STATE_DIM, 1, dtype=_dtype()).ravel()])


def unpack(theta):
  """θ → (A [5,5] row-major, B [5,1])."""
  n2 = STATE_DIM * STATE_DIM
  return theta[:n2].reshape(STATE_DIM, STATE_DIM), theta[n2:].reshape(STATE_DIM, ACTION_DIM)


def model_dynamics(theta, horizon: int = HORIZON):
  """A time-invariant model broadcast over t: (A [H,5,5], B [H,5,1])."""
  A, B = unpack(theta)
  return jnp.broadcast_to(A, (horizon,) + A.shape), jnp.broadcast_to(B, (horizon,) + B.shape)


def lqr_policy(A_seq, B_seq):
  """LQR of a (possibly time-varying) system with the task's cost: (K [H,1,5], P [H+1,5,5])."""
  Q, R, Qf = cost_matrices()
  return riccati_ltv(A_seq, B_seq, Q, R, Qf)


def rollout(K, A_seq, B_seq, x_init=None):
  """Noise-free rollout of u_t = K_t x_t; returns (xs [H+1,5], us [H,1], trajectory cost)."""
  x_init = x0() if x_init is None else x_init

  def body(x, kab):
    k, a, b = kab
    u = k @ x
    return a @ x + b @ u, (x, u)

  x_last, (xs, us) = jax.lax.scan(body, x_init, (K, A_seq, B_seq))
  return jnp.concatenate([xs, x_last[None]]), us, trajectory_cost(xs, us, x_last)


def trajectory_cost(xs, us, x_last):
  """Σ_{t<H} 0.5uᵀRu + 0.5xᵀQx + 0.5 x_HᵀQf x_H with the 0.5 factors of the code."""
  Q, R, Qf = cost_matrices()
  stage = 0.5 * jnp.einsum("ti,ij,tj->", us, R, us) + 0.5 * jnp.einsum("ti,ij,tj->", xs, Q, xs)
  return stage + 0.5 * x_last @ Qf @ x_last


def predict(theta, x, u):
  """A x + B u for rows x [N,5], u [N,1]."""
  A, B = unpack(theta)
  return x @ A.T + u @ B.T


def mle_loss(theta, data: dict, mask):
  """SysID loss `fit_model_mle`: mean over valid rows of |A x + B u − x'|²."""
  err = jnp.sum((predict(theta, data["x"], data["u"]) - data["x_next"]) ** 2, axis=-1)
  return jnp.sum(jnp.where(mask, err, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def moment_loss(theta, data: dict, mask, P_buffer, P_mask, reg: float = MM_REGULARIZER):
  """LAMPS-MM loss `fit_model_moment` (value moment matching + FTRL regulariser, docs/algorithm.md Part 3).

  For every stored value function P^{(j)} (all past controllers, ``P_mask``):
  ℓ_j = mean_i (x'_iᵀP^{(j)}_{t_i+1}x'_i − x̂_iᵀP^{(j)}_{t_i+1}x̂_i)², x̂_i = A x_i + B u_i;
  loss = mean_j ℓ_j + reg·‖θ‖². No gradient flows through P (fixed per iteration).
  """
  P_buffer = jax.lax.stop_gradient(P_buffer)
  x_hat = predict(theta, data["x"], data["u"])
  P_next = P_buffer[:, data["t"] + 1]  # [J, N, 5, 5]
  v_true = jnp.einsum("ia,jiab,ib->ji", data["x_next"], P_next, data["x_next"])
  v_model = jnp.einsum("ia,jiab,ib->ji", x_hat, P_next, x_hat)
  sq = (v_true - v_model) ** 2
  n_i = jnp.maximum(jnp.sum(mask), 1)
  per_j = jnp.sum(jnp.where(mask[None, :], sq, 0.0), axis=1) / n_i
  mean_j = jnp.sum(jnp.where(P_mask, per_j, 0.0)) / jnp.maximum(jnp.sum(P_mask), 1)
  return mean_j + reg * jnp.sum(theta * theta)


_IU = np.triu_indices(STATE_DIM)
_VECH_W = np.where(_IU[0] == _IU[1], 1.0, np.sqrt(2.0))  # numpy float64: no import-time jnp dtype


def _vech(m):
  """Weighted half-vectorisation of the symmetric part: ⟨P, X⟩_F = vech(P)·vech(X) (15 entries)."""
  sym = 0.5 * (m + jnp.swapaxes(m, -1, -2))
  return sym[..., _IU[0], _IU[1]] * jnp.asarray(_VECH_W, m.dtype)


@struct.dataclass
class MomentStatistics:
  """Sufficient statistics of the moment loss for fixed data and value functions."""

  S: jax.Array  # [N, 15, 15]: Σ_j p^{(j)} p^{(j)}ᵀ at t_i + 1 (p = vech P)
  c: jax.Array  # [N, 15]: Σ_j v_ji p^{(j)}_{t_i+1}, v_ji = x'_iᵀP^{(j)}_{t_i+1}x'_i
  const: jax.Array  # Σ_i Σ_j v_ji²
  scale: jax.Array  # 1 / (n_rows · n_value_functions)


def moment_statistics(data: dict, mask, P_buffer, P_mask) -> MomentStatistics:
  """Precompute, once per fit, the statistics that make :func:`moment_loss_from_statistics`
  O(N·15²) per evaluation instead of O(J·N·25): expanding the square,
  Σ_j (v_ji − ⟨P^{(j)}, x̂x̂ᵀ⟩)² = Σ_j v_ji² − 2 c_i·o_i + o_iᵀS_i o_i with o_i = vech(x̂_i x̂_iᵀ)."""
  P_buffer = jax.lax.stop_gradient(P_buffer)
  wj = P_mask.astype(P_buffer.dtype)
  wi = mask.astype(P_buffer.dtype)
  p = _vech(P_buffer)  # [J, H+1, 15]
  S_t = jnp.einsum("j,jta,jtb->tab", wj, p, p)  # [H+1, 15, 15]
  p_next = p[:, data["t"] + 1]  # [J, N, 15]
  o_true = _vech(data["x_next"][:, :, None] * data["x_next"][:, None, :])  # [N, 15]
  v = jnp.einsum("jna,na->jn", p_next, o_true)  # [J, N]
  c = jnp.einsum("j,jn,jna->na", wj, v, p_next)
  const = jnp.einsum("j,n,jn->", wj, wi, v * v)
  scale = 1.0 / (jnp.maximum(jnp.sum(mask), 1) * jnp.maximum(jnp.sum(P_mask), 1))
  return MomentStatistics(S_t[data["t"] + 1] * wi[:, None, None], c * wi[:, None], const, scale)


def moment_loss_from_statistics(theta, stats: MomentStatistics, x, u, reg: float = MM_REGULARIZER):
  """:func:`moment_loss` evaluated through :func:`moment_statistics` (same value up to rounding)."""
  x_hat = predict(theta, x, u)
  o = _vech(x_hat[:, :, None] * x_hat[:, None, :])
  quad = jnp.einsum("na,nab,nb->", o, stats.S, o)
  lin = jnp.sum(stats.c * o)
  return (stats.const - 2.0 * lin + quad) * stats.scale + reg * jnp.sum(theta * theta)
