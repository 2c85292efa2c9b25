"""Environments (docs/algorithm.md §1.1): layouts, termination functions, the fast MJX reset, one LAMPS epoch traced each
(compiled and run for hopper in test_engine.py)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lazyrl.envs import locomotion, registry
from lazyrl.util.jax_utils import strong

from engine_helpers import assert_epoch_traces

SIZES = {"halfcheetah": (17, 6), "hopper": (11, 3), "walker2d": (17, 6), "ant": (27, 8),
         "humanoid": (45, 17), "pointmaze": (4, 2)}


@pytest.mark.parametrize("name", sorted(SIZES))
def test_observation_and_action_sizes(name):
  env = registry.make_env(name, "mjx")
  spec = registry.get_env_spec(name)
  obs = jax.eval_shape(env.reset, jax.random.key(0)).obs
  assert obs.shape == (SIZES[name][0],) == (spec.observation_size,)
  assert env.action_size == SIZES[name][1] == spec.action_size


def test_termination_functions():
  o = np.zeros(17, np.float32)
  assert not bool(locomotion.no_termination(jnp.asarray(o)))
  hop = np.zeros(11, np.float32); hop[0] = 1.2
  assert not bool(locomotion.hopper_termination(jnp.asarray(hop)))
  for i, v in ((0, 0.6), (1, 0.3), (5, 150.0), (3, np.nan)):
    bad = hop.copy(); bad[i] = v
    assert bool(locomotion.hopper_termination(jnp.asarray(bad))), (i, v)
  w = np.zeros(17, np.float32); w[0] = 1.2
  assert not bool(locomotion.walker2d_termination(jnp.asarray(w)))
  for i, v in ((0, 0.7), (0, 2.1), (1, 1.2), (1, -1.2)):
    bad = w.copy(); bad[i] = v
    assert bool(locomotion.walker2d_termination(jnp.asarray(bad)))
  a = np.zeros(27, np.float32); a[0] = 0.5
  assert not bool(locomotion.ant_termination(jnp.asarray(a)))
  for v in (0.1, 1.1, np.inf):
    bad = a.copy(); bad[0] = v
    assert bool(locomotion.ant_termination(jnp.asarray(bad)))
  h = np.zeros(45, np.float32)
  assert [bool(locomotion.humanoid_termination(jnp.asarray(np.r_[z, h[1:]]))) for z in (0.9, 1.4, 2.1)] == [True, False, True]


def test_unknown_env_and_backend():
  with pytest.raises(ValueError, match="valid choices"):
    registry.get_env_spec("cartpole")
  with pytest.raises(ValueError, match="valid choices: mjx"):
    registry.make_env("pointmaze", "spring")


def _opt(env):
  while isinstance(env, registry.Wrapper):
    env = env.env
  o = env.sys.opt
  return int(o.solver), int(o.iterations), int(o.ls_iterations), int(o.disableflags)


def test_fast_mjx_solver_is_brax_ant_setting_for_every_env():
  """``mjx_solver="fast"`` gives an env exactly the options Brax sets for ant (so ant is unchanged),
  also under a wrapper (the options must land on the inner env, which steps, not on the wrapper)."""
  assert _opt(registry.make_env("ant", "mjx", "fast")) == _opt(registry.make_env("ant", "mjx"))
  hc_brax, hc_fast = _opt(registry.make_env("halfcheetah", "mjx")), _opt(registry.make_env("halfcheetah", "mjx", "fast"))
  assert hc_brax[1:3] == (4, 50) and hc_fast[:3] == _opt(registry.make_env("ant", "mjx"))[:3] == (2, 1, 4)
  assert hc_fast[3] & int(registry.mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
  b, o = locomotion._LOCOMOTION["hopper"][:2]
  registry.register(registry.EnvSpec(name="_wrapped_hopper", termination=locomotion.no_termination,
                                     make=lambda backend: locomotion.TruncateObservation(locomotion._make(b, o, backend), 5),
                                     observation_size=5, action_size=3))
  try:
    wrapped = registry.make_env("_wrapped_hopper", "mjx", "fast")
    assert _opt(wrapped)[1:3] == (1, 4) and "sys" not in vars(wrapped)
  finally:
    registry._REGISTRY.pop("_wrapped_hopper")
  with pytest.raises(ValueError, match="valid choices: brax, fast"):
    registry.make_env("hopper", "mjx", "newton")
  with pytest.raises(ValueError, match="needs backend 'mjx'"):
    registry.make_env("hopper", "generalized", "fast")


def test_fast_reset_gives_brax_trajectories():
  """The kinematic MJX reset leaves trajectories unchanged (hopper reads x.pos in its obs)."""
  b, o = locomotion._LOCOMOTION["hopper"][:2]
  full = locomotion._make(b, o, "mjx", fast_reset=False)
  fast = locomotion._make(b, o, "mjx")

  def roll(env, key):
    s = strong(env.reset(key))
    def body(s, k):
      s = strong(env.step(s, jax.random.uniform(k, (env.action_size,), minval=-1, maxval=1)))
      return s, (s.obs, s.reward)
    return (s.obs,) + jax.lax.scan(body, s, jax.random.split(jax.random.key(1), 15))[1]

  for x, y in zip(jax.jit(lambda k: roll(full, k))(jax.random.key(3)), jax.jit(lambda k: roll(fast, k))(jax.random.key(3))):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", sorted(SIZES))
def test_every_env_traces_a_lamps_epoch(name):
  assert_epoch_traces(name, **({"episode_length": 15, "epoch_length": 20} if name == "pointmaze" else {}))


# Compiled and run: hopper, a terminating locomotion env, in tests/test_engine.py (its counts);
# pointmaze in most run tests; the others are traced above and compile in the benchmarks.
