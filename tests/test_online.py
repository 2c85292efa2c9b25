"""Hedge / FTL / FTRL (lazyrl.exact.online) against hand computations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.exact import online


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


def test_hedge_two_updates_by_hand():
  # w = [1/3, 1/3, 1/3]; ε = 0.9; losses (0.2, 0.5, 1.0) then (1.0, 0.0, 0.3).
  w = np.full(3, 1 / 3)
  w = w * np.exp(-0.9 * np.array([0.2, 0.5, 1.0]))
  w = w * np.exp(-0.9 * np.array([1.0, 0.0, 0.3]))
  expected = w / w.sum()
  state = online.hedge_init(3)
  np.testing.assert_allclose(online.hedge_probs(state), [1 / 3] * 3, rtol=1e-15)
  state = online.hedge_update(state, jnp.array([0.2, 0.5, 1.0]), 0.9)
  state = online.hedge_update(state, jnp.array([1.0, 0.0, 0.3]), 0.9)
  np.testing.assert_allclose(online.hedge_probs(state), expected, rtol=1e-13)
  # written out: p_0 ∝ exp(−0.9·1.2), p_1 ∝ exp(−0.45), p_2 ∝ exp(−1.17)
  raw = np.exp([-1.08, -0.45, -1.17])
  np.testing.assert_allclose(online.hedge_probs(state), raw / raw.sum(), rtol=1e-13)


def test_hedge_no_underflow_over_long_runs():
  state = online.hedge_init(2)
  for _ in range(200):  # cumulative exponent 0.9·500 = 450: exp(−450) underflows naive float32/64 weights
    state = online.hedge_update(state, jnp.array([2.5, 2.0]), 0.9)
  p = np.asarray(online.hedge_probs(state))
  assert np.all(np.isfinite(p))
  np.testing.assert_allclose(p[0], 1 / (1 + np.exp(0.9 * 200 * 0.5)), rtol=1e-10)


def test_hedge_sample_matches_probabilities():
  state = online.hedge_update(online.hedge_init(3), jnp.array([0.0, 1.0, 2.0]), 0.9)
  draws = jax.vmap(lambda k: online.hedge_sample(state, k))(jax.random.split(jax.random.PRNGKey(0), 40_000))
  freq = np.bincount(np.asarray(draws), minlength=3) / draws.shape[0]
  p = np.asarray(online.hedge_probs(state))
  np.testing.assert_allclose(freq, p, atol=4 * np.sqrt(p * (1 - p) / draws.shape[0]).max())


def test_ftl_and_ftrl():
  assert int(online.ftl_choice(jnp.array([3.0, 1.0, 2.0]))) == 1
  assert int(online.ftl_choice(jnp.array([1.0, 1.0]))) == 0
  assert int(online.ftrl_choice(jnp.array([3.0, 1.0, 2.0]), jnp.array([0.0, 5.0, 0.0]))) == 2
