"""Deep LAMPS-MM (lazyrl.engine.mm) and the PDAM diagnostics switch, on tiny configs.

* lamps-mm runs, fills its ring of value functions (masked until filled: no value term in epoch 0),
  adds a finite value-moment loss afterwards, and is traced once for all its epochs;
* lamps-mm with ``mm_weight=0`` is LAMPS bitwise, and turning the PDAM diagnostics off changes
  no training number (their PRNG key is folded off the state's key) and drops the ``pdam_*`` metrics;
* the value-moment loss against a numpy float64 reference on a hand-made ring and data batch, and
  its tanh-Gaussian-policy path (finite, zero with an empty ring, gradients reach the model).
"""
import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.engine.networks import Networks
from lazyrl.engine import mm, pdam
from lazyrl.engine import replay
from lazyrl.engine import ensemble, model_fit

from engine_helpers import counting_traces, exploration, single_init, single_step, tiny_config

ENV = "pointmaze"  # the cheapest physics to compile; the Gaussian-policy path is covered below


def _run(cfg, epochs, seed=3):
  state = single_init(cfg, jax.random.key(seed), exploration(ENV))
  out = []
  for _ in range(epochs):
    state, m = single_step(cfg, state)
    out.append({k: np.asarray(v) for k, v in jax.device_get(m).items()})
  return state, out


def _model(cfg, params):
  """``params`` as the ensemble the fit hands its extra loss (the loss reads ``forward``)."""
  members, in_size = params[0]["w"].shape[:2]
  return model_fit.ModelState(params=params, opt_state=(), normalizer=ensemble.identity_normalizer(in_size),
                              elites=jnp.arange(members, dtype=jnp.int32),
                              min_logvar=cfg.model_min_logvar, max_logvar=cfg.model_max_logvar)


def test_mm_weight_zero_is_lamps_and_diagnostics_change_nothing():
  """lamps-mm with mm_weight=0 and the diagnostics off = LAMPS with them on, bitwise.

  The LAMPS config is the one test_engine compiles (shared compiled program / persistent cache).
  """
  ref_state, ref = _run(tiny_config(ENV, "lamps"), 2)
  state, out = _run(tiny_config(ENV, "lamps-mm", mm_weight=0.0, pdam_diagnostics=False), 2)
  for e in range(2):
    assert set(pdam.METRICS) <= set(ref[e]) and all(np.isfinite(ref[e][k]) for k in pdam.METRICS)
    assert not any(k.startswith("pdam_") for k in out[e])
    assert set(out[e]) == set(ref[e]) - set(pdam.METRICS)
    for k in out[e]:
      np.testing.assert_array_equal(out[e][k], ref[e][k], err_msg=f"{k} epoch {e}")
  for a, b in zip(jax.tree.leaves((state.sac, state.model, state.rollouts, state.model_data, state.env_state)),
                  jax.tree.leaves((ref_state.sac, ref_state.model, ref_state.rollouts, ref_state.model_data,
                                   ref_state.env_state))):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  np.testing.assert_array_equal(jax.random.key_data(state.key), jax.random.key_data(ref_state.key))
  assert ref_state.mm_values is None  # no ring (no extra state) outside lamps-mm
  assert np.asarray(state.mm_values.filled).tolist() == [True, True, False, False, False]


