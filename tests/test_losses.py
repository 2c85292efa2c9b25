"""Every loss of the engine against an independent numpy float64 computation (docs/algorithm.md §1.3, §1.4)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lazyrl
from lazyrl.engine import disadvantage, sac
from lazyrl.engine.networks import Networks, tanh_gaussian_sample
from lazyrl.engine import ensemble

OBS, ACT, H, B = 5, 3, 16, 32


def np_params(tree):
  return jax.tree.map(lambda x: np.asarray(x, np.float64), tree)


def np_mlp(p, names, x, final_linear=True):
  for i, n in enumerate(names):
    x = x @ p[n]["kernel"] + p[n]["bias"]
    if i < len(names) - 1 or not final_linear:
      x = np.maximum(x, 0.0)
  return x


def np_q(critic, obs, act):
  """The twin critic: both critics' layers in one module, with a leading axis of 2."""
  p = np_params(critic)["params"]["VmapCritic_0"]
  x = np.concatenate([obs, act], -1)
  twin = lambda i: {n: {k: v[i] for k, v in layer.items()} for n, layer in p.items()}
  return np.stack([np_mlp(twin(i), ["Dense_0", "Dense_1", "Dense_2"], x)[..., 0] for i in range(2)], -1)


def np_policy(actor, obs):
  p = np_params(actor)["params"]
  h = np.maximum(np.maximum(obs @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"], 0) @ p["Dense_1"]["kernel"]
                 + p["Dense_1"]["bias"], 0)
  mean = h @ p["Dense_2"]["kernel"] + p["Dense_2"]["bias"]
  log_std = np.clip(h @ p["Dense_3"]["kernel"] + p["Dense_3"]["bias"], -20, 2)
  return mean, log_std


def np_sample(actor, obs, key):
  mean, log_std = np_policy(actor, obs)
  xi = np.asarray(jax.random.normal(key, mean.shape), np.float64)
  x = mean + np.exp(log_std) * xi
  a = np.tanh(x)
  logn = -0.5 * xi ** 2 - log_std - 0.5 * np.log(2 * np.pi)
  return a, np.sum(logn - np.log(1 - a ** 2 + 1e-6), -1)


@pytest.fixture(scope="module")
def setup():
  config = lazyrl.make_config("halfcheetah", sac_hidden_size=H, sac_gamma=0.9)
  nets = Networks(OBS, ACT, H, deterministic=False)
  actor, critic = nets.init(jax.random.key(0))
  _, target = nets.init(jax.random.key(1))
  rng = np.random.default_rng(0)
  batch = dict(obs=rng.normal(size=(B, OBS)).astype(np.float32),
               action=rng.uniform(-1, 1, (B, ACT)).astype(np.float32),
               reward=rng.normal(size=B).astype(np.float32),
               next_obs=rng.normal(size=(B, OBS)).astype(np.float32),
               done=rng.uniform(size=B) < 0.3)
  return config, nets, actor, critic, target, batch


def test_tanh_gaussian_log_prob():
  rng = np.random.default_rng(1)
  mean = rng.normal(size=(7, ACT)).astype(np.float32)
  log_std = rng.uniform(-2, 1, (7, ACT)).astype(np.float32)
  key = jax.random.key(3)
  a, logp = tanh_gaussian_sample(jnp.asarray(mean), jnp.asarray(log_std), key)
  xi = np.asarray(jax.random.normal(key, mean.shape), np.float64)
  x = mean + np.exp(log_std.astype(np.float64)) * xi
  ref = np.sum(-0.5 * xi ** 2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(1 - np.tanh(x) ** 2 + 1e-6), -1)
  np.testing.assert_allclose(a, np.tanh(x), rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(logp, ref, rtol=1e-4, atol=1e-4)


def test_humanoid_log_prob_includes_the_action_scale():
  """Humanoid's actions span ±0.4 in the original env: log π is that of the scaled action,
  pranz24's ``log(action_scale·(1 − y²) + ε)``, in the networks the engine builds for humanoid;
  the ±1 envs keep scale 1."""
  from lazyrl.engine import mbrl  # pylint: disable=import-outside-toplevel
  from lazyrl.envs import registry  # pylint: disable=import-outside-toplevel
  assert registry.get_env_spec("humanoid").action_scale == 0.4
  assert all(registry.get_env_spec(e).action_scale == 1.0 for e in ("halfcheetah", "hopper", "walker2d", "ant"))
  spec = registry.get_env_spec("humanoid")
  nets = Networks(spec.observation_size, spec.action_size, 32, deterministic=False, action_scale=spec.action_scale)
  assert mbrl.components(lazyrl.make_config("humanoid")).networks.action_scale == 0.4
  params, _ = nets.init(jax.random.key(0))
  rng = np.random.default_rng(2)
  obs = rng.normal(size=(6, spec.observation_size)).astype(np.float32)
  key = jax.random.key(5)
  a, logp = nets.sample(params, jnp.asarray(obs), key)
  mean, log_std = (np.asarray(v, np.float64) for v in nets.actor.apply(params, jnp.asarray(obs)))
  xi = np.asarray(jax.random.normal(key, mean.shape), np.float64)
  x = mean + np.exp(log_std) * xi
  ref = np.sum(-0.5 * xi ** 2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(0.4 * (1 - np.tanh(x) ** 2) + 1e-6), -1)
  np.testing.assert_allclose(a, np.tanh(x), rtol=1e-5, atol=1e-6)
  np.testing.assert_allclose(logp, ref, rtol=5e-4, atol=1e-3)  # float32 tanh near saturation
  # against scale 1: 17·ln 2.5 higher where the actions are far from saturation
  _, logp1 = tanh_gaussian_sample(jnp.asarray(mean, jnp.float32), jnp.asarray(log_std, jnp.float32), key)
  np.testing.assert_allclose(np.asarray(logp) - np.asarray(logp1), 17 * np.log(2.5), atol=0.05)


def test_twin_critics_are_two_independent_pranz24_critics():
  """The twin critic's one module holds two critics drawn independently, each layer Xavier-uniform
  for its own (in, out) with zero biases (pranz24's init; the critics differ, so the min is not
  trivial)."""
  nets = Networks(OBS, ACT, 64, deterministic=False)
  _, critic = nets.init(jax.random.key(3))
  layers = critic["params"]["VmapCritic_0"]
  assert sorted(layers) == ["Dense_0", "Dense_1", "Dense_2"]
  for name, (fan_in, fan_out) in zip(sorted(layers), [(OBS + ACT, 64), (64, 64), (64, 1)]):
    kernel, bias = np.asarray(layers[name]["kernel"]), np.asarray(layers[name]["bias"])
    assert kernel.shape == (2, fan_in, fan_out) and bias.shape == (2, fan_out)
    limit = np.sqrt(6.0 / (fan_in + fan_out))
    assert np.all(np.abs(kernel) <= limit) and np.all(bias == 0)
    assert not np.allclose(kernel[0], kernel[1])
    if fan_in * fan_out >= 1000:  # uniform on ±limit: variance limit²/3
      np.testing.assert_allclose(kernel.var(axis=(1, 2)), limit ** 2 / 3, rtol=0.15)


def test_critic_loss(setup):
  config, nets, actor, critic, target, batch = setup
  key = jax.random.key(7)
  got = sac.make_critic_loss(config, nets)(critic, actor, target, 0.3, batch, key)
  a2, logp2 = np_sample(actor, batch["next_obs"], key)
  y = batch["reward"] + (1 - batch["done"]) * 0.9 * (np.min(np_q(target, batch["next_obs"], a2), -1) - 0.3 * logp2)
  q = np_q(critic, batch["obs"], batch["action"])
  ref = np.mean((q[:, 0] - y) ** 2) + np.mean((q[:, 1] - y) ** 2)
  np.testing.assert_allclose(got, ref, rtol=1e-4)


def test_standard_actor_loss(setup):
  config, nets, actor, critic, target, batch = setup
  key = jax.random.key(8)
  got, _ = sac.make_actor_loss(config, nets)(actor, critic, target, 0.25, batch, key)
  a, logp = np_sample(actor, batch["obs"], key)
  ref = np.mean(0.25 * logp - np.min(np_q(critic, batch["obs"], a), -1))
  np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-4)


def test_disadvantage_actor_loss(setup):
  """L = mean[α log π(ã|s_e) + min Q̄(s_e, a_e) − min Q(s_e, ã)] (docs/algorithm.md §1.4)."""
  config, nets, actor, critic, target, batch = setup
  key = jax.random.key(9)
  loss_fn = disadvantage.make_disadvantage_actor_loss(config, nets)
  got, _ = loss_fn(actor, critic, target, 0.2, batch, key)
  a, logp = np_sample(actor, batch["obs"], key)
  ref = np.mean(0.2 * logp + np.min(np_q(target, batch["obs"], batch["action"]), -1)
                - np.min(np_q(critic, batch["obs"], a), -1))
  np.testing.assert_allclose(got, ref, rtol=1e-4)
  # the baseline changes the value, not the gradient: same gradient as the standard SAC loss
  g_adv = jax.grad(lambda p: loss_fn(p, critic, target, 0.2, batch, key)[0])(actor)
  g_std = jax.grad(lambda p: sac.make_actor_loss(config, nets)(p, critic, target, 0.2, batch, key)[0])(actor)
  for x, y in zip(jax.tree.leaves(g_adv), jax.tree.leaves(g_std)):
    np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)


