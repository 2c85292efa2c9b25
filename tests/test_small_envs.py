"""The small tasks (lazyrl.envs.small, docs/small_tasks.md): sizes, model termination functions
against mbrl-lib's / Brax's rules, the double pendulum's tip height against Brax's own, one LAMPS
epoch traced each."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax import base

import lazyrl
from lazyrl.envs import registry, small
from lazyrl.util.jax_utils import strong

from engine_helpers import assert_epoch_traces

SIZES = {"inverted_pendulum": (4, 1, 1000), "inverted_double_pendulum": (8, 1, 1000),
         "reacher": (11, 2, 50), "pusher": (23, 7, 100)}


def _done(name, obs) -> bool:
  return bool(registry.get_env_spec(name).termination(jnp.asarray(obs, jnp.float32)))


@pytest.mark.parametrize("name", sorted(SIZES))
def test_sizes_and_presets(name):
  env = registry.make_env(name, "mjx")
  spec = registry.get_env_spec(name)
  obs = jax.eval_shape(env.reset, jax.random.key(0)).obs
  assert (obs.shape[0], env.action_size, spec.episode_length) == SIZES[name]
  assert (spec.observation_size, spec.action_size) == SIZES[name][:2]
  for algo in lazyrl.ALGOS:
    cfg = lazyrl.make_config(name, algo)
    assert cfg.episode_length == spec.episode_length and cfg.num_steps % cfg.epoch_length == 0


def test_inverted_pendulum_termination_is_mbrl_libs():
  """mbrl-lib ``termination_fns.inverted_pendulum``: ``not (isfinite(o).all() and |o[1]| <= .2)``."""
  for angle, done in ((0.0, False), (0.19, False), (0.2, False), (-0.2, False), (0.2001, True),
                      (-0.21, True), (1.0, True)):
    assert _done("inverted_pendulum", [0.5, angle, -3.0, 7.0]) is done, angle
  for i in range(4):
    for bad in (np.nan, np.inf, -np.inf):
      o = np.zeros(4); o[i] = bad
      assert _done("inverted_pendulum", o), (i, bad)
  # large cart positions and velocities alone never end an episode
  assert not _done("inverted_pendulum", [5.0, 0.1, 100.0, -100.0])


def _double_obs(t1, t2, x=0.0, qd=(0.0, 0.0, 0.0)):
  return np.r_[x, np.sin(t1), np.sin(t2), np.cos(t1), np.cos(t2), qd]


def test_inverted_double_pendulum_termination_is_tip_height():
  """Done iff the tip height ``0.6 cos θ1 + 0.6 cos(θ1 + θ2) <= 1`` (gym's and Brax's rule)."""
  assert np.isclose(float(small.double_pendulum_tip_height(jnp.asarray(_double_obs(0.0, 0.0)))), 1.2)
  assert not _done("inverted_double_pendulum", _double_obs(0.0, 0.0, x=0.9, qd=(10.0, -10.0, 10.0)))
  rng = np.random.default_rng(0)
  for t1, t2 in rng.uniform(-1.5, 1.5, (200, 2)):
    y = 0.6 * np.cos(t1) + 0.6 * np.cos(t1 + t2)
    if abs(y - 1.0) > 1e-4:
      assert _done("inverted_double_pendulum", _double_obs(t1, t2)) is bool(y <= 1.0), (t1, t2, y)
  # across the boundary y = 1 (θ2 = 0: 1.2 cos θ1 = 1)
  t = float(np.arccos(1.0 / 1.2))
  assert np.isclose(0.6 * np.cos(t) + 0.6 * np.cos(t), 1.0)
  assert _done("inverted_double_pendulum", _double_obs(t + 1e-3, 0.0))
  assert not _done("inverted_double_pendulum", _double_obs(t - 1e-3, 0.0))
  for i in range(8):
    o = _double_obs(0.0, 0.0); o[i] = np.nan
    assert _done("inverted_double_pendulum", o), i


def test_double_pendulum_tip_height_matches_brax():
  """:func:`small.double_pendulum_tip_height` of the observation equals the height of Brax's own
  tip (``x.take(2).do(Transform(pos=[0, 0, .6])).pos[2]``, what Brax's step terminates on) on the
  kinematics of the observed ``q``. Brax's step reads ``x`` of MJX's last forward pass, made before
  the last substep's integration, so its ``done`` lags the observation by part of a step: away
  from the boundary ``y = 1`` the model termination equals Brax's ``done``."""
  env = registry.make_env("inverted_double_pendulum", "mjx")

  def tip_height(ps):
    return ps.x.take(2).do(base.Transform.create(pos=jnp.array([0.0, 0.0, 0.6]))).pos[2]

  @jax.jit
  def roll(key):
    def body(s, k):
      s = strong(env.step(s, jax.random.uniform(k, (1,), minval=-1, maxval=1)))
      fresh = env.pipeline_init(s.pipeline_state.q, s.pipeline_state.qd)  # kinematics of this q
      return s, (s.obs, tip_height(fresh), tip_height(s.pipeline_state), s.done)

    return jax.lax.scan(body, strong(env.reset(key)), jax.random.split(key, 60))[1]

  obs, brax_y, stale_y, brax_done = (np.asarray(a) for a in roll(jax.random.key(0)))
  ours = np.asarray(jax.vmap(small.double_pendulum_tip_height)(jnp.asarray(obs)))
  np.testing.assert_allclose(ours, brax_y, atol=1e-5)
  assert brax_y.min() < 1.0 < brax_y.max()  # the random actions topple it: both sides are checked
  term = np.asarray(jax.vmap(small.inverted_double_pendulum_termination)(jnp.asarray(obs)))
  np.testing.assert_array_equal(term, brax_y <= 1.0)
  np.testing.assert_array_equal(brax_done > 0.5, stale_y <= 1.0)
  far = np.abs(ours - 1.0) > 0.1
  assert far.sum() > 30
  np.testing.assert_array_equal(term[far], brax_done[far] > 0.5)


@pytest.mark.parametrize("name", ["reacher", "pusher"])
def test_manipulators_never_terminate(name):
  n = SIZES[name][0]
  for o in (np.zeros(n), np.full(n, 1e6), np.full(n, np.nan)):
    assert not _done(name, o)


@pytest.mark.parametrize("name", sorted(SIZES))
def test_every_small_env_traces_a_lamps_epoch(name):
  """Init and one epoch trace with the env's sizes and termination (``jax.eval_shape``); the
  compiled epoch runs and learns in tests/test_learning.py (inverted_pendulum) and in the small-task
  runs of results/small-tasks/."""
  assert_epoch_traces(name)


def test_evaluation_return_stops_at_the_first_done():
  """``evaluate``'s return against a plain loop that stops at the episode's end (float64 sum):
  an episode adds nothing after its first done, while the batch runs on for the other episodes."""
  from lazyrl.engine import mbrl  # pylint: disable=import-outside-toplevel
  cfg = lazyrl.make_config("inverted_double_pendulum", "mbpo", episode_length=200, sac_hidden_size=32,
                           model_hidden_size=16)
  state = jax.jit(lambda k: mbrl.init(cfg, k, None))(jax.random.key(3))
  key = jax.random.key(7)
  got = np.asarray(jax.jit(lambda s, k: mbrl.evaluate(cfg, s, k, 4)["returns"])(state, key))
  c = mbrl.components(cfg)
  step = jax.jit(lambda s: c.env.step(s, c.networks.mean_action(state.sac.actor_params, s.obs[None])[0]))
  reset = jax.jit(lambda k: mbrl.reset_env(cfg, k))
  want, lengths = [], []
  for k in jax.random.split(key, 4):
    s, total, t = reset(k), 0.0, 0
    while t < cfg.episode_length:
      s, t = step(s), t + 1
      total += float(s.reward)
      if float(s.done) > 0.5:
        break
    want.append(total); lengths.append(t)
  assert min(lengths) < cfg.episode_length  # the untrained policy ends episodes early
  np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
