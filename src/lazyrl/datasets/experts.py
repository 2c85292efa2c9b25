"""Expert policies and the exploration datasets ν made from them (paper §3, docs/algorithm.md §1.5 step 4).

The paper's experts are SAC checkpoints that were never published in full, so lazyrl makes its own:
each expert is trained with Brax's own trainer (``brax.training.agents.ppo`` or ``.sac``,
:func:`lazyrl.datasets.expert_training.train_expert`) on exactly the environment lazyrl trains on
(:func:`lazyrl.envs.registry.make_env`, MJX backend, lazyrl's observation truncation, Brax's
training wrappers with ``episode_length=1000`` and ``action_repeat=1``), and shipped inside the
package as two small files per env:

* ``assets/experts/<env>/policy.msgpack``: the observation normaliser (``mean``, ``std``) and the
  policy network's parameters (flax msgpack);
* ``assets/experts/<env>/expert.json``: the network description (enough to rebuild the policy with
  Brax's network factories), the SHA-256 of ``policy.msgpack``, the evaluation return, and how it
  was trained (steps, minutes, device, seed, command, hyperparameters).

An exploration dataset is the expert's **stochastic** (sampled) actions rolled out in the real env:
``1000 + expert_size`` transitions (11000; humanoid 51000). The rollout is one jitted function,
vmapped over independent streams of ``episode_length`` steps; each stream resets after a true
termination (``terminals``) or after ``episode_length`` steps (``timeouts``), and its last
transition is flagged as a timeout too (a stream break). The default dataset of an env is built from
the shipped expert on first use and cached (:func:`lazyrl.datasets.by_name.default_dataset_path`).

This module holds what a shipped policy needs: its files (loading, saving, the network
description), its evaluation and its rollouts (:func:`collect`, :func:`make_dataset`); training one
is :mod:`lazyrl.datasets.expert_training`.
"""
from __future__ import annotations

import dataclasses
import datetime
import functools
import hashlib
import json
import math
import os
import pathlib
import platform
import sys
import time
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.config import make_config
from lazyrl.datasets.format import episode_returns
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError
from lazyrl.util.files import atomic_write_bytes
from lazyrl.util.jax_utils import strong

EXPERT_ENVS = ("halfcheetah", "hopper", "walker2d", "ant", "humanoid", "inverted_pendulum",
               "inverted_double_pendulum", "reacher", "pusher")
FORMAT = "lazyrl-expert"
FORMAT_VERSION = 1
PARAMS_FILE = "policy.msgpack"
DESCRIPTION_FILE = "expert.json"
# Beside a PPO expert: what its training needs to go on (``make_exploration.py --init-from``): the
# value function and the observation normaliser's running sums. Never needed to act.
RESUME_FILE = "ppo_resume.msgpack"
ASSETS_DIR = pathlib.Path(__file__).resolve().parents[1] / "assets" / "experts"
DEFAULT_DATASET_SEED = 0

# Brax's default PPO networks (make_ppo_networks): policy 4x32 swish, tanh-normal.
DEFAULT_NETWORK = dict(policy_hidden_layer_sizes=[32, 32, 32, 32], activation="swish",
                       distribution_type="tanh_normal", noise_std_type="scalar",
                       init_noise_std=1.0, state_dependent_std=False, normalize_observations=True)
# Brax's default SAC networks (make_sac_networks): 2x256 relu, tanh-normal with a learned std per
# action (the policy outputs 2 x action_size).
DEFAULT_SAC_NETWORK = dict(DEFAULT_NETWORK, policy_hidden_layer_sizes=[256, 256], activation="relu")
NETWORKS = {"ppo": DEFAULT_NETWORK, "sac": DEFAULT_SAC_NETWORK}  # per expert algo (the trainer that made it)


def log(msg: str) -> None:
  print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------------