def test_lamps_mm_epochs_ring_and_one_trace():
  """Two epochs (the rollout length and rollout buffer capacity change between them): one trace."""
  cfg = tiny_config(ENV, "lamps-mm", mm_num_values=2, pdam_action_samples=2)
  state = single_init(cfg, jax.random.key(3), exploration(ENV))  # the seed of _run
  assert not bool(state.mm_values.filled.any())
  filled, extra = [], []
  with counting_traces() as traces:
    for _ in range(2):
      state, m = single_step(cfg, state)
      m = jax.device_get(m)
      if not filled:
        first = {k: np.asarray(v) for k, v in m.items()}
      assert all(np.isfinite(float(v)) for v in m.values()), m
      assert set(pdam.METRICS) <= set(m)
      filled.append(np.asarray(state.mm_values.filled).tolist())
      extra.append(float(m["model_extra_loss"]))
  assert traces["lamps_step"] == 1, traces
  assert filled == [[True, False], [True, True]]
  assert extra[0] == 0.0 and extra[1] > 0  # masked until the first epoch end
  # so epoch 0 of lamps-mm (any mm_weight) is LAMPS's epoch 0, bitwise in this small config (in
  # larger ones XLA fuses the two programs' SAC updates differently: equal up to rounding, which
  # training amplifies; README "A note on epoch 0"): a gap at epoch 0 is noise, not value moment matching
  _, ref = _run(tiny_config(ENV, "lamps"), 1)
  for k, v in ref[0].items():
    if not k.startswith("pdam_"):
      np.testing.assert_array_equal(first[k], v, err_msg=k)
  # slot epoch % K holds the value function of the latest epoch
  for ring_leaf, leaf in zip(jax.tree.leaves(state.mm_values.actor_params), jax.tree.leaves(state.sac.actor_params)):
    np.testing.assert_array_equal(np.asarray(ring_leaf[1]), np.asarray(leaf))
  assert float(state.mm_values.alpha[1]) == float(state.sac.alpha)


def test_value_moment_loss_against_numpy():
  """mm.make_value_moment_loss on a 1-member, 1-layer 'ensemble' and a linear deterministic-like value."""
  cfg = tiny_config(ENV, "lamps-mm", mm_num_values=3, mm_weight=0.5, mm_model_samples=2,
                    mm_value_sampling="all")
  networks = Networks(4, 2, 16, deterministic=True)
  obs_size, act_size = networks.obs_size, networks.action_size
  key = jax.random.PRNGKey(0)
  actor0, critic0 = networks.init(key)
  ring = mm.init_ring(3, actor0, critic0)
  pushed = []
  for i in range(2):  # two of three slots filled
    a, c = networks.init(jax.random.PRNGKey(10 + i))
    ring = mm.push(ring, jnp.int32(i), a, c, jnp.float32(0.0))
    pushed.append((a, c))
  tspec = replay.transition_spec(obs_size, act_size)
  rng = np.random.default_rng(0)
  n = 6
  data = replay.add_batch(replay.init(8, tspec), dict(
      obs=rng.normal(size=(n, obs_size)), action=rng.uniform(-1, 1, (n, act_size)), reward=rng.normal(size=n),
      next_obs=rng.normal(size=(n, obs_size)), done=np.array([0, 0, 1, 0, 0, 0], bool)))
  params = ensemble.init_params(jax.random.PRNGKey(1), 2, obs_size + act_size, obs_size + 1, 8, 1)
  rows = jnp.array([[0, 1, 2, 3], [4, 5, 0, 1]])
  valid = jnp.array([True, True, True, False])
  x = jax.random.normal(jax.random.PRNGKey(2), (2, 4, obs_size + act_size))
  loss_fn = mm.make_value_moment_loss(cfg, networks, lambda o: o[0] > 2.5, ring, data, jax.random.PRNGKey(4))
  k = jax.random.PRNGKey(3)
  got = float(jax.jit(loss_fn)(_model(cfg, params), x, rows, valid, k))
  # Reference: the same draws (eps from the same key split), values by the deterministic actor.
  mean, logvar = (np.asarray(t, np.float64) for t in ensemble.forward(params, x, cfg.model_min_logvar,
                                                                         cfg.model_max_logvar))
  k_eps, _ = jax.random.split(k)
  eps = np.asarray(jax.random.normal(k_eps, (2, 2, 4, obs_size)), np.float64)
  d = {kk: np.asarray(v) for kk, v in data.data.items()}
  obs, nxt, done = d["obs"][np.asarray(rows)], d["next_obs"][np.asarray(rows)], d["done"][np.asarray(rows)]
  draws = obs + mean[..., :-1] + np.exp(0.5 * logvar[..., :-1]) * eps       # (S, E, B, obs)

  def value(a, c, o):
    o = jnp.asarray(o, jnp.float32)
    act = networks.mean_action(a, o)
    return np.asarray(jnp.min(networks.q_values(c, o, act), -1), np.float64)

  per = []
  for a, c in pushed:
    v_real = np.where(done, 0.0, value(a, c, nxt.reshape(-1, obs_size)).reshape(2, 4))
    v_draw = value(a, c, draws.reshape(-1, obs_size)).reshape(2, 2, 4)
    v_draw = np.where(draws[..., 0] > 2.5, 0.0, v_draw).mean(0)
    err = np.abs(v_real - v_draw)
    per.append((err * np.asarray(valid)).sum(-1) / 3.0)                    # (E,)
  want = 0.5 * np.sum(np.mean(per, axis=0))
  np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
  # The gradient reaches the model (the ring is a constant of the loss).
  g = jax.jit(jax.grad(lambda p: loss_fn(_model(cfg, p), x, rows, valid, k)))(params)
  assert all(np.isfinite(np.asarray(l)).all() for l in jax.tree.leaves(g))
  assert any(np.abs(np.asarray(l)).sum() > 0 for l in jax.tree.leaves(g))
  # The ring wraps: a third and fourth push overwrite slots 2 and 0.
  for i in (2, 3):
    ring = mm.push(ring, jnp.int32(i), actor0, critic0, jnp.float32(i))
  assert np.asarray(ring.alpha).tolist() == [3.0, 0.0, 2.0] and bool(ring.filled.all())


