"""PDAM estimators (lazyrl.engine.pdam, paper Lemma 4.1) against exact finite-MDP computations.

The deep diagnostics call the same pure functions with networks and the Gaussian ensemble; here
they get tabular callables (Q, V, E_{M̂}V as float64 arrays of a random finite MDP). With weights
equal to the exact occupancy of every (s, a, s') triple each estimator is an exact expectation, so
it must match lazyrl.exact.finite_mdp's exact PDAM terms (reward signs, module docstring of lazyrl.engine.pdam),
and the three terms, scaled as in the lemma, must add up to the true performance difference from
an independent numpy float64 reference (power series of state distributions).
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from lazyrl.exact import finite_mdp as fm
from lazyrl.engine import ensemble, pdam, values

from test_identities import _instance, np_occupancy, np_performance, sizes


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


def _tabular(M_hat, c, pi_hat, gamma):
  """Reward-sign tabular V, Q and model expectation of π̂ in M̂ (numpy linear solve)."""
  M_hat, c, pi_hat = (np.asarray(a, np.float64) for a in (M_hat, c, pi_hat))
  S = M_hat.shape[0]
  r = -c
  V = np.linalg.solve(np.eye(S) - gamma * np.einsum("sa,sat->st", pi_hat, M_hat), (pi_hat * r).sum(1))
  Q = r + gamma * M_hat @ V
  EV = M_hat @ V
  q = lambda s, a: jnp.asarray(Q)[s, a]
  v = lambda s: jnp.asarray(V)[s]
  model_value = lambda s, a: jnp.asarray(EV)[s, a]
  return q, v, model_value, V, Q


def _triples(M_star, d):
  """Every (s, a, s') with weight d(s, a)·M*(s'|s, a)."""
  S, A = d.shape
  s, a, s2 = np.meshgrid(np.arange(S), np.arange(A), np.arange(S), indexing="ij")
  w = np.asarray(d)[:, :, None] * np.asarray(M_star)
  return s.ravel(), a.ravel(), s2.ravel(), w.ravel()


@settings(max_examples=6, deadline=None)
@given(sizes)
def test_estimators_are_the_exact_pdam_terms(case):
  seed, S, A, gamma = case
  M_star, M_hat, c, rho, pi_hat, pi_ref = _instance(seed, S, A)
  q, v, model_value, V, Q = _tabular(M_hat, c, pi_hat, gamma)
  d_ref = np_occupancy(M_star, rho, pi_ref, gamma)
  d_hat = np_occupancy(M_star, rho, pi_hat, gamma)
  s, a, s2, w_ref = _triples(M_star, d_ref)
  w_hat = _triples(M_star, d_hat)[3]
  disadv = float(pdam.disadvantage(q, v, s, a, weight=w_ref))
  g_exp = float(pdam.gap_exploration(v, model_value, s, a, s2, weight=w_ref))
  g_pol = float(pdam.gap_policy(v, model_value, s, a, s2, weight=w_hat))
  # Each estimator against an exact expectation written out in numpy.
  Ms = np.asarray(M_star)
  np.testing.assert_allclose(disadv, (d_ref * (Q - V[:, None])).sum(), rtol=1e-10, atol=1e-12)
  gap = Ms @ V - np.asarray(M_hat) @ V  # E_{M*}V − E_{M̂}V, [S, A]
  np.testing.assert_allclose(g_pol, (d_hat * gap).sum(), rtol=1e-10, atol=1e-12)
  np.testing.assert_allclose(g_exp, -(d_ref * gap).sum(), rtol=1e-10, atol=1e-12)
  # The same terms in the paper's cost notation (lazyrl.exact.finite_mdp.pdam_terms), scaled as in the lemma.
  t_dis, t_ref, t_hat = (float(t) for t in fm.pdam_terms(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma))
  np.testing.assert_allclose(disadv / (1 - gamma), t_dis, rtol=1e-9, atol=1e-11)
  np.testing.assert_allclose(-gamma / (1 - gamma) * g_exp, t_ref, rtol=1e-9, atol=1e-11)
  np.testing.assert_allclose(-gamma / (1 - gamma) * g_pol, t_hat, rtol=1e-9, atol=1e-11)
  # They add up to the real performance difference (reward regret of π̂ against π' = cost difference).
  truth = np_performance(M_star, c, rho, pi_hat, gamma) - np_performance(M_star, c, rho, pi_ref, gamma)
  np.testing.assert_allclose(float(pdam.regret(disadv, g_pol, g_exp, gamma)), truth, rtol=1e-9, atol=1e-11)


def test_identity_fails_without_the_gaps():
  """The gap terms are needed: the disadvantage alone misses the performance difference."""
  M_star, M_hat, c, rho, pi_hat, pi_ref = _instance(3, 5, 3)
  gamma = 0.9
  q, v, model_value, _, _ = _tabular(M_hat, c, pi_hat, gamma)
  s, a, s2, w_ref = _triples(M_star, np_occupancy(M_star, rho, pi_ref, gamma))
  disadv = float(pdam.disadvantage(q, v, s, a, weight=w_ref))
  truth = np_performance(M_star, c, rho, pi_hat, gamma) - np_performance(M_star, c, rho, pi_ref, gamma)
  assert abs(disadv / (1 - gamma) - truth) > 1e-3


def test_sampled_batches_estimate_the_terms():
  """Unweighted batches drawn from the occupancies (as the deep buffers are used) and sampled
  policy actions (policy_value) estimate the exact terms within Monte-Carlo error."""
  M_star, M_hat, c, rho, pi_hat, pi_ref = _instance(7, 4, 2)
  gamma, n = 0.8, 200_000
  q, _, model_value, V, Q = _tabular(M_hat, c, pi_hat, gamma)
  pi = jnp.asarray(pi_hat)
  sample = lambda obs, k: (jax.random.categorical(k, jnp.log(pi[obs])), jnp.zeros(obs.shape))  # α = 0
  v_mc = lambda obs: values.policy_value(q, sample, obs, jax.random.PRNGKey(obs.shape[0]), 64)
  np.testing.assert_allclose(np.asarray(v_mc(jnp.arange(4))), V, atol=0.15 * np.abs(V).max())
  v = lambda s: jnp.asarray(V)[s]
  rng = np.random.default_rng(0)
  for d, estimator, sign in ((np_occupancy(M_star, rho, pi_ref, gamma), pdam.gap_exploration, -1.0),
                             (np_occupancy(M_star, rho, pi_hat, gamma), pdam.gap_policy, 1.0)):
    flat = rng.choice(d.size, size=n, p=d.ravel() / d.sum())
    s, a = np.unravel_index(flat, d.shape)
    u = rng.random(n)[:, None]
    s2 = np.minimum((u > np.cumsum(np.asarray(M_star)[s, a], axis=-1)).sum(-1), 3)
    per = (np.asarray(M_star) @ V - np.asarray(M_hat) @ V)
    exact = sign * (d * per).sum()
    est = float(estimator(v, model_value, s, a, s2))
    se = np.std(sign * (V[s2] - (np.asarray(M_hat) @ V)[s, a])) / np.sqrt(n)
    assert abs(est - exact) < 5 * se, (estimator.__name__, est, exact, se)
    if estimator is pdam.gap_exploration:
      dis = float(pdam.disadvantage(q, v, s, a))
      se = np.std(Q[s, a] - V[s]) / np.sqrt(n)
      assert abs(dis - (d * (Q - V[:, None])).sum()) < 5 * se


def test_gaussian_expected_value_closed_form():
  """E[V(s'')] for s'' = s + μ + σ·ε and V(x) = |x|² is |s + μ|² + Σσ² (uniform over members)."""
  key = jax.random.PRNGKey(0)
  obs = jnp.array([[0.5, -1.0], [2.0, 0.0], [0.0, 0.3]])
  mean = jnp.array([[[0.1, 0.2, 9.0]], [[-0.3, 0.0, 9.0]]]) + jnp.zeros((2, 3, 3))  # (members, B, obs+1)
  logvar = jnp.log(jnp.array([[[0.04, 0.25, 1.0]], [[0.01, 0.09, 1.0]]])) + jnp.zeros((2, 3, 3))
  draws = 20_000
  eps = jax.random.normal(key, (draws, 2, 3, 2), jnp.float64)
  nxt = ensemble.draw_next_obs(obs, mean, logvar, eps).reshape(draws * 2, 3, 2)
  v = lambda x: jnp.sum(x ** 2, -1)
  est = np.asarray(values.expected_value(v, nxt))
  mu, var = np.asarray(mean)[..., :2], np.exp(np.asarray(logvar))[..., :2]
  exact = np.mean(((np.asarray(obs) + mu) ** 2 + var).sum(-1), axis=0)
  np.testing.assert_allclose(est, exact, rtol=0.02)
  # Terminal draws count 0.
  assert np.allclose(values.expected_value(v, nxt, termination=lambda x: x[0] > -1e9), 0.0)