# Expert files
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Expert:
  """A loaded expert: its description (``expert.json``) and its parameters.

  ``params`` is ``(normalizer, policy_params)`` where ``normalizer`` is a Brax ``NestedMeanStd``
  (or ``None`` without observation normalisation), as Brax's ``make_policy`` takes them.
  """

  env: str
  description: dict[str, Any]
  params: tuple[Any, Any]
  checksum: str
  path: str = ""

  @property
  def observation_size(self) -> int:
    return int(self.description["observation_size"])

  @property
  def action_size(self) -> int:
    return int(self.description["action_size"])

  @property
  def evaluation(self) -> dict[str, Any]:
    return dict(self.description.get("evaluation") or {})

  def policy(self, deterministic: bool = False) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``act(obs, key) -> action`` (obs of shape ``(obs,)`` or ``(batch, obs)``)."""
    apply = policy_apply_fn(self.description, deterministic)
    params = self.params
    return lambda obs, key: apply(params, obs, key)


def _network_key(desc: Mapping[str, Any]) -> str:
  keys = ("algo", "observation_size", "action_size", "network")
  return json.dumps({k: desc[k] for k in keys}, sort_keys=True)


@functools.lru_cache(maxsize=None)
def _networks(network_key: str):
  """Brax networks and ``make_policy`` for a network description (cached per description)."""
  from brax.training.acme import running_statistics  # pylint: disable=import-outside-toplevel
  from flax import linen  # pylint: disable=import-outside-toplevel

  d = json.loads(network_key)
  net = d["network"]
  activation = getattr(linen, net.get("activation", "swish"), None)
  if activation is None:
    raise ExplorationError(f"expert network activation {net.get('activation')!r} is not a flax.linen function")
  if net.get("normalize_observations", True):
    preprocess = running_statistics.normalize
  else:
    preprocess = lambda x, y: x  # noqa: E731
  common = dict(preprocess_observations_fn=preprocess, activation=activation,
                distribution_type=net.get("distribution_type", "tanh_normal"),
                noise_std_type=net.get("noise_std_type", "scalar"),
                init_noise_std=float(net.get("init_noise_std", 1.0)),
                state_dependent_std=bool(net.get("state_dependent_std", False)))
  obs_size, act_size = int(d["observation_size"]), int(d["action_size"])
  if d["algo"] == "ppo":
    from brax.training.agents.ppo import networks as ppo_networks  # pylint: disable=import-outside-toplevel
    nets = ppo_networks.make_ppo_networks(
        obs_size, act_size, policy_hidden_layer_sizes=tuple(net["policy_hidden_layer_sizes"]),
        **common)
    make_policy = ppo_networks.make_inference_fn(nets)
  elif d["algo"] == "sac":
    from brax.training.agents.sac import networks as sac_networks  # pylint: disable=import-outside-toplevel
    nets = sac_networks.make_sac_networks(
        obs_size, act_size, hidden_layer_sizes=tuple(net["policy_hidden_layer_sizes"]), **common)
    make_policy = sac_networks.make_inference_fn(nets)
  else:
    raise ExplorationError(f"unknown expert algo {d['algo']!r}; expected 'ppo' or 'sac'")
  return nets, make_policy


def policy_apply_fn(desc: Mapping[str, Any], deterministic: bool = False):
  """``apply(params, obs, key) -> action`` for experts of this description (pure, jittable)."""
  _, make_policy = _networks(_network_key(desc))

  def apply(params, obs, key):
    action, _ = make_policy(params, deterministic=deterministic)(obs, key)
    return action

  return apply


def _params_template(desc: Mapping[str, Any]):
  nets, _ = _networks(_network_key(desc))
  return nets.policy_network.init(jax.random.PRNGKey(0))


def params_to_bytes(params: tuple[Any, ...]) -> bytes:
  """Serialises ``(normalizer, policy_params)`` (normalizer: anything with ``mean``/``std``; a
  third entry, PPO's value parameters, is not part of the policy file)."""
  from flax import serialization  # pylint: disable=import-outside-toplevel

  normalizer, policy = params[0], params[1]
  tree = {"policy": serialization.to_state_dict(jax.device_get(policy))}
  if normalizer is not None:
    tree["normalizer"] = {"mean": np.asarray(jax.device_get(normalizer.mean), np.float32),
                          "std": np.asarray(jax.device_get(normalizer.std), np.float32)}
  return serialization.msgpack_serialize(tree)


def _check_like(template, restored, where: str, what: str = "policy") -> None:
  t_leaves, t_def = jax.tree_util.tree_flatten(template)
  r_leaves, r_def = jax.tree_util.tree_flatten(restored)
  if t_def != r_def:
    raise ExplorationError(f"{where}: {what} parameters do not match the network description")
  for a, b in zip(t_leaves, r_leaves):
    if tuple(np.shape(a)) != tuple(np.shape(b)):
      raise ExplorationError(
          f"{where}: a {what} parameter has shape {np.shape(b)}, the network description wants "
          f"{np.shape(a)}")
    if not np.all(np.isfinite(b)):
      raise ExplorationError(f"{where}: {what} parameters hold non-finite values")


def resume_to_bytes(normalizer: Any, value: Any) -> bytes:
  """Serialises what a PPO training needs to go on: ``value`` (the value network's parameters) and,
  when ``normalizer`` is Brax's running-statistics state, its mean, std, summed variance and count."""
  from flax import serialization  # pylint: disable=import-outside-toplevel

  tree = {"value": serialization.to_state_dict(jax.device_get(value))}
  if normalizer is not None and hasattr(normalizer, "summed_variance"):
    tree["normalizer"] = {k: np.asarray(jax.device_get(getattr(normalizer, k)), np.float32)
                          for k in ("mean", "std", "summed_variance")}
    tree["normalizer"]["count"] = np.asarray(int(normalizer.count), np.int64)
  return serialization.msgpack_serialize(tree)


def load_resume(expert: "Expert") -> tuple[dict[str, np.ndarray] | None, Any] | None:
  """``(normaliser sums or None, value params)`` saved beside a PPO expert (:data:`RESUME_FILE`), or
  ``None`` when its description names none. A missing, corrupted or mismatched file raises
  :class:`ExplorationError` (one line)."""
  from flax import serialization  # pylint: disable=import-outside-toplevel

  res = expert.description.get("resume")
  if not res:
    return None
  path = pathlib.Path(expert.path) / res.get("file", RESUME_FILE)
  where = os.fspath(path)
  try:
    data = path.read_bytes()
  except OSError:
    raise ExplorationError(f"{where}: the expert's resume file does not exist or is unreadable") from None
  if hashlib.sha256(data).hexdigest() != res.get("sha256"):
    raise ExplorationError(f"{where}: checksum mismatch (the resume file is corrupted or was edited)")
  try:
    tree = serialization.msgpack_restore(data)
    template = _networks(_network_key(expert.description))[0].value_network.init(jax.random.PRNGKey(0))
    value = serialization.from_state_dict(template, tree["value"])
  except Exception as e:  # msgpack and flax raise several types on foreign data
    raise ExplorationError(f"{where}: not a resume file of this expert's network ({type(e).__name__})") from None
  _check_like(template, value, where, what="value")
  nrm = tree.get("normalizer")
  return (None if nrm is None else {k: np.asarray(v) for k, v in nrm.items()},
          jax.tree_util.tree_map(jnp.asarray, value))


def params_from_bytes(desc: Mapping[str, Any], data: bytes, where: str = "expert"):
  """Inverse of :func:`params_to_bytes`, checked against the description's network."""
  from brax.training.acme import running_statistics  # pylint: disable=import-outside-toplevel
  from flax import serialization  # pylint: disable=import-outside-toplevel

  try:
    tree = serialization.msgpack_restore(data)
  except Exception as e:  # msgpack raises several types on truncated/garbled data
    raise ExplorationError(f"{where}: unreadable or truncated policy file ({type(e).__name__})") from None
  if not isinstance(tree, dict) or "policy" not in tree:
    raise ExplorationError(f"{where}: not a lazyrl expert policy file")
  template = _params_template(desc)
  try:
    policy = serialization.from_state_dict(template, tree["policy"])
  except Exception as e:
    raise ExplorationError(f"{where}: policy parameters do not match the network description ({type(e).__name__})") from None
  _check_like(template, policy, where)
  policy = jax.tree_util.tree_map(jnp.asarray, policy)
  normalizer = None
  if desc["network"].get("normalize_observations", True):
    nrm = tree.get("normalizer")
    obs = int(desc["observation_size"])
    if (not isinstance(nrm, dict) or np.shape(nrm.get("mean")) != (obs,)
        or np.shape(nrm.get("std")) != (obs,)):
      raise ExplorationError(f"{where}: observation normaliser missing or not {obs}-D")
    if not (np.all(np.isfinite(nrm["mean"])) and np.all(np.isfinite(nrm["std"]))
            and np.all(np.asarray(nrm["std"]) > 0)):
      raise ExplorationError(f"{where}: observation normaliser holds invalid values")
    normalizer = running_statistics.NestedMeanStd(mean=jnp.asarray(nrm["mean"]),
                                                  std=jnp.asarray(nrm["std"]))
  return normalizer, policy


def save_expert(directory: str | os.PathLike, params: tuple[Any, ...],
                description: Mapping[str, Any]) -> str:
  """Writes ``policy.msgpack`` and ``expert.json`` into ``directory`` (atomically, JSON last).

  ``description`` needs ``env``, ``algo`` and ``network``; sizes, layout, format and the params'
  SHA-256 are filled in. ``params`` is ``(normalizer, policy)``, or ``(normalizer, policy, value)``
  from a PPO training: then :data:`RESUME_FILE` is written too and ``expert.json``'s ``resume``
  names it and its SHA-256. Returns the policy file's SHA-256.
  """
  directory = pathlib.Path(directory)
  env = description["env"]
  spec = registry.get_env_spec(env)
  data = params_to_bytes(params)
  sha = hashlib.sha256(data).hexdigest()
  desc = dict(description)
  desc.update(format=FORMAT, format_version=FORMAT_VERSION, env=env,
              observation_size=spec.observation_size, action_size=spec.action_size,
              observation_layout=spec.observation_layout, episode_length=spec.episode_length,
              params_file=PARAMS_FILE, params_sha256=sha)
  desc.pop("resume", None)
  if len(params) > 2 and params[2] is not None:
    resume = resume_to_bytes(params[0], params[2])
    atomic_write_bytes(str(directory / RESUME_FILE), resume)
    desc["resume"] = dict(file=RESUME_FILE, sha256=hashlib.sha256(resume).hexdigest())
  atomic_write_bytes(str(directory / PARAMS_FILE), data)
  atomic_write_bytes(str(directory / DESCRIPTION_FILE),
                (json.dumps(desc, indent=1, sort_keys=True) + "\n").encode())
  return sha


def expert_dir(env: str) -> pathlib.Path:
  """Folder of the shipped expert of ``env`` (it may not exist)."""
  return ASSETS_DIR / env


def shipped_experts() -> tuple[str, ...]:
  """Envs whose expert ships with the package."""
  return tuple(e for e in EXPERT_ENVS if (expert_dir(e) / DESCRIPTION_FILE).is_file())


def make_hint(env: str) -> str:
  return (f"make one with 'python scripts/make_exploration.py --env {env} --out FILE' "
          f"and pass it as the exploration file")


def load_expert(path_or_env: str | os.PathLike, env: str | None = None) -> Expert:
  """Loads an expert: a folder holding ``expert.json``, that file itself, or an env name (shipped).

  Raises :class:`ExplorationError` (one line) when a file is missing, truncated or corrupted (the
  params' SHA-256 is checked), or the expert was made for another env or observation layout.
  """
  p = os.fspath(path_or_env)
  if not os.path.exists(p) and p in registry.env_names():
    if p not in EXPERT_ENVS or not (expert_dir(p) / DESCRIPTION_FILE).is_file():
      raise ExplorationError(f"no shipped expert for env {p!r}; {make_hint(p)}")
    env = env or p
    p = os.fspath(expert_dir(p))
  path = pathlib.Path(p)
  if path.is_dir():
    path = path / DESCRIPTION_FILE
  if not path.is_file():
    raise ExplorationError(f"expert file {os.fspath(path)!r} does not exist")
  where = os.fspath(path)
  try:
    desc = json.loads(path.read_text())
  except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
    raise ExplorationError(f"{where}: unreadable or truncated expert description ({type(e).__name__})") from None
  if not isinstance(desc, dict) or desc.get("format") != FORMAT:
    raise ExplorationError(f"{where}: not a lazyrl expert description")
  missing = [k for k in ("env", "algo", "network", "observation_size", "action_size",
                         "params_sha256") if k not in desc]
  if missing:
    raise ExplorationError(f"{where}: expert description lacks {missing}")
  if env is not None and desc["env"] != env:
    raise ExplorationError(f"{where}: expert was made for env {desc['env']!r}, not {env!r}")
  if desc["env"] not in registry.env_names():
    raise ExplorationError(f"{where}: expert names unknown env {desc['env']!r}")
  spec = registry.get_env_spec(desc["env"])
  if desc.get("observation_layout", spec.observation_layout) != spec.observation_layout:
    raise ExplorationError(
        f"{where}: observation layout {desc.get('observation_layout')!r} does not match env "
        f"{desc['env']!r} ({spec.observation_layout!r})")
  if (int(desc["observation_size"]), int(desc["action_size"])) != (spec.observation_size, spec.action_size):
    raise ExplorationError(
        f"{where}: expert is for {desc['observation_size']}-D observations and "
        f"{desc['action_size']}-D actions; env {desc['env']!r} has {spec.observation_size} and "
        f"{spec.action_size}")
  ppath = path.parent / desc.get("params_file", PARAMS_FILE)
  try:
    data = ppath.read_bytes()
  except OSError:
    raise ExplorationError(f"expert policy file {os.fspath(ppath)!r} does not exist or is unreadable") from None
  sha = hashlib.sha256(data).hexdigest()
  if sha != desc["params_sha256"]:
    raise ExplorationError(f"{os.fspath(ppath)}: checksum mismatch (the expert file is corrupted or was edited)")
  params = params_from_bytes(desc, data, where=os.fspath(ppath))
  return Expert(env=desc["env"], description=desc, params=params, checksum=sha,
                path=os.fspath(path.parent))


# ----------------------------------------------------------------------------------------------
# Rollouts: evaluation and dataset collection (jitted, vmapped over episodes / streams). States
# pass through ``strong``: brax's step returns weak-typed scalars where reset does not.
# ----------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _env(env: str, backend: str, mjx_solver: str = "brax"):
  return registry.make_env(env, backend, mjx_solver)


@functools.lru_cache(maxsize=None)
def _eval_fn(env_name: str, backend: str, network_key: str, episodes: int, deterministic: bool):
  env = _env(env_name, backend)
  length = registry.get_env_spec(env_name).episode_length
  apply = policy_apply_fn(json.loads(network_key), deterministic)

  def one(params, key):
    k_reset, k_loop = jax.random.split(key)
    state = strong(env.reset(k_reset))

    def body(carry, k):
      state, ret, alive, steps = carry
      action = apply(params, state.obs, k)
      nstate = strong(env.step(state, action))
      ret = ret + jnp.where(alive, nstate.reward, 0.0)
      steps = steps + alive.astype(jnp.int32)
      alive = alive & (nstate.done < 0.5)
      return (nstate, ret, alive, steps), None

    init = (state, jnp.zeros(()), jnp.ones((), bool), jnp.zeros((), jnp.int32))
    (_, ret, _, steps), _ = jax.lax.scan(body, init, jax.random.split(k_loop, length))
    return ret, steps

  return jax.jit(lambda params, key: jax.vmap(one, in_axes=(None, 0))(
      params, jax.random.split(key, episodes)))


def evaluate(expert: Expert, episodes: int = 10, seed: int = 0, deterministic: bool = True,
             backend: str = "mjx") -> dict[str, Any]:
  """Runs ``episodes`` full episodes (≤ episode_length steps, stopped at the first termination).

  Returns ``{"return_mean", "return_std", "returns", "lengths", "episodes", "deterministic",
  "seed", "backend", "device", "seconds"}``. ``deterministic`` uses the policy's mode (mean action).
  """
  if episodes < 1:
    raise ExplorationError(f"episodes must be >= 1, got {episodes}")
  t0 = time.time()
  fn = _eval_fn(expert.env, backend, _network_key(expert.description), int(episodes),
                bool(deterministic))
  rets, lens = jax.device_get(fn(expert.params, jax.random.PRNGKey(seed)))
  rets = np.asarray(rets, np.float64)
  return dict(return_mean=float(rets.mean()), return_std=float(rets.std()),
              returns=[round(float(r), 3) for r in rets], lengths=[int(x) for x in lens],
              episodes=int(episodes), deterministic=bool(deterministic), seed=int(seed),
              backend=backend, device=device_name(), seconds=round(time.time() - t0, 2))


@functools.lru_cache(maxsize=None)
def _collect_fn(env_name: str, backend: str, network_key: str, streams: int, length: int,
                deterministic: bool, mjx_solver: str = "brax"):
  env = _env(env_name, backend, mjx_solver)
  episode_length = registry.get_env_spec(env_name).episode_length
  apply = policy_apply_fn(json.loads(network_key), deterministic)

  def one(params, key):
    k_reset, k_loop = jax.random.split(key)
    state = strong(env.reset(k_reset))

    def body(carry, k):
      state, t = carry
      k_act, k_reset = jax.random.split(k)
      obs = state.obs
      action = apply(params, obs, k_act)
      nstate = strong(env.step(state, action))
      terminal = nstate.done > 0.5
      t = t + 1
      timeout = (~terminal) & (t >= episode_length)
      end = terminal | timeout
      fresh = strong(env.reset(k_reset))
      nxt = jax.tree_util.tree_map(lambda a, b: jnp.where(end, a, b), fresh, nstate)
      out = dict(observations=obs, actions=action, next_observations=nstate.obs,
                 rewards=nstate.reward, terminals=terminal, timeouts=timeout)
      return (nxt, jnp.where(end, 0, t)), out

    _, out = jax.lax.scan(body, (state, jnp.zeros((), jnp.int32)), jax.random.split(k_loop, length))
    return out

  return jax.jit(lambda params, key: jax.vmap(one, in_axes=(None, 0))(
      params, jax.random.split(key, streams)))


def default_samples(env: str) -> int:
  """Spec default size of a dataset of an expert env: the preset's ν, ``exploration_to_model_buffer
  + expert_size`` rows (:func:`lazyrl.config.make_config`: 11000; humanoid 51000)."""
  return make_config(env).nu_size


def collect(expert: Expert, samples: int, seed: int = 0, backend: str = "mjx",
            stream_length: int | None = None, deterministic: bool = False,
            mjx_solver: str = "brax") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  """Rolls the expert out for ``samples`` transitions (sampled actions unless ``deterministic``),
  in the physics of ``backend`` and ``mjx_solver`` (:data:`lazyrl.envs.registry.MJX_SOLVERS`).

  ``ceil(samples / stream_length)`` streams of ``stream_length`` steps (default
  ``min(episode_length, samples)``) run in parallel (vmapped); rows are stream after stream, so the
  first 1000 rows of a default dataset are one contiguous 1000-step stretch from a reset. Returns
  the D4RL arrays and stats (``dataset_mean_episode_return`` over the complete episodes, i.e. those
  ended by termination or the time limit, and ``dataset_episodes``).
  """
  if not isinstance(samples, (int, np.integer)) or samples < 1:
    raise ExplorationError(f"samples must be a positive integer, got {samples!r}")
  spec = registry.get_env_spec(expert.env)
  length = int(stream_length or min(spec.episode_length, samples))
  if length < 1:
    raise ExplorationError(f"stream_length must be >= 1, got {length}")
  streams = math.ceil(samples / length)
  t0 = time.time()
  fn = _collect_fn(expert.env, backend, _network_key(expert.description), streams, length,
                   bool(deterministic), mjx_solver)
  out = jax.device_get(fn(expert.params, jax.random.PRNGKey(seed)))
  arrays = {}
  for k, v in out.items():
    v = np.asarray(v)
    arrays[k] = v.reshape((streams * length,) + v.shape[2:])[:samples]
  ends = arrays["terminals"] | arrays["timeouts"]  # complete episodes end here
  breaks = np.zeros(samples, bool)
  breaks[length - 1::length] = True
  breaks[-1] = True
  returns, partial = (list(map(float, a)) for a in episode_returns(arrays["rewards"], ends, breaks))
  arrays["timeouts"] = arrays["timeouts"] | (breaks & ~arrays["terminals"])
  arrays = {k: (v.astype(bool) if k in ("terminals", "timeouts") else v.astype(np.float32))
            for k, v in arrays.items()}
  stats = dict(
      dataset_mean_episode_return=float(np.mean(returns)) if returns else float(np.mean(partial)),
      dataset_episode_return_std=float(np.std(returns)) if returns else None,
      dataset_episodes=len(returns), dataset_partial_episodes=len(partial),
      dataset_terminations=int(arrays["terminals"].sum()), streams=streams, stream_length=length,
      collect_seconds=round(time.time() - t0, 2))
  return arrays, stats


def make_dataset(expert: Expert, samples: int | None = None, seed: int = DEFAULT_DATASET_SEED,
                 backend: str = "mjx", stream_length: int | None = None,
                 mjx_solver: str = "brax") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
  """Collects an exploration dataset from ``expert`` (rollout seed ``seed``, physics ``backend`` /
  ``mjx_solver``); returns ``(arrays, metadata)`` ready for
  :func:`lazyrl.datasets.format.save_exploration`."""
  samples = default_samples(expert.env) if samples is None else samples
  arrays, stats = collect(expert, samples, seed=seed, backend=backend, stream_length=stream_length,
                          mjx_solver=mjx_solver)
  ev = expert.evaluation
  spec = registry.get_env_spec(expert.env)
  initial = make_config(expert.env).exploration_to_model_buffer  # rows that also go to the model data D
  meta = dict(
      env=expert.env, observation_layout=spec.observation_layout, backend=backend, mjx_solver=mjx_solver,
      source=f"expert:{expert.env}:{expert.checksum[:12]}", policy="stochastic (sampled actions)",
      expert_sha256=expert.checksum, expert_algo=expert.description.get("algo"),
      expert_return=ev.get("return_mean"), expert_return_std=ev.get("return_std"),
      expert_return_episodes=ev.get("episodes"), seed=int(seed), samples=int(samples),
      initial_exploration=min(initial, int(samples)), **stats,
      created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
      device=device_name(), jax_version=jax.__version__, brax_version=brax_version())
  return arrays, meta


def device_name() -> str:
  d = jax.devices()[0]
  kind = getattr(d, "device_kind", "") or d.platform
  return f"{d.platform}:{kind}" + (f" ({platform.processor() or platform.machine()})" if d.platform == "cpu" else "")


def brax_version() -> str:
  try:
    import brax  # pylint: disable=import-outside-toplevel
    return brax.__version__
  except Exception:  # pragma: no cover
    return "?"