def test_value_moment_loss_gaussian_policy():
  """The tanh-Gaussian path (halfcheetah networks): finite loss, zero with an empty ring, gradients."""
  cfg = tiny_config("halfcheetah", "lamps-mm", mm_num_values=2)
  networks = Networks(5, 3, 16, deterministic=False)
  o, a = networks.obs_size, networks.action_size
  actor, critic = networks.init(jax.random.PRNGKey(0))
  rng = np.random.default_rng(1)
  data = replay.add_batch(replay.init(8, replay.transition_spec(o, a)), dict(
      obs=rng.normal(size=(8, o)), action=rng.uniform(-1, 1, (8, a)), reward=rng.normal(size=8),
      next_obs=rng.normal(size=(8, o)), done=np.zeros(8, bool)))
  params = ensemble.init_params(jax.random.PRNGKey(1), 2, o + a, o + 1, 8, 1)
  x = jax.random.normal(jax.random.PRNGKey(2), (2, 4, o + a))
  rows, valid, k = jnp.array([[0, 1, 2, 3], [4, 5, 6, 7]]), jnp.ones(4, bool), jax.random.PRNGKey(3)
  empty = mm.init_ring(2, actor, critic)
  full = mm.push(empty, jnp.int32(0), actor, critic, jnp.float32(0.2))

  @jax.jit
  def value_and_grad(ring):
    fn = mm.make_value_moment_loss(cfg, networks, lambda s: jnp.bool_(False), ring, data, jax.random.PRNGKey(4))
    return jax.value_and_grad(lambda p: fn(_model(cfg, p), x, rows, valid, k))(params)

  zero, _ = value_and_grad(empty)
  loss, g = value_and_grad(full)
  assert float(zero) == 0.0 and np.isfinite(float(loss)) and float(loss) > 0
  assert any(np.abs(np.asarray(l)).sum() > 0 for l in jax.tree.leaves(g))


