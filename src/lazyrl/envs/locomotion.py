"""Brax locomotion envs with the observation layouts and model termination functions of docs/algorithm.md §1.1.

Observations follow the MBPO truncations the paper uses: ant 27-D (``qpos[2:]``, ``qvel``; Brax's
own layout without contact forces) and humanoid 45-D (``qpos[2:]``, ``qvel``; the first 45 of Brax's
244 entries). obs[0] is the torso height for hopper, walker2d, ant and humanoid, which is what the
termination functions read. Rewards and real-env termination are Brax's own (they follow the gym
MuJoCo v2 tasks; Brax's ant has no contact cost, and its humanoid weights forward velocity 1.25).
"""
from __future__ import annotations

import functools
import types

import jax
import jax.numpy as jnp
from brax import envs as brax_envs
from brax.base import Motion, Transform
from brax.envs.base import Env, State, Wrapper
from brax.mjx import pipeline as mjx_pipeline
from mujoco import mjx

from lazyrl.envs import registry


class TruncateObservation(Wrapper):
  """Keeps the first ``size`` entries of the observation (humanoid: 244 -> 45)."""

  def __init__(self, env: Env, size: int):
    super().__init__(env)
    self._size = size

  @property
  def observation_size(self) -> int:
    return self._size

  def reset(self, rng: jax.Array) -> State:
    state = self.env.reset(rng)
    return state.replace(obs=state.obs[..., : self._size])

  def step(self, state: State, action: jax.Array) -> State:
    state = self.env.step(state, action)
    return state.replace(obs=state.obs[..., : self._size])


def no_termination(next_obs: jax.Array) -> jax.Array:
  """halfcheetah (and pointmaze): model rollouts never terminate."""
  return jnp.zeros((), dtype=bool)


def hopper_termination(next_obs: jax.Array) -> jax.Array:
  """mbrl-lib ``termination_fns.hopper``: done unless finite, |o[1:]| < 100, o[0] > 0.7, |o[1]| < 0.2."""
  healthy = (jnp.all(jnp.isfinite(next_obs)) & jnp.all(jnp.abs(next_obs[1:]) < 100.0)
             & (next_obs[0] > 0.7) & (jnp.abs(next_obs[1]) < 0.2))
  return ~healthy


def walker2d_termination(next_obs: jax.Array) -> jax.Array:
  """mbrl-lib ``termination_fns.walker2d``: done unless 0.8 < o[0] < 2.0 and -1 < o[1] < 1."""
  healthy = (next_obs[0] > 0.8) & (next_obs[0] < 2.0) & (next_obs[1] > -1.0) & (next_obs[1] < 1.0)
  return ~healthy


def ant_termination(next_obs: jax.Array) -> jax.Array:
  """mbrl-lib ``termination_fns.ant``: done unless finite and 0.2 <= o[0] <= 1.0."""
  healthy = jnp.all(jnp.isfinite(next_obs)) & (next_obs[0] >= 0.2) & (next_obs[0] <= 1.0)
  return ~healthy


def humanoid_termination(next_obs: jax.Array) -> jax.Array:
  """mbrl-lib ``termination_fns.humanoid``: done iff o[0] < 1.0 or o[0] > 2.0."""
  return (next_obs[0] < 1.0) | (next_obs[0] > 2.0)


def _kinematic_init(self, q, qd, act=None, ctrl=None):
  """``pipeline_init`` for MJX without the full ``mjx.forward`` (collision + constraint solve).

  A reset only needs positions (rewards read ``x.pos`` / the centre of mass of the previous
  state) and the observation ``q, qd``; ``mjx.step`` recomputes everything else from ``qpos`` and
  ``qvel`` on the first step, and the solver's warm start is zero either way. Trajectories are
  the same as with Brax's own init (``tests/test_envs.py`` checks), and the MJX reset compiles
  and runs several times faster.
  """
  data = mjx.make_data(self.sys).replace(qpos=q, qvel=qd)
  if act is not None:
    data = data.replace(act=act)
  if ctrl is not None:
    data = data.replace(ctrl=ctrl)
  data = mjx.com_vel(self.sys, mjx.com_pos(self.sys, mjx.kinematics(self.sys, data)))
  x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
  cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
  offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[self.sys.body_rootid[1:]])
  xd = offset.vmap().do(cvel)
  data_args = data.__dict__
  data_args["contact"] = mjx_pipeline._reformat_contact(self.sys, data.contact)  # pylint: disable=protected-access
  return mjx_pipeline.State(q=data.qpos, qd=data.qvel, x=x, xd=xd, **data_args)


def _make(brax_name: str, obs_size: int | None, backend: str, fast_reset: bool = True) -> Env:
  env = brax_envs.get_environment(brax_name, backend=backend)
  if backend == "mjx" and fast_reset:
    env.pipeline_init = types.MethodType(_kinematic_init, env)
  # Always wrapped (a no-op slice where Brax's observation already has ``obs_size`` entries):
  # asking Brax's ``observation_size`` runs a whole reset op by op, ~15 s of MJX on a CPU (also under
  # ``jax.ensure_compile_time_eval``, where ``components`` builds the env), and the wrapper answers
  # ``observation_size`` without running anything (Brax's PPO trainer asks it too).
  if obs_size is not None:
    env = TruncateObservation(env, obs_size)
  return env


# name: (brax name, observation size, action size, termination, observation layout, action scale).
# The action scale is gym's action bound (Humanoid-v2: ±0.4, which Brax's humanoid maps [-1, 1] to).
_LOCOMOTION = {
    "halfcheetah": ("halfcheetah", 17, 6, no_termination, "brax-halfcheetah:qpos[1:]+qvel", 1.0),
    "hopper": ("hopper", 11, 3, hopper_termination, "brax-hopper:qpos[1:]+clip(qvel,10)", 1.0),
    "walker2d": ("walker2d", 17, 6, walker2d_termination, "brax-walker2d:qpos[1:]+clip(qvel,10)", 1.0),
    "ant": ("ant", 27, 8, ant_termination, "brax-ant:qpos[2:]+qvel", 1.0),
    "humanoid": ("humanoid", 45, 17, humanoid_termination, "brax-humanoid:qpos[2:]+qvel", 0.4),
}

for _name, (_brax, _obs, _act, _term, _layout, _scale) in _LOCOMOTION.items():
  registry.register(registry.EnvSpec(
      name=_name, make=functools.partial(_make, _brax, _obs), termination=_term,
      observation_size=_obs, action_size=_act, episode_length=1000, observation_layout=_layout,
      action_scale=_scale))
