"""Helicopter dynamics (docs/algorithm.md §2.2) against an independent numpy reference, fitting, rollouts, loop."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lazyrl.exact import buffer as buf_lib
from lazyrl.exact import helicopter as H
from lazyrl.exact import helicopter_fit as hfit
from lazyrl.exact.control import FeedForwardController
from lazyrl.exact.envs import helicopter as heli


@pytest.fixture(autouse=True)
def x64():
  with jax.enable_x64(True):
    yield


# ---------------------------------------------------------------- numpy reference, written from docs/algorithm.md
def np_qmul(l, r):
  lx, ly, lz, lw = l
  rx, ry, rz, rw = r
  return np.array([lw * rx + lx * rw + ly * rz - lz * ry, lw * ry - lx * rz + ly * rw + lz * rx,
                   lw * rz + lx * ry - ly * rx + lz * rw, lw * rw - lx * rx - ly * ry - lz * rz])


def np_quat(a):
  th = np.linalg.norm(a)
  qv = a / 2 if th < 1e-4 else a / th * np.sin(th)
  return np.append(qv, np.sqrt(1 - qv @ qv))


def np_axis_angle(q):
  n = np.linalg.norm(q[:3])
  phi = 2 * np.arcsin(n)
  return np.zeros(3) if phi < 1e-6 else q[:3] / n * phi


def np_rotate(v, q):
  conj = q * np.array([-1, -1, -1, 1.0])
  return np_qmul(np_qmul(q, np.append(v, 0.0)), conj)[:3]


def np_step(x, u, th, dt=0.05, noise=None):
  uc = np.clip(u, -100, 100)
  v, p, w, a = x[:3], x[3:6], x[6:9], x[9:]
  q = np_quat(a)
  ub, vb, wb = np_rotate(v, q * np.array([-1, -1, -1, 1.0]))
  fb = np.array([th[13] * ub, th[14] + th[15] * vb, th[16] + th[17] * wb + th[18] * uc[3]])
  f = np_rotate(fb, q) + th[0] * np.array([0, 0, th[19]])
  tau = np.array([th[4] + th[5] * w[0] + th[6] * uc[0], th[7] + th[8] * w[1] + th[9] * uc[1],
                  th[10] + th[11] * w[2] + th[12] * uc[2]])
  if noise is not None:
    f, tau = f + noise[:3], tau + noise[3:]
  a_new = a + np_axis_angle(np_qmul(q, np_quat(w * dt)))
  return np.concatenate([v + dt * f / th[0], p + dt * v, w + dt * tau / th[1:4], a_new])


def test_true_params_match_spec():
  expected = [5, 0.3, 0.3, 0.3, 0, -1.041, 3.96, 0, -0.918, -2.763, 0, -0.774, 4.452, -0.24, 0, -0.6,
              -49.05, -0.0025, -137.5, 9.81]
  np.testing.assert_allclose(heli.TRUE_PARAMS, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("correct", [False, True])
def test_hover_is_an_equilibrium_of_true_model(correct):
  x = heli.step(jnp.zeros(12), jnp.zeros(4), jnp.asarray(heli.TRUE_PARAMS), correct_rotation=correct)
  np.testing.assert_allclose(x, np.zeros(12), atol=1e-13)
  # ... and not of a perturbed model
  th = jnp.asarray(heli.TRUE_PARAMS).at[16].add(1.0)
  assert np.abs(np.asarray(heli.step(jnp.zeros(12), jnp.zeros(4), th))).max() > 1e-3


def test_step_matches_numpy_reference():
  rng = np.random.default_rng(0)
  f = jax.jit(heli.step)
  for i in range(20):
    x = rng.normal(size=12) * (0.05 if i % 2 else 0.5)
    if i == 3:
      x[9:] = [3e-5, 0, 0]  # small-angle branch
    u = rng.normal(size=4) * (300 if i == 5 else 3)  # i = 5 exercises the ±100 clip
    th = heli.TRUE_PARAMS + rng.uniform(size=20)
    noise = 0.1 * rng.normal(size=6)
    np.testing.assert_allclose(f(jnp.asarray(x), jnp.asarray(u), jnp.asarray(th), 0.05, jnp.asarray(noise)),
                               np_step(x, u, th, 0.05, noise), rtol=1e-12, atol=1e-13)


def test_faithful_orientation_quirks():
  th = jnp.asarray(heli.TRUE_PARAMS)
  x = jnp.zeros(12).at[9].set(0.01)
  np.testing.assert_allclose(heli.step(x, jnp.zeros(4), th)[9:], [0.03, 0, 0], rtol=1e-12)  # ≈ 3a per step
  x = jnp.zeros(12).at[6].set(0.1)  # a rate alone adds ≈ 2ω·dt
  np.testing.assert_allclose(heli.step(x, jnp.zeros(4), th)[9:], [0.01, 0, 0], rtol=1e-5)


def test_correct_rotation_against_scipy():
  rng = np.random.default_rng(1)
  th = jnp.asarray(heli.TRUE_PARAMS)
  for _ in range(10):
    x = rng.normal(size=12)
    x[9:] *= 0.7
    a, w = x[9:], x[6:9]
    out = np.asarray(heli.step(jnp.asarray(x), jnp.zeros(4), th, correct_rotation=True))
    expected = (Rotation.from_rotvec(a) * Rotation.from_rotvec(w * 0.05)).as_rotvec()
    np.testing.assert_allclose(out[9:], expected, atol=1e-12)
    q = heli.quat_from_axis_angle(jnp.asarray(a), correct=True)
    v = rng.normal(size=3)
    np.testing.assert_allclose(heli.rotate_vector(jnp.asarray(v), q), Rotation.from_rotvec(a).apply(v),
                               atol=1e-12)


@pytest.mark.parametrize("correct", [False, True])
def test_fit_statistics_equal_direct_loss(correct):
  rng = np.random.default_rng(2)
  N = 64
  data = {"x": jnp.asarray(rng.normal(size=(N, 12)) * 0.3), "u": jnp.asarray(rng.normal(size=(N, 4)) * 60),
          "x_next": jnp.asarray(rng.normal(size=(N, 12)) * 0.3)}
  mask = jnp.arange(N) < 41
  stats = jax.jit(lambda d, m: hfit.fit_statistics(d, m, correct_rotation=correct))(data, mask)
  direct = jax.jit(jax.value_and_grad(lambda t: hfit.fit_loss(t, data, mask, correct_rotation=correct)))
  gram = jax.jit(jax.value_and_grad(lambda t: hfit.fit_loss_from_statistics(t, stats)))
  for _ in range(3):
    th = jnp.asarray(heli.TRUE_PARAMS + rng.uniform(size=20))
    (vg, gg), (vd, gd) = gram(th), direct(th)
    np.testing.assert_allclose(vg, vd, rtol=1e-11)
    np.testing.assert_allclose(gg, gd, rtol=1e-9, atol=1e-12)


def test_fit_model_recovers_noise_free_dynamics():
  rng = np.random.default_rng(3)
  N = 200
  x = jnp.asarray(rng.normal(size=(N, 12)) * 0.3)
  u = jnp.asarray(rng.normal(size=(N, 4)))
  th_star = jnp.asarray(heli.TRUE_PARAMS)
  data = {"x": x, "u": u, "x_next": jax.vmap(lambda a, b: heli.step(a, b, th_star))(x, u)}
  nominal = heli.nominal_params(jax.random.PRNGKey(0))
  mask = jnp.ones(N, bool)
  fit = jax.jit(lambda k: hfit.fit_model(data, mask, nominal, k, gtol=1e-9))
  th, loss = fit(jax.random.PRNGKey(1))
  assert float(hfit.fit_loss(nominal, data, mask)) > 1e-2
  assert float(loss) < 1e-9
  np.testing.assert_allclose(loss, hfit.fit_loss(th, data, mask), rtol=1e-6, atol=1e-14)


def test_real_rollout_early_stop_mask_and_cost():
  cfg = H.HelicopterConfig()
  Hn = cfg.horizon
  k = jnp.zeros((Hn, 4)).at[3, 0].set(10.0)  # |[x_3; u_3]| > 5 at t = 3
  ctrl = FeedForwardController(k, jnp.zeros((Hn, 4, 12)), jnp.zeros((Hn + 1, 12)), jnp.zeros((Hn, 4)),
                               jnp.asarray(1.0))
  key = jax.random.PRNGKey(5)
  xs, us, valid, cost = jax.jit(lambda c, kk: H.real_rollout(cfg, c, kk, True))(ctrl, key)
  noise = np.asarray(heli.sample_noise(key, (Hn,)))
  x, ref_cost = np.zeros(12), 0.0
  for t in range(4):
    u = np.asarray(k[t])
    ref_cost += 0.5 * x @ x + 0.5 + 0.5 * u @ u
    np.testing.assert_allclose(xs[t], x, atol=1e-13)
    x = np_step(x, u, heli.TRUE_PARAMS, 0.05, noise[t])
  np.testing.assert_array_equal(valid, np.arange(Hn) < 3)
  np.testing.assert_allclose(cost, ref_cost, rtol=1e-12)  # stage costs up to t = 3, no terminal cost
  _, _, valid_full, cost_full = jax.jit(lambda c, kk: H.real_rollout(cfg, c, kk, False))(ctrl, key)
  assert bool(valid_full.all()) and float(cost_full) > float(cost)


def test_sample_transitions_sources():
  cfg = H.HelicopterConfig(samples_per_iteration=50)
  nu = {"x": jnp.full((7, 12), 1.0), "u": jnp.full((7, 4), 1.0), "x_next": jnp.full((7, 12), 1.0)}
  xs = jnp.broadcast_to(-jnp.arange(101.0)[:, None], (101, 12))
  us = jnp.broadcast_to(-jnp.arange(100.0)[:, None], (100, 4))
  key = jax.random.PRNGKey(0)
  sample = jax.jit(H.sample_transitions, static_argnums=0)
  none = sample(cfg, nu, xs, us, jnp.zeros(100, bool), key)
  assert bool(jnp.all(none["x"] == 1.0))  # an empty rollout: everything from ν
  only = sample(dataclasses.replace(cfg, baseline_prob=0.0), nu, xs, us, jnp.arange(100) < 3, key)
  idx = -np.asarray(only["x"][:, 0])
  assert set(idx.astype(int)) <= {0, 1, 2} and len(set(idx.astype(int))) == 3
  np.testing.assert_array_equal(-np.asarray(only["x_next"][:, 0]), idx + 1)
  mixed = sample(cfg, nu, xs, us, jnp.arange(100) < 50, key)
  frac = float(jnp.mean(mixed["x"][:, 0] == 1.0))
  assert 0.2 < frac < 0.8


def test_buffer_append_and_mask():
  b = buf_lib.empty(5, {"x": jnp.zeros(2)})
  b = buf_lib.append(b, {"x": jnp.ones((3, 2))})
  b = buf_lib.append(b, {"x": 2 * jnp.ones((2, 2))})
  np.testing.assert_array_equal(b.data["x"][:, 0], [1, 1, 1, 2, 2])
  assert int(b.count) == 5 and bool(b.mask().all())


def test_experiment_loop_small():
  """LAMPS, two seeds, two iterations: shapes, LQR-call accounting, statistics against direct
  recomputation. (SysID differs only by its planner, iLQR, tested in test_lqr.py.)"""
  cfg = H.HelicopterConfig(algo="lamps", num_iterations=2, samples_per_iteration=20, num_eval_rollouts=3,
                           num_expert_rollouts=2)
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  series, best, calls_exp = H.run(cfg, keys)
  assert int(calls_exp) == 2
  for m in H.METRICS:
    assert series[m].shape == (2, 3)
  calls = np.asarray(series["lqr_calls"])
  assert np.all(calls[:, 0] >= 2)  # π₀ = iLQR on θ_nom: the hover pass + at least one more
  np.testing.assert_array_equal(np.diff(calls, axis=1), 1)  # one LQR call per LAMPS iteration
  assert np.all(np.asarray(best) > 50.5) and np.all(np.asarray(best) < 60)
  for m in ("real_cost", "model_cost", "expert_model_cost", "model_error"):
    assert np.all(np.isfinite(np.asarray(series[m])))
  # iteration-0 model error = ℓ(θ_nom) on ν, recomputed outside the loop (same key splits as run_seed)
  k_nom, k_nu = jax.random.split(keys[0], 5)[:2]
  expert = H.expert_controller(cfg)[0]
  nu = H.exploration_data(cfg, expert, k_nu)
  ref = hfit.fit_loss(heli.nominal_params(k_nom), nu, jnp.ones(nu["x"].shape[0], bool))
  np.testing.assert_allclose(series["model_error"][0, 0], ref, rtol=1e-10)
