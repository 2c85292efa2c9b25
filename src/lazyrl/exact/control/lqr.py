"""Finite-horizon LQR backward passes (docs/algorithm.md §2.5 and Part 3), as `lax.scan`s.

* :func:`lqr_backward_tv` is the Gauss-Newton iLQR step of the helicopter code
  (`lqr_linearized_tv`, docs/algorithm.md §2.5): a time-varying linearisation around a nominal (x̄, ū) with
  quadratic costs around targets, no regularisation, the 0.5 cost factor dropped uniformly.
* :func:`riccati_ltv` is the LDS Riccati recursion with the code's 0.5 factors (docs/algorithm.md Part 3):
  P_H = 0.5·Qf, gains K_t and value matrices P_t with V_t(x) = xᵀP_t x.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _sym(m):
  return 0.5 * (m + jnp.swapaxes(m, -1, -2))


def lqr_backward_tv(A, B, x_bar, u_bar, x_target=None, u_target=None, Q=None, R=None, Qf=None):
  """Time-varying LQR backward pass of docs/algorithm.md §2.5; returns (k [H, m], K [H, m, n]).

  A: [H, n, n], B: [H, n, m] linearisations at (x̄_t, ū_t); x_bar: [H+1, n]; u_bar: [H, m].
  Costs C_x = Q(x̄_t − x*_t), C_u = R(ū_t − u*_t), C_xx = Q, C_uu = R, terminal V_x = Qf(x̄_H − x*_H),
  V_xx = Qf (defaults: identities and zero targets, as in the helicopter). For t = H−1 … 0:
  Q_x = C_x + AᵀV_x, Q_u = C_u + BᵀV_x, Q_xx = C_xx + AᵀV_xxA, Q_ux = BᵀV_xxA, Q_uu = C_uu + BᵀV_xxB,
  K = −Q_uu⁻¹Q_ux, k = −Q_uu⁻¹Q_u, V_x = Q_x − KᵀQ_uu k, V_xx = sym(Q_xx − KᵀQ_uu K).
  The pair minimises Σ_t ½|x̄+δx|²_Q + ½|ū+δu|²_R + ½|x̄_H+δx_H|²_Qf over δu_t = k_t + K_t δx_t for the
  linear dynamics δx_{t+1} = A_t δx_t + B_t δu_t (one "LQR call").
  """
  H, n, m = B.shape
  dtype = A.dtype
  Q = jnp.eye(n, dtype=dtype) if Q is None else Q
  R = jnp.eye(m, dtype=dtype) if R is None else R
  Qf = Q if Qf is None else Qf
  x_target = jnp.zeros_like(x_bar) if x_target is None else x_target
  u_target = jnp.zeros_like(u_bar) if u_target is None else u_target
  c_x = (x_bar[:H] - x_target[:H]) @ Q.T
  c_u = (u_bar - u_target) @ R.T
  v_x = Qf @ (x_bar[H] - x_target[H])
  v_xx = Qf

  def backward(carry, inputs):
    v_x, v_xx = carry
    a, b, cx, cu = inputs
    q_x = cx + a.T @ v_x
    q_u = cu + b.T @ v_x
    q_xx = Q + a.T @ v_xx @ a
    q_ux = b.T @ v_xx @ a
    q_uu = R + b.T @ v_xx @ b
    gains = -jnp.linalg.solve(q_uu, jnp.concatenate([q_ux, q_u[:, None]], axis=1))
    K, k = gains[:, :n], gains[:, n]
    v_x = q_x - K.T @ q_uu @ k
    v_xx = _sym(q_xx - K.T @ q_uu @ K)
    return (v_x, v_xx), (k, K)

  _, (k, K) = jax.lax.scan(backward, (v_x, v_xx), (A, B, c_x, c_u), reverse=True)
  return k, K


def riccati_ltv(A, B, Q, R, Qf):
  """LDS Riccati recursion `lqr_ltv` (docs/algorithm.md Part 3) with the code's 0.5 factors.

  A: [H, n, n], B: [H, n, m] (a time-invariant model is A broadcast over t). P_H = 0.5·Qf;
  K_t = −(0.5R + BᵀP_{t+1}B)⁻¹BᵀP_{t+1}A; P_t = 0.5Q + K_tᵀ0.5RK_t + (A+BK_t)ᵀP_{t+1}(A+BK_t).
  Returns (K [H, m, n], P [H+1, n, n]); the policy is u_t = K_t x_t and V_t(x) = xᵀP_t x.
  """
  p_final = 0.5 * Qf

  def backward(p, ab):
    a, b = ab
    K = -jnp.linalg.solve(0.5 * R + b.T @ p @ b, b.T @ p @ a)
    acl = a + b @ K
    p_new = 0.5 * Q + K.T @ (0.5 * R) @ K + acl.T @ p @ acl
    return p_new, (K, p_new)

  _, (K, P) = jax.lax.scan(backward, p_final, (A, B), reverse=True)
  return K, jnp.concatenate([P, p_final[None]], axis=0)
