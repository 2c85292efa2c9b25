"""Exact performance-difference identities of the paper (§3–4, App. A) on random finite MDPs.

Discounted infinite horizon, cost notation (see lazyrl.exact.finite_mdp). Left-hand sides are computed by
an independent numpy float64 reference (truncated power series of state distributions), right-hand
sides by lazyrl.exact.finite_mdp (linear solves); they must agree to ~1e-10.
"""

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lazyrl.exact import finite_mdp as fm


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


def np_performance(M, c, rho, pi, gamma, tol=1e-16):
  """J(π, M) = Σ_t γ^t ρ P_π^t c_π by explicit summation (numpy reference)."""
  M, c, rho, pi = (np.asarray(a, dtype=np.float64) for a in (M, c, rho, pi))
  P = np.einsum("sa,sat->st", pi, M)
  c_pi = (pi * c).sum(1)
  dist, total, disc = rho.copy(), 0.0, 1.0
  while disc > tol:
    total += disc * dist @ c_pi
    dist = dist @ P
    disc *= gamma
  return total


def np_occupancy(M, rho, pi, gamma, tol=1e-16):
  M, rho, pi = (np.asarray(a, dtype=np.float64) for a in (M, rho, pi))
  P = np.einsum("sa,sat->st", pi, M)
  dist, d, disc = rho.copy(), np.zeros_like(rho), 1.0
  while disc > tol:
    d += disc * dist
    dist = dist @ P
    disc *= gamma
  return (1 - gamma) * d[:, None] * pi


def _instance(seed, S, A):
  keys = jax.random.split(jax.random.PRNGKey(seed), 5)
  M_star, c, rho = fm.random_mdp(keys[0], S, A)
  M_hat = fm.random_mdp(keys[1], S, A)[0]
  pi_hat = fm.random_policy(keys[2], S, A)
  pi_ref = fm.random_policy(keys[3], S, A)
  return M_star, M_hat, c, rho, pi_hat, pi_ref


sizes = st.tuples(st.integers(0, 10_000), st.sampled_from([2, 5]), st.sampled_from([1, 3]),
                  st.sampled_from([0.0, 0.5, 0.9, 0.97]))


@settings(max_examples=10, deadline=None)
@given(sizes)
def test_occupancy_and_value_against_series(case):
  seed, S, A, gamma = case
  M, _, c, rho, pi, _ = _instance(seed, S, A)
  np.testing.assert_allclose(fm.performance(M, c, rho, pi, gamma), np_performance(M, c, rho, pi, gamma),
                             rtol=1e-11, atol=1e-12)
  d = fm.occupancy(M, rho, pi, gamma)
  np.testing.assert_allclose(d, np_occupancy(M, rho, pi, gamma), atol=1e-12)
  assert abs(float(d.sum()) - 1.0) < 1e-12


@settings(max_examples=10, deadline=None)
@given(sizes)
def test_simulation_lemma(case):
  seed, S, A, gamma = case
  M_star, M_hat, c, rho, pi, _ = _instance(seed, S, A)
  lhs = np_performance(M_hat, c, rho, pi, gamma) - np_performance(M_star, c, rho, pi, gamma)
  rhs = fm.simulation_lemma_rhs(M_hat, M_star, c, rho, pi, gamma)
  np.testing.assert_allclose(float(rhs), lhs, rtol=1e-9, atol=1e-11)


@settings(max_examples=10, deadline=None)
@given(sizes)
def test_pdam_identity(case):
  """Lemma 4.1 before bounding: J(π̂) − J(π') = disadvantage + moment errors under d^{π'} and d^{π̂}."""
  seed, S, A, gamma = case
  M_star, M_hat, c, rho, pi_hat, pi_ref = _instance(seed, S, A)
  lhs = np_performance(M_star, c, rho, pi_hat, gamma) - np_performance(M_star, c, rho, pi_ref, gamma)
  terms = fm.pdam_terms(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma)
  np.testing.assert_allclose(float(sum(terms)), lhs, rtol=1e-9, atol=1e-11)


@settings(max_examples=10, deadline=None)
@given(sizes)
def test_pdpm_bound_and_pdl(case):
  """Lemma 3.1 (TV bound) holds; with M̂ = M* the identity is the performance-difference lemma."""
  seed, S, A, gamma = case
  M_star, M_hat, c, rho, pi_hat, pi_ref = _instance(seed, S, A)
  lhs = np_performance(M_star, c, rho, pi_hat, gamma) - np_performance(M_star, c, rho, pi_ref, gamma)
  assert lhs <= float(fm.pdpm_bound(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma)) + 1e-11
  disadv, m_ref, m_hat = fm.pdam_terms(M_star, M_star, c, rho, pi_hat, pi_ref, gamma)
  assert abs(float(m_ref)) < 1e-14 and abs(float(m_hat)) < 1e-14
  # PDL: J(π̂) − J(π') = 1/(1−γ) E_{d^{π'}}[V^π̂(s) − Q^π̂(s, a)], with an independent numpy Q.
  Ms, cs, pr = (np.asarray(a) for a in (M_star, c, pi_ref))
  V = np.linalg.solve(np.eye(S) - gamma * np.einsum("sa,sat->st", np.asarray(pi_hat), Ms),
                      (np.asarray(pi_hat) * cs).sum(1))
  Q = cs + gamma * Ms @ V
  pdl = (np_occupancy(M_star, rho, pi_ref, gamma) * (V[:, None] - Q)).sum() / (1 - gamma)
  np.testing.assert_allclose(float(disadv), pdl, rtol=1e-9, atol=1e-11)
  np.testing.assert_allclose(pdl, lhs, rtol=1e-9, atol=1e-11)


def test_identity_is_not_trivial():
  """The moment-error terms matter: dropping them breaks the equality on a generic instance."""
  M_star, M_hat, c, rho, pi_hat, pi_ref = _instance(3, 5, 3)
  gamma = 0.9
  lhs = np_performance(M_star, c, rho, pi_hat, gamma) - np_performance(M_star, c, rho, pi_ref, gamma)
  disadv, m_ref, m_hat = (float(t) for t in fm.pdam_terms(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma))
  assert abs(disadv - lhs) > 1e-3 and abs(m_ref) > 1e-4 and abs(m_hat) > 1e-4
