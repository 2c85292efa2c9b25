"""LDS (docs/algorithm.md Part 3): real world, Riccati against numpy, losses against numpy loops, fits, loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.exact import lds as L
from lazyrl.exact.envs import lds


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


def np_lqr(A, B, Q, R, Qf):
  """`lqr_ltv` of the original, in numpy loops."""
  H = len(A)
  P = [None] * (H + 1)
  K = [None] * H
  P[H] = 0.5 * Qf
  for t in reversed(range(H)):
    K[t] = -np.linalg.inv(0.5 * R + B[t].T @ P[t + 1] @ B[t]) @ B[t].T @ P[t + 1] @ A[t]
    acl = A[t] + B[t] @ K[t]
    P[t] = 0.5 * Q + K[t].T @ (0.5 * R) @ K[t] + acl.T @ P[t + 1] @ acl
  return K, P


def np_cost(K, A, B):
  x, total = 0.1 * np.ones(5), 0.0
  for t in range(len(A)):
    u = K[t] @ x
    total += 0.5 * u @ u
    x = A[t] @ x + B[t] @ u
  return total + 0.5 * x @ x


def test_real_world_and_expert():
  A, B = (np.asarray(a) for a in lds.true_dynamics())
  np.testing.assert_array_equal(A[0], 0.5 * np.eye(5))
  np.testing.assert_array_equal(A[1], 1.5 * np.eye(5))
  np.testing.assert_array_equal(B[7][:, 0], [1, 0, 0, 0, 0])
  K_np, P_np = np_lqr(A, B, np.zeros((5, 5)), np.eye(1), np.eye(5))
  K, P = L.expert(lds.HORIZON)
  np.testing.assert_allclose(K, np.stack(K_np), rtol=1e-10, atol=1e-16)
  np.testing.assert_allclose(P, np.stack(P_np), rtol=1e-10, atol=1e-18)
  cost = float(L.real_rollout(K, lds.HORIZON)[2])
  np.testing.assert_allclose(cost, np_cost(K_np, A, B), rtol=1e-8)
  # docs/algorithm.md Part 3: the original's expert cost, and its closed-form floor 0.5·4·(0.1·0.75^50)² from the
  # four uncontrollable coordinates
  np.testing.assert_allclose(cost, 6.60466212752298e-15, rtol=1e-6)
  assert cost > 0.5 * 4 * (0.1 * 0.75 ** 50) ** 2


def test_initial_model_controller_cost():
  theta = lds.initial_params()
  A, B = lds.unpack(theta)
  np.testing.assert_array_equal(A, np.eye(5))
  np.testing.assert_array_equal(B[:, 0], [1, 0, 0, 0, 0])
  K, _ = L.controller(theta, lds.HORIZON)
  K_np, _ = np_lqr([np.eye(5)] * 100, [np.eye(5, 1)] * 100, np.zeros((5, 5)), np.eye(1), np.eye(5))
  At, Bt = (np.asarray(a) for a in lds.true_dynamics())
  np.testing.assert_allclose(L.real_rollout(K, lds.HORIZON)[2], np_cost(K_np, At, Bt), rtol=1e-9)


def _random_data(rng, N, J):
  data = {"x": jnp.asarray(rng.normal(size=(N, 5))), "u": jnp.asarray(rng.normal(size=(N, 1))),
          "x_next": jnp.asarray(rng.normal(size=(N, 5))), "t": jnp.asarray(rng.integers(0, 100, N))}
  P = rng.normal(size=(J, 101, 5, 5))
  return data, jnp.asarray(P + np.swapaxes(P, -1, -2))


def test_moment_loss_against_numpy_loops():
  rng = np.random.default_rng(0)
  N, J = 12, 4
  data, P = _random_data(rng, N, J)
  mask, P_mask = jnp.arange(N) < 9, jnp.arange(J) < 3
  theta = lds.initial_params() + 0.3 * jnp.asarray(rng.normal(size=30))
  A, B = (np.asarray(a) for a in lds.unpack(theta))
  per_j = []
  for j in range(3):
    errs = []
    for i in range(9):
      xn = np.asarray(data["x_next"][i])
      xh = A @ np.asarray(data["x"][i]) + B @ np.asarray(data["u"][i])
      Pj = np.asarray(P[j, int(data["t"][i]) + 1])
      errs.append((xn @ Pj @ xn - xh @ Pj @ xh) ** 2)
    per_j.append(np.mean(errs))
  ref = np.mean(per_j) + 0.01 * float(theta @ theta)
  np.testing.assert_allclose(lds.moment_loss(theta, data, mask, P, P_mask), ref, rtol=1e-12)
  stats = lds.moment_statistics(data, mask, P, P_mask)
  fast = lambda th: lds.moment_loss_from_statistics(th, stats, data["x"], data["u"])
  np.testing.assert_allclose(fast(theta), ref, rtol=1e-10)
  np.testing.assert_allclose(jax.grad(fast)(theta), jax.grad(lds.moment_loss)(theta, data, mask, P, P_mask),
                             rtol=1e-8, atol=1e-10)


def test_mle_fit_matches_least_squares():
  rng = np.random.default_rng(1)
  N = 300
  x, u = rng.normal(size=(N, 5)), rng.normal(size=(N, 1))
  A_true = rng.normal(size=(5, 5)) * 0.5
  xn = x @ A_true.T + u @ rng.normal(size=(1, 5)) + 0.01 * rng.normal(size=(N, 5))
  data = {"x": jnp.asarray(x), "u": jnp.asarray(u), "x_next": jnp.asarray(xn), "t": jnp.zeros(N, int)}
  from lazyrl.exact import buffer as buf_lib

  buf = buf_lib.Buffer(data, jnp.asarray(N))
  theta = jax.jit(lambda b: L.fit(L.LdsConfig(algo="sysid", gtol=1e-10), b, None, None))(buf)
  Z = np.concatenate([x, u], 1)
  W, *_ = np.linalg.lstsq(Z, xn, rcond=None)
  np.testing.assert_allclose(lds.predict(theta, data["x"], data["u"]), Z @ W, atol=1e-8)


def test_value_buffer_is_a_deque():
  buf, n = jnp.zeros((3, 1)), jnp.asarray(0)
  for v in range(1, 6):
    buf, n = L._push(buf, n, jnp.asarray([float(v)]))
  np.testing.assert_array_equal(buf[:, 0], [3, 4, 5])
  assert int(n) == 3


def test_loop_small_both_algorithms():
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  out = {a: L.run(L.LdsConfig(algo=a, num_iterations=2, samples_per_iteration=30), keys) for a in L.ALGOS}
  for a, (series, best) in out.items():
    c = np.asarray(series["real_cost"])
    assert c.shape == (2, 3) and np.all(np.isfinite(c))
    np.testing.assert_allclose(best, 6.60466212752298e-15, rtol=1e-6)
  np.testing.assert_allclose(out["sysid"][0]["real_cost"][:, 0], out["lamps-mm"][0]["real_cost"][:, 0])
  # LAMPS-MM reaches near-expert cost after a single fit
  assert np.all(np.asarray(out["lamps-mm"][0]["real_cost"])[:, 1:] < 2 * 6.61e-15)
