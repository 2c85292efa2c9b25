"""Training experts with Brax's own trainers (``brax.training.agents.ppo`` and ``.sac``).

:func:`train_expert` trains the policy of an expert (:mod:`lazyrl.datasets.experts`) on exactly
the environment lazyrl trains on (:func:`lazyrl.envs.registry.make_env`, MJX backend, lazyrl's
observation truncation, Brax's training wrappers with ``episode_length=1000`` and
``action_repeat=1``) and returns its parameters and its description, for
:func:`lazyrl.datasets.experts.save_expert`. The hyperparameter presets per env are
:data:`PPO_HPARAMS` and :data:`SAC_HPARAMS`; :data:`DEFAULT_TRAINER` is the trainer
``scripts/make_exploration.py`` uses per env.
"""
from __future__ import annotations

import contextlib
import datetime
import functools
import math
import os
import time
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from lazyrl.datasets import experts
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError

# Brax PPO hyperparameters per env, after Brax's published training-colab settings
# (notebooks/training.ipynb: ant, humanoid, halfcheetah; hopper/walker2d with 2048 envs instead of
# 128 so that the GPU is used). ``num_timesteps`` is a cap; training normally stops at its wall-clock
# budget. Evaluations (and checkpoints) come every ``epoch_steps`` env steps (default 5 PPO iterations).
_COMMON = dict(episode_length=1000, action_repeat=1, normalize_observations=True,
               learning_rate=3e-4, num_minibatches=32)
PPO_HPARAMS: dict[str, dict[str, Any]] = {
    "ant": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=10.0, unroll_length=5,
                num_updates_per_batch=4, discounting=0.97, entropy_cost=1e-2, num_envs=4096,
                batch_size=2048),
    "humanoid": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=0.1, unroll_length=10,
                     num_updates_per_batch=8, discounting=0.97, entropy_cost=1e-3, num_envs=2048,
                     batch_size=1024),
    "halfcheetah": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=1.0, unroll_length=20,
                        num_updates_per_batch=8, discounting=0.95, entropy_cost=1e-3,
                        num_envs=2048, batch_size=512),
    "hopper": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=10.0, unroll_length=20,
                   num_updates_per_batch=4, discounting=0.97, entropy_cost=1e-3, num_envs=2048,
                   batch_size=1024, num_minibatches=16),
    "walker2d": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=10.0, unroll_length=20,
                     num_updates_per_batch=4, discounting=0.97, entropy_cost=1e-3, num_envs=2048,
                     batch_size=1024, num_minibatches=16),
    # Small tasks (lazyrl.envs.small, docs/small_tasks.md): the colab's settings of the same Brax
    # envs, except reacher's action_repeat (4 there; 1 here, as for every expert). Their CPU experts
    # used smaller batches (``--ppo-overrides``, results/experts_small/README.md).
    "inverted_pendulum": dict(_COMMON, num_timesteps=2_000_000, reward_scaling=10.0, unroll_length=5,
                              num_updates_per_batch=4, discounting=0.97, entropy_cost=1e-2,
                              num_envs=2048, batch_size=1024),
    "inverted_double_pendulum": dict(_COMMON, num_timesteps=20_000_000, reward_scaling=10.0,
                                     unroll_length=5, num_updates_per_batch=4, discounting=0.97,
                                     entropy_cost=1e-2, num_envs=2048, batch_size=1024),
    "reacher": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=5.0, unroll_length=50,
                    num_updates_per_batch=8, discounting=0.95, entropy_cost=1e-3, num_envs=2048,
                    batch_size=256),
    "pusher": dict(_COMMON, num_timesteps=50_000_000, reward_scaling=5.0, unroll_length=30,
                   num_minibatches=16, num_updates_per_batch=8, discounting=0.95, entropy_cost=1e-2,
                   num_envs=2048, batch_size=512),
}
# Brax SAC hyperparameters per env. hopper and walker2d are Brax's training-colab SAC settings
# (notebooks/training.ipynb); the colab trains the other three with PPO, so their SAC presets are
# hopper's with the reward scale of the original SAC paper (Haarnoja et al. 2018: 5; humanoid 20).
# ``num_envs``/``batch_size``/``grad_updates_per_step`` are the GPU settings; the CPU experts of the
# README's table used ``{"num_envs": 32, "batch_size": 256, "grad_updates_per_step": 16}`` (the same
# update-to-data ratio, 0.5, as hopper's preset).
_SAC_COMMON = dict(episode_length=1000, action_repeat=1, normalize_observations=True,
                   learning_rate=6e-4, discounting=0.997, num_envs=128, batch_size=512,
                   grad_updates_per_step=64, max_replay_size=1_048_576, min_replay_size=8192,
                   num_timesteps=6_553_600)
