"""Registry of the environments lazyrl trains on (docs/algorithm.md §1.1).

Each entry is an :class:`EnvSpec`: how to build the real Brax environment for a backend, the
model termination function applied to predicted next observations, and the episode cap. Other
modules (``lazyrl.envs.pointmaze``) register themselves with :func:`register`; modules listed in
``_LAZY`` are imported on first use, so ``get_env_spec("pointmaze")`` works without an import.
"""
from __future__ import annotations

import dataclasses
import importlib
from typing import Callable

import jax
import mujoco
from brax.envs.base import Wrapper

from lazyrl.errors import LazyRLError

BACKENDS = ("mjx", "generalized", "positional", "spring")
# MJX constraint-solver settings (``Config.mjx_solver``): "brax" keeps each Brax env's own (Brax
# tunes only ant and humanoid for MJX); "fast" gives every env the settings Brax uses for ant and
# humanoid on MJX: Newton solver, 1 iteration, 4 line-search steps, Euler damping off.
MJX_SOLVERS = ("brax", "fast")
FAST_MJX_OPTIONS = {"opt.solver": mujoco.mjtSolver.mjSOL_NEWTON, "opt.iterations": 1,
                    "opt.ls_iterations": 4, "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP}


@dataclasses.dataclass(frozen=True)
class EnvSpec:
  """What the engine needs to know about an environment.

  Attributes:
    name: lazyrl's name of the env (``ant``, ``pointmaze``, ...).
    make: ``make(backend) -> brax.envs.Env``, observation truncation already applied.
    termination: ``termination(next_obs) -> bool`` on one predicted next observation (docs/algorithm.md §1.1);
      used for model rollouts only.
    observation_size, action_size: sizes after truncation.
    episode_length: time limit of the real env (truncation, never termination).
    backends: the Brax backends this env can be built with.
    observation_layout: a name for the observation vector's layout, stored in exploration datasets
      and checked when they are loaded (a dataset of another layout is rejected).
    reports_success: evaluation also reports ``success_rate``, the fraction of episodes with
      return > 0 (sparse-reward tasks such as pointmaze, docs/algorithm.md §1.5 step 6).
    action_scale: the original (gym) env's action bound. The policy acts in ``[-1, 1]``, which
      the Brax env maps to its actuators' range (humanoid: ``ctrlrange`` ±0.4); SAC's
      log-probability is that of the original's scaled action (pytorch_sac_pranz24's
      ``log(action_scale·(1 − y²) + ε)``), so fixed-α soft targets match the original's.
  """

  name: str
  make: Callable[[str], object]
  termination: Callable[[jax.Array], jax.Array]
  observation_size: int
  action_size: int
  episode_length: int = 1000
  backends: tuple[str, ...] = BACKENDS
  observation_layout: str = ""
  reports_success: bool = False
  action_scale: float = 1.0


_REGISTRY: dict[str, EnvSpec] = {}
# Modules that register envs on import: env name -> module path.
_LAZY = {
    "halfcheetah": "lazyrl.envs.locomotion",
    "hopper": "lazyrl.envs.locomotion",
    "walker2d": "lazyrl.envs.locomotion",
    "ant": "lazyrl.envs.locomotion",
    "humanoid": "lazyrl.envs.locomotion",
    "pointmaze": "lazyrl.envs.pointmaze",
    "inverted_pendulum": "lazyrl.envs.small",
    "inverted_double_pendulum": "lazyrl.envs.small",
    "reacher": "lazyrl.envs.small",
    "pusher": "lazyrl.envs.small",
}


def register(spec: EnvSpec) -> None:
  """Adds (or replaces) an environment in the registry."""
  _REGISTRY[spec.name] = spec


def env_names() -> tuple[str, ...]:
  """All env names lazyrl knows, registered or importable."""
  return tuple(sorted(set(_REGISTRY) | set(_LAZY)))


def get_env_spec(name: str) -> EnvSpec:
  """Returns the :class:`EnvSpec` of ``name``; ``LazyRLError`` naming the valid choices otherwise."""
  if name not in _REGISTRY and name in _LAZY:
    importlib.import_module(_LAZY[name])
  if name not in _REGISTRY:
    raise LazyRLError(f"unknown env {name!r}; valid choices: {', '.join(env_names())}")
  return _REGISTRY[name]


def check_mjx_solver(mjx_solver: str, backend: str) -> None:
  """``LazyRLError`` unless ``mjx_solver`` is one of ``MJX_SOLVERS`` usable on ``backend``."""
  if mjx_solver not in MJX_SOLVERS:
    raise LazyRLError(f"mjx_solver {mjx_solver!r} is invalid; valid choices: {', '.join(MJX_SOLVERS)}")
  if mjx_solver != "brax" and backend != "mjx":
    raise LazyRLError(f"mjx_solver {mjx_solver!r} needs backend 'mjx', got {backend!r}")


def make_env(name: str, backend: str = "mjx", mjx_solver: str = "brax"):
  """Builds the real environment ``name`` on ``backend`` (a ``brax.envs.Env``).

  ``mjx_solver="fast"`` (MJX only) replaces the env's constraint-solver options by
  ``FAST_MJX_OPTIONS`` (see ``MJX_SOLVERS``); ant and humanoid already use them.
  """
  spec = get_env_spec(name)
  if backend not in spec.backends:
    raise LazyRLError(
        f"backend {backend!r} is not available for env {name!r}; valid choices: "
        f"{', '.join(spec.backends)}")
  check_mjx_solver(mjx_solver, backend)
  env = spec.make(backend)
  if mjx_solver == "fast":
    base = env
    while isinstance(base, Wrapper):  # a Wrapper's attributes read through to .env, not written
      base = base.env
    base.sys = base.sys.tree_replace(FAST_MJX_OPTIONS)
  return env