def test_alpha_loss():
  config = lazyrl.make_config("halfcheetah")  # target entropy -1
  logp = jnp.array([0.5, -2.0, 1.5])
  got = sac.make_alpha_loss(config)(jnp.float32(0.4), logp)
  np.testing.assert_allclose(got, -np.mean(0.4 * (np.array([0.5, -2.0, 1.5]) - 1.0)), rtol=1e-6)


def _np_forward(params, x, lo, hi):
  h = x
  for layer in params[:-1]:
    z = np.einsum("ebi,eio->ebo", h, layer["w"]) + layer["b"]
    h = z / (1 + np.exp(-z))
  out = np.einsum("ebi,eio->ebo", h, params[-1]["w"]) + params[-1]["b"]
  mean, raw = np.split(out, 2, -1)
  sp = lambda v: np.log1p(np.exp(-np.abs(v))) + np.maximum(v, 0)
  lv = hi - sp(hi - raw)
  return mean, lo + sp(lv - lo)


def test_ensemble_nll_and_mse():
  e, b, i, o = 3, 9, 6, 4
  params = ensemble.init_params(jax.random.key(0), e, i, o, 8, 2)
  params[-1]["b"] = params[-1]["b"] + 0.7  # move log-variances into the bounded region's bends
  rng = np.random.default_rng(0)
  x = rng.normal(size=(e, b, i)).astype(np.float32)
  y = rng.normal(size=(e, b, o)).astype(np.float32)
  mask = np.arange(b) < 7
  got = ensemble.nll_loss(params, jnp.asarray(x), jnp.asarray(y), jnp.asarray(mask), -10.0, 0.5)
  p64 = np_params(params)
  mean, lv = _np_forward(p64, x.astype(np.float64), -10.0, 0.5)
  per = ((mean - y) ** 2 * np.exp(-lv) + lv).mean(-1)[:, :7].mean(-1)
  np.testing.assert_allclose(got, per.sum() + 0.01 * o * 10.5, rtol=1e-4)
  got_mse = ensemble.mse_score(params, jnp.asarray(x), jnp.asarray(y), jnp.asarray(mask), -10.0, 0.5)
  np.testing.assert_allclose(got_mse, ((mean - y) ** 2).mean(-1)[:, :7].mean(-1), rtol=1e-4)
  assert np.all(lv <= 0.5) and np.all(lv >= -10.0)