def _deterministic_ring_and_data(num_values=3, filled=2, n=11, storage=16):
  networks = Networks(4, 2, 16, deterministic=True)
  o, a = networks.obs_size, networks.action_size
  actor0, critic0 = networks.init(jax.random.PRNGKey(0))
  ring = mm.init_ring(num_values, actor0, critic0)
  for i in range(filled):
    ring = mm.push(ring, jnp.int32(i), *networks.init(jax.random.PRNGKey(10 + i)), jnp.float32(0.0))
  rng = np.random.default_rng(0)
  data = replay.add_batch(replay.init(storage, replay.transition_spec(o, a)), dict(
      obs=rng.normal(size=(n, o)), action=rng.uniform(-1, 1, (n, a)), reward=rng.normal(size=n),
      next_obs=rng.normal(size=(n, o)), done=rng.uniform(size=n) < 0.3))
  return networks, ring, data


def test_real_values_chunks_match_direct_values():
  """real_values = (1 − done)·V_k(s') of every filled row for every slot, for chunks that do and do
  not divide the filled size (and exceed it); rows past ``size`` are 0."""
  networks, ring, data = _deterministic_ring_and_data()
  nxt, done = np.asarray(data.data["next_obs"]), np.asarray(data.data["done"])
  want = np.zeros((3, 16))
  for k in range(3):
    a = jax.tree.map(lambda x: x[k], ring.actor_params)
    c = jax.tree.map(lambda x: x[k], ring.critic_params)
    v = np.asarray(jnp.min(networks.q_values(c, nxt, networks.mean_action(a, nxt)), -1))
    want[k, :11] = np.where(done[:11], 0.0, v[:11])
  for chunk in (1, 4, 5, 11, 64):
    got = jax.jit(mm.real_values, static_argnums=(0, 4))(networks, ring, data, jax.random.PRNGKey(1), chunk)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6, atol=1e-6, err_msg=f"chunk {chunk}")


def test_one_value_sampling_is_an_unbiased_estimate_of_all():
  """mm_value_sampling="one": each minibatch's loss is one filled slot's term (so its mean over keys
  is the "all" loss); with one slot filled it equals "all"; an empty ring gives 0."""
  networks, ring, data = _deterministic_ring_and_data()
  params = ensemble.init_params(jax.random.PRNGKey(1), 2, 6, 5, 8, 1)
  rows = jnp.array([[0, 1, 2, 3], [4, 5, 6, 10]])
  valid = jnp.array([True, True, True, False])
  x = jax.random.normal(jax.random.PRNGKey(2), (2, 4, 6))
  kw = dict(mm_num_values=3, mm_weight=0.5)

  def losses(sampling, r, keys):
    cfg = tiny_config(ENV, "lamps-mm", mm_value_sampling=sampling, **kw)
    fn = mm.make_value_moment_loss(cfg, networks, lambda o: o[0] > 2.5, r, data, jax.random.PRNGKey(4))
    return np.asarray(jax.jit(jax.vmap(lambda k: fn(_model(cfg, params), x, rows, valid, k)))(keys))

  keys = jax.random.split(jax.random.PRNGKey(7), 400)
  # per-slot terms: "all" over a ring holding only slot k (the draws s'' share the key's eps)
  per_slot = []
  for k in range(2):
    only = ring.replace(filled=jnp.arange(3) == k)
    per_slot.append(losses("all", only, keys))
    np.testing.assert_allclose(losses("one", only, keys), per_slot[-1], rtol=1e-6)
  one, every = losses("one", ring, keys), losses("all", ring, keys)
  np.testing.assert_allclose(every, (per_slot[0] + per_slot[1]) / 2, rtol=1e-5)
  picked_0 = np.isclose(one, per_slot[0], rtol=1e-6)
  assert np.all(picked_0 | np.isclose(one, per_slot[1], rtol=1e-6))  # always one filled slot's term
  assert 0.4 < picked_0.mean() < 0.6                                  # uniformly over the 2 filled
  assert float(np.max(np.abs(per_slot[0] - per_slot[1]))) > 1e-3       # the test can tell them apart
  empty = ring.replace(filled=jnp.zeros(3, bool))
  assert np.all(losses("one", empty, keys[:4]) == 0.0)
