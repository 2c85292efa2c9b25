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

Exploration data: each task's default ν comes from its shipped Brax expert, as for the paper's
tasks (docs/small_tasks.md).
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from lazyrl.envs import locomotion, registry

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