SAC_HPARAMS: dict[str, dict[str, Any]] = {
    "hopper": dict(_SAC_COMMON, reward_scaling=30.0),
    "walker2d": dict(_SAC_COMMON, reward_scaling=5.0, batch_size=128, grad_updates_per_step=32),
    "halfcheetah": dict(_SAC_COMMON, reward_scaling=5.0),
    "ant": dict(_SAC_COMMON, reward_scaling=5.0),
    "humanoid": dict(_SAC_COMMON, reward_scaling=20.0),
    # Small tasks (docs/small_tasks.md): gym's episode lengths and SAC's usual discount 0.99; the
    # double pendulum's 10-per-step reward unscaled, reacher's and pusher's small costs scaled by 5.
    "inverted_double_pendulum": dict(_SAC_COMMON, reward_scaling=1.0, discounting=0.99),
    "reacher": dict(_SAC_COMMON, reward_scaling=5.0, discounting=0.99, episode_length=50),
    "pusher": dict(_SAC_COMMON, reward_scaling=5.0, discounting=0.99, episode_length=100),
}
TRAINERS = ("ppo", "sac")
# The trainer make_exploration.py uses when --trainer is not given: SAC where Brax's colab uses it
# (hopper, walker2d); PPO elsewhere, as in the colab (halfcheetah's and humanoid's shipped experts
# are nonetheless SAC ones, trained on the CPU, that beat the PPO experts before them; see the
# README's expert table).
DEFAULT_TRAINER = {"hopper": "sac", "walker2d": "sac"}
HPARAMS = {"ppo": PPO_HPARAMS, "sac": SAC_HPARAMS}
SAC_EPOCH_STEPS = 25_000  # env steps between SAC evaluations (default of train_expert)


class _StopTraining(Exception):
  pass


@contextlib.contextmanager
def _brax_jax_compat():
  """Brax 0.14.2's trainers call ``jax.device_put_replicated``, which jax >= 0.10 removed; supply
  the drop-in replacement of JAX's pmap migration guide while a trainer runs."""
  if hasattr(jax, "device_put_replicated"):  # a removed name raises AttributeError: False
    yield
    return

  def device_put_replicated(x, devices):
    devices = list(devices)
    mesh = jax.sharding.Mesh(np.array(devices), ("d",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))

    def put(v):
      v = jnp.asarray(v)
      return jax.device_put(jnp.broadcast_to(v[None], (len(devices),) + v.shape), sharding)

    return jax.tree_util.tree_map(put, x)

  setattr(jax, "device_put_replicated", device_put_replicated)
  try:
    yield
  finally:
    delattr(jax, "device_put_replicated")


