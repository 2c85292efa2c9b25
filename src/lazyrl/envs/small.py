"""Small Brax MuJoCo tasks on which every algorithm learns in minutes on a laptop CPU.

Brax's own env classes, unchanged (dynamics, rewards, real-env termination, observations and the
``[-1, 1]`` action convention are Brax's; on MJX the reset is lazyrl's kinematic one,
``lazyrl.envs.locomotion._kinematic_init``, which gives the same trajectories):

========================  ====  ===  =======  ==============================================
lazyrl / Brax name        obs   act  episode  model termination (``EnvSpec.termination``)
========================  ====  ===  =======  ==============================================
inverted_pendulum         4     1    1000     ``|o[1]| > 0.2`` or not finite (mbrl-lib)
inverted_double_pendulum  8     1    1000     tip height ``<= 1`` or not finite (gym's rule)
reacher                   11    2    50       never
pusher                    23    7    100      never
========================  ====  ===  =======  ==============================================

* ``inverted_pendulum``: obs ``[cart x, pole angle, cart v, pole angular v]`` (``q, qd``);
  reward 1 per step, also on the terminating step, so a perfect episode returns 1000. Brax ends an
  episode when ``|o[1]| > 0.2`` (the pole angle, rad); the model termination is mbrl-lib's
  ``termination_fns.inverted_pendulum`` (done unless all finite and ``|o[1]| <= 0.2``).
* ``inverted_double_pendulum``: obs ``[cart x, sin θ1, sin θ2, cos θ1, cos θ2, clip(qd, ±10)]``
  (θ2 is the second pole's angle relative to the first). Brax (as gym's InvertedDoublePendulum)
  ends an episode when the height of the second pole's tip ``y <= 1``; the poles are 0.6 long on
  a cart at height 0, so ``y = 0.6 cos θ1 + 0.6 cos(θ1 + θ2) = 0.6 (o[3] + o[3] o[4] − o[1] o[2])``
  is exactly a function of the observation: the model termination applies gym's rule to that
  height (plus mbrl-lib's not-finite guard; mbrl-lib ships no rule for this env).
  :func:`double_pendulum_tip_height` is checked against Brax's own tip in the tests.
* ``reacher`` (obs: cos / sin of the 2 joint angles, target xy, fingertip velocity xy, fingertip −
  target xyz) and ``pusher`` (7 joint angles, 7 joint velocities, fingertip, object and goal
  xyz) never terminate.

Episode lengths: Brax's envs have no time limit of their own (``brax.envs.create`` wraps every env
with ``episode_length=1000``, and the docstrings of all four say 1000); lazyrl uses gym's
``max_episode_steps``: InvertedPendulum 1000, InvertedDoublePendulum 1000, Reacher 50, Pusher 100.

Backends: all four of Brax's (``mjx``, ``generalized``, ``positional``, ``spring``); on
``positional`` / ``spring`` Brax itself changes the timestep and ``n_frames`` (and the reacher /
pusher gears), so only ``mjx`` and ``generalized`` run the MuJoCo model as written.

Exploration data: ``inverted_pendulum``'s default ν comes from its shipped Brax-PPO expert, as
for the paper's tasks (docs/small_tasks.md). Without an expert (the other three, until theirs ship):
:func:`lqr_policy` is an LQR controller for the two pendulums, from a finite-difference
linearisation of the real env's own step about the upright equilibrium (nothing hand-tuned), and
:func:`rollout_dataset` rolls a policy out in the real env (with Gaussian action noise) into the
D4RL arrays that :func:`lazyrl.datasets.format.from_arrays` takes.
"""
from __future__ import annotations

import functools
import math
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.envs import locomotion, registry
from lazyrl.util.jax_utils import strong, tree_where

POLE_LENGTH = 0.6          # both poles of Brax's inverted_double_pendulum.xml
TIP_HEIGHT_LIMIT = 1.0     # gym / Brax: the episode ends when the tip height y <= 1
POLE_ANGLE_LIMIT = 0.2     # rad; Brax / gym / mbrl-lib inverted pendulum


def inverted_pendulum_termination(next_obs: jax.Array) -> jax.Array:
  """mbrl-lib ``termination_fns.inverted_pendulum``: done unless finite and ``|o[1]| <= 0.2``."""
  alive = jnp.all(jnp.isfinite(next_obs)) & (jnp.abs(next_obs[1]) <= POLE_ANGLE_LIMIT)
  return ~alive


def double_pendulum_tip_height(obs: jax.Array) -> jax.Array:
  """Height of the second pole's tip from an observation: ``0.6 cos θ1 + 0.6 cos(θ1 + θ2)``."""
  s1, s2, c1, c2 = obs[..., 1], obs[..., 2], obs[..., 3], obs[..., 4]
  return POLE_LENGTH * (c1 + c1 * c2 - s1 * s2)


def inverted_double_pendulum_termination(next_obs: jax.Array) -> jax.Array:
  """gym's InvertedDoublePendulum rule on the observation: done iff tip height ``y <= 1`` (or the
  observation is not finite)."""
  alive = jnp.all(jnp.isfinite(next_obs)) & (double_pendulum_tip_height(next_obs) > TIP_HEIGHT_LIMIT)
  return ~alive


# name: (observation size, action size, episode length, termination, observation layout)
SMALL = {
    "inverted_pendulum": (4, 1, 1000, inverted_pendulum_termination, "brax-inverted_pendulum:q+qd"),
    "inverted_double_pendulum": (8, 1, 1000, inverted_double_pendulum_termination,
                                 "brax-inverted_double_pendulum:x+sin(q[1:])+cos(q[1:])+clip(qd,10)"),
    "reacher": (11, 2, 50, locomotion.no_termination,
                "brax-reacher:cos(q[:2])+sin(q[:2])+target+tip_vel[:2]+tip-target"),
    "pusher": (23, 7, 100, locomotion.no_termination, "brax-pusher:q[:7]+qd[:7]+tip+object+goal"),
}