def test_normalizer_matches_numpy():
  rng = np.random.default_rng(0)
  x = rng.normal(3.0, 2.0, size=(50, 4)).astype(np.float32)
  x[:, 3] = 1.5  # constant column: std 0 -> 1
  mask = np.arange(50) < 37
  n = ensemble.fit_normalizer(jnp.asarray(x), jnp.asarray(mask))
  ref_std = x[:37].astype(np.float64).std(0, ddof=1)
  ref_std[3] = 1.0
  np.testing.assert_allclose(n.mean, x[:37].astype(np.float64).mean(0), rtol=1e-5)
  np.testing.assert_allclose(n.std, ref_std, rtol=1e-4)


def test_model_sampling_splits_batch_among_elites():
  """Each row is predicted by exactly one elite; the batch splits evenly (docs/algorithm.md §1.3 sampling)."""
  e, obs, act = 4, 3, 2
  params = ensemble.init_params(jax.random.key(0), e, obs + act, obs + 1, 8, 2)
  # member m predicts delta = m (and no noise): identify which elite handled each row
  params[-1]["w"] = params[-1]["w"] * 0
  params[-1]["b"] = jnp.concatenate([jnp.broadcast_to(jnp.arange(e, dtype=jnp.float32)[:, None, None], (e, 1, obs + 1)),
                                     jnp.full((e, 1, obs + 1), -1e4)], -1)
  elites = jnp.array([1, 3], jnp.int32)
  o = jnp.zeros((10, obs))
  nxt, rew = ensemble.sample_next(params, ensemble.identity_normalizer(obs + act), elites, o,
                                  jnp.zeros((10, act)), jax.random.key(2), -10.0, 0.5)
  who = np.asarray(nxt[:, 0]).round(1)  # noise std is exp(-10/2)
  assert sorted(set(who.tolist())) == [1.0, 3.0]
  assert (who == 1.0).sum() == 5 and (who == 3.0).sum() == 5
  np.testing.assert_allclose(np.asarray(rew), who, atol=0.05)
