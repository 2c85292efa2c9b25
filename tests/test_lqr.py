"""LQR backward passes against brute-force quadratic minimisation; iLQR monotonicity (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.exact.control import (FeedForwardController, IlqrConfig, identity_cost, ilqr, linearize, lqr_backward_tv,
                            riccati_ltv, rollout)
from lazyrl.exact.envs import helicopter as heli


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


def _random_system(rng, H, n, m):
  A = rng.normal(size=(H, n, n)) * 0.6
  B = rng.normal(size=(H, n, m))
  def psd(k, eps):
    L = rng.normal(size=(k, k))
    return L @ L.T + eps * np.eye(k)
  return A, B, psd(n, 0.1), psd(m, 0.5), psd(n, 0.1)


def _stack(A, B, dx0):
  """X = G dx0 + F U for x_{t+1} = A_t x_t + B_t u_t (numpy, brute force)."""
  H, n, m = B.shape
  G = np.zeros(((H + 1) * n, n))
  F = np.zeros(((H + 1) * n, H * m))
  G[:n] = np.eye(n)
  for t in range(H):
    G[(t + 1) * n:(t + 2) * n] = A[t] @ G[t * n:(t + 1) * n]
    F[(t + 1) * n:(t + 2) * n] = A[t] @ F[t * n:(t + 1) * n]
    F[(t + 1) * n:(t + 2) * n, t * m:(t + 1) * m] += B[t]
  return G, F


def _block(mats):
  size = sum(x.shape[0] for x in mats)
  out, i = np.zeros((size, size)), 0
  for x in mats:
    out[i:i + x.shape[0], i:i + x.shape[0]] = x
    i += x.shape[0]
  return out


def _closed_loop(A, B, k, K, dx0):
  dx, us = dx0, []
  for t in range(A.shape[0]):
    du = k[t] + K[t] @ dx
    us.append(du)
    dx = A[t] @ dx + B[t] @ du
  return np.concatenate(us)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lqr_backward_pass_minimises_the_quadratic(seed):
  rng = np.random.default_rng(seed)
  H, n, m = 6, 3, 2
  A, B, Q, R, Qf = _random_system(rng, H, n, m)
  x_bar, u_bar = rng.normal(size=(H + 1, n)), rng.normal(size=(H, m))
  x_tgt, u_tgt = rng.normal(size=(H + 1, n)), rng.normal(size=(H, m))
  k, K = lqr_backward_tv(*(jnp.asarray(a) for a in (A, B, x_bar, u_bar, x_tgt, u_tgt, Q, R, Qf)))
  k, K = np.asarray(k), np.asarray(K)
  Qbig, Rbig = _block([Q] * H + [Qf]), _block([R] * H)
  for dx0 in (np.zeros(n), rng.normal(size=n)):  # checks k (dx0 = 0) and K (dx0 ≠ 0)
    G, F = _stack(A, B, dx0)
    ex = (x_bar - x_tgt).ravel() + G @ dx0
    eu = (u_bar - u_tgt).ravel()
    U = np.linalg.solve(F.T @ Qbig @ F + Rbig, -(F.T @ Qbig @ ex + Rbig @ eu))
    np.testing.assert_allclose(_closed_loop(A, B, k, K, dx0), U, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("seed", [0, 1])
def test_riccati_ltv_against_brute_force(seed):
  rng = np.random.default_rng(10 + seed)
  H, n, m = 7, 3, 1
  A, B, Q, R, Qf = _random_system(rng, H, n, m)
  K, P = riccati_ltv(*(jnp.asarray(a) for a in (A, B, Q, R, Qf)))
  K, P = np.asarray(K), np.asarray(P)
  x0 = rng.normal(size=n)
  G, F = _stack(A, B, x0)
  Qbig, Rbig = 0.5 * _block([Q] * H + [Qf]), 0.5 * _block([R] * H)  # the code's 0.5 factors
  U = np.linalg.solve(F.T @ Qbig @ F + Rbig, -F.T @ Qbig @ G @ x0)
  X = G @ x0 + F @ U
  min_cost = X @ Qbig @ X + U @ Rbig @ U
  np.testing.assert_allclose(_closed_loop(A, B, np.zeros((H, m)), K, x0), U, rtol=1e-8, atol=1e-10)
  np.testing.assert_allclose(x0 @ P[0] @ x0, min_cost, rtol=1e-9)
  np.testing.assert_allclose(P[-1], 0.5 * Qf)


def test_controller_forms():
  rng = np.random.default_rng(0)
  k, K, xb, ub = rng.normal(size=(4, 2)), rng.normal(size=(4, 2, 3)), rng.normal(size=(5, 3)), rng.normal(size=(4, 2))
  x = rng.normal(size=3)
  c = FeedForwardController(*(jnp.asarray(a) for a in (k, K, xb, ub)), jnp.asarray(0.25))
  a = 0.25
  np.testing.assert_allclose(c.act(jnp.asarray(x), 2), (1 - a) * ub[2] + a * k[2] + K[2] @ (x - (1 - a) * xb[2]))
  np.testing.assert_allclose(c.act(jnp.asarray(x), 2, True), ub[2] + a * k[2] + K[2] @ (x - xb[2]))
  np.testing.assert_allclose(c.with_alpha(1.0).act(jnp.asarray(x), 1), k[1] + K[1] @ x)  # the α = 1 quirk


def test_fd_linearization_matches_jacfwd():
  th = jnp.asarray(heli.TRUE_PARAMS) + 0.3
  dyn = lambda x, u: heli.step(x, u, th)
  rng = np.random.default_rng(1)
  xs, us = jnp.asarray(0.2 * rng.normal(size=(3, 12))), jnp.asarray(rng.normal(size=(2, 4)))
  lin = jax.jit(linearize, static_argnums=(0, 3, 4))
  A_fd, B_fd = lin(dyn, xs, us, 0.01, "fd")
  A_ex, B_ex = lin(dyn, xs, us, 0.01, "jacfwd")
  np.testing.assert_allclose(A_fd, A_ex, atol=2e-4)
  np.testing.assert_allclose(B_fd, B_ex, atol=2e-4)
  # central differences of a function linear in u are exact in B
  np.testing.assert_allclose(B_fd, B_ex, atol=1e-10)


def test_ilqr_never_increases_cost(standard_form=False):
  cfg = IlqrConfig(standard_form=standard_form)
  cost = identity_cost(12, 4, heli.HORIZON)
  x0 = jnp.zeros(12)

  def solve(key):
    th = heli.nominal_params(key)
    res = ilqr(lambda x, u: heli.step(x, u, th), x0, cost, heli.HORIZON, cfg)
    return res, rollout(lambda x, u: heli.step(x, u, th), res.controller, x0, cost, standard_form)[2]

  res, replay = jax.jit(jax.vmap(solve))(jax.random.split(jax.random.PRNGKey(3), 4))
  hist = np.asarray(res.cost_history)
  for h, it, calls in zip(hist, np.asarray(res.iterations), np.asarray(res.num_lqr_calls)):
    valid = h[~np.isnan(h)]
    assert len(valid) == it + 1
    assert np.all(np.diff(valid) < 0)  # accepted steps strictly decrease the model cost
    assert calls == it + 2 or (calls == cfg.max_iterations + 1)  # +1 hover pass, +1 failed pass
  np.testing.assert_allclose(res.cost, hist[np.arange(4), np.asarray(res.iterations)])
  np.testing.assert_allclose(replay, res.cost, rtol=1e-12)
  assert np.any(np.asarray(res.iterations) >= 1)


def test_expert_is_hover_lqr_of_true_model():
  """At θ* hover is an equilibrium: the hover TV-LQR already costs 101·0.5 and iLQR stops (2 calls)."""
  cost = identity_cost(12, 4, heli.HORIZON)
  th = jnp.asarray(heli.TRUE_PARAMS)
  res = jax.jit(lambda: ilqr(lambda x, u: heli.step(x, u, th), jnp.zeros(12), cost, heli.HORIZON, IlqrConfig()))()
  assert int(res.num_lqr_calls) == 2 and int(res.iterations) == 0
  np.testing.assert_allclose(res.cost, 50.5, rtol=1e-14)