for _name, (_obs, _act, _length, _term, _layout) in SMALL.items():
  registry.register(registry.EnvSpec(
      name=_name, make=functools.partial(locomotion._make, _name, _obs),  # pylint: disable=protected-access
      termination=_term, observation_size=_obs, action_size=_act, episode_length=_length,
      observation_layout=_layout))


# ---- a stabilising controller for the pendulums (exploration data without an expert) -------------

def observation_to_state(name: str, obs: jax.Array) -> jax.Array:
  """``(q, qd)`` of a pendulum from its observation (the double pendulum's angles by atan2)."""
  if name == "inverted_pendulum":
    return obs
  if name == "inverted_double_pendulum":
    angles = jnp.arctan2(obs[..., 1:3], obs[..., 3:5])
    return jnp.concatenate([obs[..., :1], angles, obs[..., 5:8]], axis=-1)
  raise ValueError(f"no stabilising controller for env {name!r}; valid choices: "
                   "inverted_pendulum, inverted_double_pendulum")


def linearise(name: str, eps: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
  """``(A, B)`` of ``x' = A x + B u`` about the upright rest state ``x = 0`` (``x = (q, qd)``,
  ``u`` the env's action in ``[-1, 1]``), by central differences of the real MJX env's step."""
  env = registry.make_env(name, "mjx")
  nq = env.sys.q_size()
  n, m = 2 * nq, env.action_size

  @jax.jit
  def steps(dirs):
    template = env.reset(jax.random.key(0))  # its pipeline state is replaced; its info is kept

    def f(d):
      ps = env.pipeline_init(d[:nq], d[nq:n])
      nxt = env.step(template.replace(pipeline_state=ps), d[n:])
      return jnp.concatenate([nxt.pipeline_state.q, nxt.pipeline_state.qd])

    return jax.vmap(f)(dirs)

  dirs = np.concatenate([np.eye(n + m), -np.eye(n + m)]) * eps
  out = np.asarray(steps(jnp.asarray(dirs, jnp.float32)), np.float64)
  jac = (out[: n + m] - out[n + m:]).T / (2 * eps)  # (n, n + m)
  return jac[:, :n], jac[:, n:]


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
             iterations: int = 5000) -> np.ndarray:
  """Discrete infinite-horizon LQR gain ``K`` (``u = −K x``) by Riccati iteration."""
  p = q.copy()
  for _ in range(iterations):
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    p_next = q + a.T @ p @ (a - b @ k)
    if np.allclose(p_next, p, rtol=1e-10, atol=1e-10):
      p = p_next
      break
    p = p_next
  return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


@functools.lru_cache(maxsize=None)
def _pendulum_gain(name: str) -> np.ndarray:
  a, b = linearise(name)
  n = a.shape[0]
  q = np.eye(n)
  q[: n // 2, : n // 2] *= 10.0   # positions (cart and angles) weigh more than velocities
  return lqr_gain(a, b, q, np.eye(b.shape[1]) * 1.0)


def lqr_policy(name: str) -> Callable[[jax.Array], jax.Array]:
  """``policy(obs) -> action``: the clipped LQR controller of a pendulum (stabilises it upright)."""
  gain = jnp.asarray(_pendulum_gain(name), jnp.float32)
  return lambda obs: jnp.clip(-gain @ observation_to_state(name, obs), -1.0, 1.0)


def rollout_dataset(name: str, policy: Callable[[jax.Array], jax.Array], samples: int,
                    key: jax.Array, action_noise: float = 0.0, streams: int = 1,
                    backend: str = "mjx") -> dict[str, np.ndarray]:
  """Rolls ``policy`` (plus ``N(0, action_noise²)``, clipped to ``[-1, 1]``) out in the real env.

  ``streams`` independent streams of ``ceil(samples / streams)`` steps run vmapped; a stream resets
  after a true termination (``terminals``) or ``episode_length`` steps (``timeouts``), and its last
  row is a timeout too (a stream break). Returns the D4RL arrays (rows stream after stream, cut to
  ``samples``) for :func:`lazyrl.datasets.format.from_arrays`.
  """
  env = registry.make_env(name, backend)
  spec = registry.get_env_spec(name)
  length = math.ceil(samples / streams)

  def one(key):
    k_reset, k_loop = jax.random.split(key)

    def body(carry, k):
      state, t = carry
      k_noise, k_reset = jax.random.split(k)
      action = policy(state.obs)
      action = jnp.clip(action + action_noise * jax.random.normal(k_noise, action.shape), -1.0, 1.0)
      nxt = strong(env.step(state, action))
      terminal = nxt.done > 0.5
      t = t + 1
      timeout = (~terminal) & (t >= spec.episode_length)
      end = terminal | timeout
      row = dict(observations=state.obs, actions=action, next_observations=nxt.obs,
                 rewards=nxt.reward, terminals=terminal, timeouts=timeout)
      return (tree_where(end, strong(env.reset(k_reset)), nxt), jnp.where(end, 0, t)), row

    init = (strong(env.reset(k_reset)), jnp.int32(0))
    return jax.lax.scan(body, init, jax.random.split(k_loop, length))[1]

  out = jax.device_get(jax.jit(jax.vmap(one))(jax.random.split(key, streams)))
  out = {k: np.array(v).reshape((streams * length,) + v.shape[2:])[:samples] for k, v in out.items()}
  breaks = np.zeros(samples, bool)
  breaks[length - 1::length] = True
  breaks[-1] = True
  out["timeouts"] |= breaks & ~out["terminals"]
  return out