def train_expert(env: str, *, seed: int = 0, minutes: float | None = None,
                 num_timesteps: int | None = None, backend: str = "mjx",
                 overrides: Mapping[str, Any] | None = None, eval_episodes: int = 128,
                 epoch_steps: int | None = None,
                 checkpoint_fn: Callable[[tuple, dict], None] | None = None,
                 command: str = "", mjx_solver: str = "brax",
                 trainer: str = "ppo", init_from: experts.Expert | None = None
                 ) -> tuple[tuple[Any, ...], dict[str, Any]]:
  """Trains an expert for ``env`` with Brax's own trainer: ``brax.training.agents.ppo.train``
  (``trainer="ppo"``, hyperparameters :data:`PPO_HPARAMS`) or ``brax.training.agents.sac.train``
  (``trainer="sac"``, :data:`SAC_HPARAMS`); ``overrides`` replace preset arguments.

  Training stops after ``num_timesteps`` env steps or, if ``minutes`` is given, at the first
  evaluation after which another epoch would overrun the wall-clock budget. After every epoch
  (``epoch_steps`` env steps: PPO 5 iterations, SAC :data:`SAC_EPOCH_STEPS`) the policy is
  evaluated by Brax's evaluator (``eval_episodes`` deterministic episodes); the best evaluated
  policy is kept (``training.steps``/``minutes`` are its own, ``training.history`` lists every
  evaluation) and ``checkpoint_fn(params, description)`` is called whenever it improves, so an
  interrupted run still leaves its best policy. (PPO hands the parameters to ``policy_params_fn``;
  SAC has no such hook, so its policy is read back from the checkpoint Brax writes before each
  evaluation, in a temporary folder, with ``brax.training.checkpoint.load``.)

  ``mjx_solver`` is the training env's constraint-solver setting (``Config.mjx_solver``:
  ``"fast"`` trains 4-9x faster on halfcheetah/hopper/walker2d, see ``registry.MJX_SOLVERS``);
  the description records it. Datasets are always rolled out in the default env, so an expert
  trained with ``"fast"`` should be re-evaluated there (``benchmarks/expert_returns.py``).

  ``init_from`` (PPO only) continues the training of an earlier PPO expert of ``env`` of the same
  network (:func:`warm_start_params`): its policy, observation normaliser and, when the expert
  keeps it (:data:`lazyrl.datasets.experts.RESUME_FILE`), its value function are the start; Adam's
  moments start afresh, and so does a value function the expert does not keep. The evaluation at
  step 0, of the start itself, competes for the kept policy, so a continued training never keeps
  a worse one. The description's ``training.init_from`` names the expert, and
  ``training.steps_before`` counts the env steps of the trainings before this one (Brax's step
  counter, ``steps`` and ``history``, restart at 0).

  Returns ``(params, description)``: ``params = (normalizer, policy_params)`` (PPO: ``(normalizer,
  policy_params, value_params)``, so that :func:`~lazyrl.datasets.experts.save_expert` keeps what a
  later ``init_from`` needs) and the JSON description for
  :func:`lazyrl.datasets.experts.save_expert` (network, evaluation, training record).
  """
  if trainer not in TRAINERS:
    raise ExplorationError(f"unknown trainer {trainer!r}; valid choices: {', '.join(TRAINERS)}")
  presets = HPARAMS[trainer]
  if env not in presets:
    raise ExplorationError(f"no {trainer.upper()} preset for env {env!r}; choices: {', '.join(presets)}")
  if eval_episodes < 10:
    raise ExplorationError(f"eval_episodes must be >= 10, got {eval_episodes}")
  hp = dict(presets[env])
  hp.update(overrides or {})
  restore = warm_start_params(init_from, env, trainer, hp) if init_from is not None else None
  if num_timesteps is not None:
    hp["num_timesteps"] = int(num_timesteps)
  if trainer == "ppo":
    per_iter = hp["batch_size"] * hp["unroll_length"] * hp["num_minibatches"] * hp["action_repeat"]
    epoch_steps = int(epoch_steps or 5 * per_iter)
  else:
    epoch_steps = int(epoch_steps or SAC_EPOCH_STEPS)
  hp["num_evals"] = max(2, math.ceil(hp["num_timesteps"] / epoch_steps) + 1)
  environment = registry.make_env(env, backend, mjx_solver)
  net = dict(experts.NETWORKS[trainer])
  net["normalize_observations"] = bool(hp["normalize_observations"])
  base_desc = dict(env=env, algo=trainer, backend=backend, network=net)
  t0 = time.time()
  deadline = t0 + 60.0 * minutes if minutes else None
  st: dict[str, Any] = dict(params=restore, step=0, last=t0, epoch=0.0, history=[])
  ckpt_dir = None

  def record(step, metrics):
    now = time.time()
    ev = dict(return_mean=float(metrics["eval/episode_reward"]),
              return_std=float(metrics.get("eval/episode_reward_std", float("nan"))),
              episodes=int(eval_episodes), deterministic=True, evaluator="brax.training.acting.Evaluator",
              backend=backend, mjx_solver=mjx_solver, device=experts.device_name(), step=int(step))
    train = dict(trainer=f"brax.training.agents.{trainer}.train", seed=int(seed),
                 steps=int(step), minutes=round((now - t0) / 60.0, 2), device=experts.device_name(),
                 hyperparameters=hp, command=command, jax_version=jax.__version__,
                 brax_version=experts.brax_version(),
                 date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                 budget_minutes=minutes, mjx_solver=mjx_solver, history=st["history"])
    if init_from is not None:
      before = init_from.description.get("training", {})
      train.update(init_from=dict(params_sha256=init_from.checksum,
                                  return_mean=init_from.description["evaluation"]["return_mean"],
                                  steps=int(before.get("steps", 0)),
                                  value_function="fresh" if restore[2] is None else "restored"),
                   steps_before=int(before.get("steps_before", 0)) + int(before.get("steps", 0)))
    return dict(base_desc, evaluation=ev, training=train)

  def policy_params_fn(step, make_policy, params):
    del make_policy
    st["params"] = (params[0], params[1], params[2])  # normaliser, policy, value
    st["step"] = int(step)

  def progress_fn(step, metrics):
    now = time.time()
    st["epoch"], st["last"] = now - st["last"], now
    ret = float(metrics.get("eval/episode_reward", float("nan")))
    sd = float(metrics.get("eval/episode_reward_std", float("nan")))
    sps = float(metrics.get("training/sps", 0.0))
    st["history"].append([int(step), round(ret, 2), round(sd, 2), round((now - t0) / 60, 2)])
    experts.log(f"[{env}] step {step:>10d}  eval return {ret:9.1f} ± {sd:7.1f}  sps {sps:9.0f}  "
        f"{(now - t0) / 60:5.2f} min")
    if ckpt_dir is not None and step > 0:
      st["params"] = _read_brax_checkpoint(ckpt_dir, int(step))
    if (step == 0 and restore is None) or st["params"] is None:
      return  # (a continued training's step 0 is its start, a candidate like any other)
    if "desc" not in st or ret >= st["desc"]["evaluation"]["return_mean"]:  # keep the best
      st["desc"], st["best"] = record(step, metrics), st["params"]
      if checkpoint_fn is not None:
        checkpoint_fn(st["best"], st["desc"])
    else:
      st["desc"]["training"].update(steps_total=int(step), minutes_total=round((now - t0) / 60.0, 2))
    if deadline is not None and now + st["epoch"] > deadline:
      raise _StopTraining()

  kwargs = {k: v for k, v in hp.items()}
  with contextlib.ExitStack() as stack:
    stack.enter_context(_brax_jax_compat())
    if trainer == "ppo":
      from brax.training.agents.ppo import train as ppo  # pylint: disable=import-outside-toplevel
      run = functools.partial(ppo.train, policy_params_fn=policy_params_fn)
      if restore is not None:
        run = functools.partial(run, restore_params=restore, restore_value_fn=restore[2] is not None)
    else:
      import tempfile  # pylint: disable=import-outside-toplevel
      from brax.training.agents.sac import train as sac  # pylint: disable=import-outside-toplevel
      ckpt_dir = stack.enter_context(tempfile.TemporaryDirectory(prefix="lazyrl-sac-"))
      run = functools.partial(sac.train, checkpoint_logdir=ckpt_dir)
    try:
      run(environment=environment, seed=seed, progress_fn=progress_fn,
          num_eval_envs=int(eval_episodes), deterministic_eval=True, **kwargs)
    except _StopTraining:
      pass
  if "desc" not in st:
    raise ExplorationError(f"training of {env} produced no evaluated policy")
  return st["best"], st["desc"]


