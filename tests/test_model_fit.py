"""The ensemble fit (docs/algorithm.md §1.3) recovers a known linear-Gaussian system and picks elites by holdout."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lazyrl
from lazyrl.engine import replay
from lazyrl.engine import ensemble, model_fit

OBS, ACT, N = 3, 2, 2000


def linear_system(seed=0, n=N, noise=0.05):
  rng = np.random.default_rng(seed)
  A = rng.normal(scale=0.3, size=(OBS + ACT, OBS))
  c = rng.normal(size=OBS + ACT)
  obs = rng.normal(size=(n, OBS))
  act = rng.uniform(-1, 1, size=(n, ACT))
  z = np.concatenate([obs, act], -1)
  delta = z @ A + noise * rng.normal(size=(n, OBS))
  reward = z @ c + noise * rng.normal(size=n)
  return A, c, dict(obs=obs, action=act, next_obs=obs + delta, reward=reward, done=np.zeros(n, bool))


def ring_of(data, storage):
  r = replay.init(storage, replay.transition_spec(OBS, ACT))
  return replay.add_batch(r, {k: jnp.asarray(v) for k, v in data.items()})


def config(**kw):
  base = dict(ensemble_size=5, num_elites=4, model_hidden_size=64, model_num_layers=2,
              model_batch_size=64, model_lr=3e-3, model_wd=0.0, patience=5)
  return lazyrl.make_config("halfcheetah", **(base | kw))


@pytest.fixture(scope="module")
def fitted():
  A, c, data = linear_system()
  cfg = config()
  ring = ring_of(data, storage=2500)  # storage larger than the data: masks must hold
  model = model_fit.init_model(cfg, jax.random.key(0), OBS, ACT)
  fit = jax.jit(model_fit.fit, static_argnums=0)
  model, metrics = fit(cfg, model, ring, jax.random.key(1))
  for i in range(2):  # more fit calls keep improving (Adam state persists)
    model, metrics = fit(cfg, model, ring, jax.random.key(2 + i))
  return A, c, cfg, model, metrics


def test_recovers_linear_gaussian_system(fitted):
  A, c, cfg, model, metrics = fitted
  rng = np.random.default_rng(9)
  obs = rng.normal(size=(500, OBS))
  act = rng.uniform(-1, 1, size=(500, ACT))
  z = np.concatenate([obs, act], -1)
  mean, logvar = model.predict(jnp.asarray(obs, jnp.float32), jnp.asarray(act, jnp.float32))  # the elites
  true = np.concatenate([z @ A, (z @ c)[:, None]], -1)
  err = np.mean((np.asarray(mean) - true) ** 2)
  assert err < 0.01 * np.var(true), (err, np.var(true))
  # predicted noise level ~ the true 0.05 std (log-variance ~ log 0.0025 = -6)
  assert -7.5 < float(np.median(np.asarray(logvar))) < -4.5
  assert float(metrics["model_train_epochs"]) >= cfg.patience
  assert np.isfinite(float(metrics["model_loss"]))


def test_early_stopping_and_cap():
  _, _, data = linear_system(n=400)
  cfg = config(num_epochs_train_model=2)
  model = model_fit.init_model(cfg, jax.random.key(0), OBS, ACT)
  _, m = jax.jit(model_fit.fit, static_argnums=0)(cfg, model, ring_of(data, 400), jax.random.key(1))
  assert float(m["model_train_epochs"]) == 2.0


def test_elites_are_the_best_holdout_members():
  """Sabotage two members; with training disabled they stay bad and must not be elites."""
  _, _, data = linear_system(n=500)
  cfg = config(model_lr=1e-12, patience=1, ensemble_size=6, num_elites=4)
  model = model_fit.init_model(cfg, jax.random.key(0), OBS, ACT)
  params = model.params
  params[-1] = {"w": params[-1]["w"].at[jnp.array([1, 3])].multiply(50.0), "b": params[-1]["b"]}
  model = model.replace(params=params)
  out, _ = jax.jit(model_fit.fit, static_argnums=0)(cfg, model, ring_of(data, 500), jax.random.key(1))
  elites = set(np.asarray(out.elites).tolist())
  assert elites.isdisjoint({1, 3}) and len(elites) == 4
  # and they are ordered by an independent holdout-style score on all data
  z = np.concatenate([data["obs"], data["action"]], -1)
  y = np.concatenate([data["next_obs"] - data["obs"], data["reward"][:, None]], -1)
  mean, _ = out.forward(out.normalizer(jnp.asarray(z, jnp.float32)))
  score = np.mean((np.asarray(mean) - y) ** 2, axis=(1, 2))
  assert elites == set(np.argsort(score)[:4].tolist())


def test_model_state_carries_the_config_bounds():
  """The log-variance bounds travel with the ensemble as static fields (not leaves): ``init_model``
  takes them from the config, a fit keeps them, and ``predict`` / ``sample`` use them."""
  cfg = config(model_min_logvar=-3.0, model_max_logvar=-1.0, num_epochs_train_model=1)
  model = model_fit.init_model(cfg, jax.random.key(0), OBS, ACT)
  assert (model.min_logvar, model.max_logvar) == (-3.0, -1.0)
  arrays = (model.params, model.opt_state, model.normalizer, model.elites)
  assert len(jax.tree.leaves(model)) == len(jax.tree.leaves(arrays))
  _, _, data = linear_system(n=200)
  out, _ = jax.jit(model_fit.fit, static_argnums=0)(cfg, model, ring_of(data, 200), jax.random.key(1))
  assert (out.min_logvar, out.max_logvar) == (-3.0, -1.0)
  obs, act = jnp.asarray(data["obs"][:8], jnp.float32), jnp.asarray(data["action"][:8], jnp.float32)
  x = out.normalizer(ensemble.inputs(obs, act))
  elites = ensemble.take_members(out.params, out.elites)
  mean, logvar = out.predict(obs, act)
  assert logvar.shape == (cfg.num_elites, 8, OBS + 1)
  want_mean, want_logvar = ensemble.forward(elites, x, -3.0, -1.0)
  np.testing.assert_array_equal(np.asarray(mean), np.asarray(want_mean))
  np.testing.assert_array_equal(np.asarray(logvar), np.asarray(want_logvar))
  assert not np.allclose(np.asarray(logvar), np.asarray(ensemble.forward(elites, x, -10.0, 0.5)[1]))
  key = jax.random.key(2)
  np.testing.assert_array_equal(
      np.asarray(out.sample(obs, act, key)[0]),
      np.asarray(ensemble.sample_next(out.params, out.normalizer, out.elites, obs, act, key, -3.0, -1.0)[0]))


@pytest.mark.parametrize("count", [1, 37, 100, 333, 500])
def test_holdout_score_chunked_matches_numpy(count):
  """The chunked score over ``idx[:count]`` equals a float64 numpy MSE of those rows, for chunk
  sizes that do and do not divide the width, and chunk 0 (one masked pass) agrees."""
  _, _, data = linear_system(n=600)
  cfg = config()
  model = model_fit.init_model(cfg, jax.random.key(3), OBS, ACT)
  x = jnp.asarray(np.concatenate([data["obs"], data["action"]], -1), jnp.float32)
  y = jnp.asarray(np.concatenate([data["next_obs"] - data["obs"], data["reward"][:, None]], -1), jnp.float32)
  idx = jnp.asarray(np.random.default_rng(0).permutation(600)[:500], jnp.int32)   # width 500
  params64 = [{k: np.asarray(v, np.float64) for k, v in layer.items()} for layer in model.params]
  h = np.asarray(x, np.float64)[np.asarray(idx)[:count]]
  h = np.broadcast_to(h, (cfg.ensemble_size,) + h.shape)
  for i, layer in enumerate(params64):
    h = h @ layer["w"] + layer["b"]
    if i < len(params64) - 1:
      h = h / (1.0 + np.exp(-h))  # silu (mbrl-lib's swish)
  want = np.mean((h[..., : OBS + 1] - np.asarray(y, np.float64)[np.asarray(idx)[:count]]) ** 2, axis=(1, 2))
  score = jax.jit(model_fit.holdout_score, static_argnums=4)
  for chunk in (0, 64, 100, 499, 500, 4096):
    got = np.asarray(score(model, x[idx], y[idx], jnp.int32(count), chunk))
    np.testing.assert_allclose(got, want, rtol=2e-5, err_msg=f"chunk {chunk}")


def test_fit_same_with_chunked_and_full_holdout():
  """model_score_chunk changes how the holdout is summed, not the fit: elites and epochs agree."""
  _, _, data = linear_system(n=700)
  ring = ring_of(data, 1000)
  outs = []
  for chunk in (0, 32):
    cfg = config(model_score_chunk=chunk, num_epochs_train_model=6)
    model = model_fit.init_model(cfg, jax.random.key(0), OBS, ACT)
    outs.append(jax.jit(model_fit.fit, static_argnums=0)(cfg, model, ring, jax.random.key(1)))
  (a, ma), (b, mb) = outs
  assert np.array_equal(np.asarray(a.elites), np.asarray(b.elites))
  assert float(ma["model_train_epochs"]) == float(mb["model_train_epochs"])
  np.testing.assert_allclose(float(ma["model_best_val_score"]), float(mb["model_best_val_score"]), rtol=1e-5)


@pytest.mark.parametrize("unroll", [3, 4])
def test_fit_unroll_does_the_same_steps(unroll):
  """``model_fit_unroll`` groups the minibatches in trips of the loop: the same steps in the same
  order (75 minibatches a model epoch: 4 leaves 3 to the remainder loop, 3 leaves none), so the
  same fit."""
  _, _, data = linear_system(n=6000)
  ring = ring_of(data, 6000)
  outs = []
  for u in (1, unroll):
    cfg = config(model_fit_unroll=u, num_epochs_train_model=3)
    model = model_fit.init_model(cfg, jax.random.key(0), OBS, ACT)
    outs.append(jax.jit(model_fit.fit, static_argnums=0)(cfg, model, ring, jax.random.key(1)))
  (a, ma), (b, mb) = outs
  assert np.array_equal(np.asarray(a.elites), np.asarray(b.elites))
  for k in ma:
    np.testing.assert_allclose(float(ma[k]), float(mb[k]), rtol=1e-4, err_msg=k)  # XLA fuses differently
  for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-3, atol=2e-5)  # 225 Adam steps of float32


@pytest.mark.parametrize("n,ratio", [(0, 0.2), (1, 0.2), (4, 0.2), (5, 0.2), (101, 0.2), (7, 0.0), (10, 0.35)])
def test_holdout_split_counts(n, ratio):
  """``holdout_split`` is docs/algorithm.md §1.3's split: the last ⌊n·ratio⌋ shuffled rows are the holdout, and
  an empty holdout scores the training rows (mbrl-lib), written here with Python integers."""
  cfg = config(validation_ratio=ratio)
  n_val = int(n * ratio)
  want = (n - n_val, n - n_val, n_val) if n_val > 0 else (n, 0, n)
  got = tuple(int(v) for v in model_fit.holdout_split(cfg, jnp.int32(n)))
  assert got == want