def warm_start_params(expert: experts.Expert, env: str, trainer: str,
                      hp: Mapping[str, Any]) -> tuple[Any, Any, Any]:
  """``restore_params`` for ``brax.training.agents.ppo.train`` that continue ``expert``'s training:
  ``(normalizer, policy, value)``. With the expert's resume file
  (:func:`lazyrl.datasets.experts.load_resume`) the normaliser is its running-statistics state as
  the training left it and ``value`` its value function (``restore_value_fn=True``). Without it,
  ``value`` is ``None`` (``restore_value_fn=False``: a fresh value function) and the normaliser
  holds the expert's mean and std, weighted as its training steps (its count), so that new
  observations move it as they would have moved the original one.
  """
  from brax.training import types as brax_types  # pylint: disable=import-outside-toplevel
  from brax.training.acme import running_statistics, specs  # pylint: disable=import-outside-toplevel

  desc = expert.description
  where = expert.path or desc.get("env", "expert")
  if trainer != "ppo":
    raise ExplorationError(f"--init-from continues PPO trainings only, not {trainer.upper()}")
  if desc.get("env") != env:
    raise ExplorationError(f"{where}: expert was made for env {desc.get('env')!r}, not {env!r}")
  if desc.get("algo") != "ppo":
    raise ExplorationError(f"{where}: a {str(desc.get('algo')).upper()} expert; --init-from needs a PPO one")
  net = dict(experts.NETWORKS["ppo"], normalize_observations=bool(hp["normalize_observations"]))
  if dict(desc.get("network", {})) != net:
    raise ExplorationError(f"{where}: its network {desc.get('network')} is not the PPO trainer's {net}")
  normalizer, policy = expert.params
  resume = experts.load_resume(expert)
  sums, value = resume if resume is not None else (None, None)
  stats = running_statistics.init_state(
      specs.Array((int(desc["observation_size"]),), jnp.dtype("float32")),
      std_eps=hp.get("normalize_observations_std_eps", 0.0),
      mode=hp.get("normalize_observations_mode", "welford"))
  if sums is None and normalizer is not None:  # Welford's sum of squares of the expert's std
    count = max(1, int(desc.get("training", {}).get("steps", 1)))
    std = np.asarray(normalizer.std, np.float32)
    sums = dict(mean=np.asarray(normalizer.mean), std=std, summed_variance=std * std * count, count=count)
  if sums is not None:
    count = int(sums["count"])
    stats = stats.replace(
        mean=jnp.asarray(sums["mean"], stats.mean.dtype), std=jnp.asarray(sums["std"], stats.std.dtype),
        summed_variance=jnp.asarray(sums["summed_variance"], stats.std.dtype),
        count=brax_types.UInt64(hi=count >> 32, lo=count & 0xFFFFFFFF))
  return stats, policy, value


def _read_brax_checkpoint(directory: str, step: int) -> tuple[Any, Any]:
  """``(normalizer, policy_params)`` of the checkpoint Brax's SAC trainer wrote for ``step``
  (``brax.training.checkpoint.save``), read with Brax's loader; the folder is removed after."""
  import shutil  # pylint: disable=import-outside-toplevel
  from brax.training import checkpoint as brax_checkpoint  # pylint: disable=import-outside-toplevel

  path = os.path.join(directory, f"{step:012d}")
  normalizer, policy = brax_checkpoint.load(path)[:2]
  shutil.rmtree(path, ignore_errors=True)
  to_jnp = lambda t: jax.tree_util.tree_map(jnp.asarray, t)  # noqa: E731
  return to_jnp(normalizer), to_jnp(policy)
