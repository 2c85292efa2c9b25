"""One training epoch of LAMPS and its baselines as a pure function (docs/algorithm.md §1.5, §1.6).

``lamps_step(config, state) -> (state, metrics)`` runs ``epoch_length`` real steps and everything
docs/algorithm.md §1.5 does in them, then evaluates. ``config`` is static (hashable); ``state`` is the whole
training state of one seed, so ``jax.vmap(lamps_step, in_axes=(None, 0))`` trains a batch of seeds
in one program. MBPO, MBPO-SysID and MBPO-SysID (2x) are configurations of the same code:

==================  ===============================  ===========================  ==============
algo                rollout start states             actor update                 ν used for
==================  ===============================  ===========================  ==============
lamps               model-training data (½ν+½D)      disadvantage loss on         model data,
                                                     ``actor_state_source``       rollout starts
mbpo-sysid(-2x)     learner's real states only       standard SAC on rollouts     model data
mbpo                model-training data (real)       standard SAC on rollouts     nothing
==================  ===============================  ===========================  ==============

Three buffers (:class:`TrainingState`): ``model_data`` (the model's training data D),
``real_data`` (the learner's own real transitions) and ``rollouts`` (model rollouts, SAC's
training data). Per real step (docs/algorithm.md §1.5): act with the mean action, store the transition in
``model_data`` and ``real_data``, add one ν sample to ``model_data``, fit the model and roll out
every ``train_interval`` steps, then ``num_sac_updates_per_step`` SAC updates. There is no Python
loop over steps or updates: the epoch is one ``lax.scan``; fits and update blocks run under
:func:`lazyrl.util.jax_utils.maybe`. NaN / inf are watched with :func:`lazyrl.engine.numerics.check`
after each fit and at the epoch's end.

The epoch calls the fit, the rollouts and its own body through :class:`Components` (``fit``,
``rollout``, ``train``); the testing aid that makes a quantity NaN (:mod:`lazyrl.engine.faults`)
wraps those pieces when a config turns it on, and this module holds nothing of it. The ensemble
travels as one :class:`lazyrl.engine.model_fit.ModelState` (parameters, normalizer, elites,
log-variance bounds) that the fit, the rollouts, PDAM and LAMPS-MM all predict with.

Beyond the paper: every epoch ends with the PDAM diagnostics (``pdam_*`` metrics, paper Lemma
4.1; :mod:`lazyrl.engine.pdam`, switch ``pdam_diagnostics``), and ``lamps-mm``
(experimental) is LAMPS with the value-moment model loss of :mod:`lazyrl.engine.mm`.
"""
from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from lazyrl.datasets.format import Exploration
from lazyrl.engine import faults, mm, model_fit, numerics, pdam, replay, rollouts, sac
from lazyrl.engine.networks import Networks
from lazyrl.envs import registry
from lazyrl.errors import ExplorationError
from lazyrl.util.jax_utils import at_config_precision, maybe, strong, tree_where

Metrics = dict[str, jax.Array]

# The SAC update metrics averaged over an epoch's updates (with the final α: sac.UPDATE_METRICS).
SAC_METRICS = ("critic_loss", "actor_loss", "alpha_loss", "entropy", "batch_reward")
MODEL_METRICS = ("model_loss", "model_val_score", "model_best_val_score", "model_train_epochs")
MODEL_WORK = ("model_fits", "model_epochs", "model_minibatches")


@struct.dataclass
class TrainingState:
  """Everything one seed's run needs; a pytree, checkpointed whole."""

  key: jax.Array
  sac: sac.SACState
  model: model_fit.ModelState
  model_data: replay.Ring    # the model's training data D (½ on-policy, ½ ν for LAMPS / SysID)
  real_data: replay.Ring     # the learner's own real transitions
  rollouts: replay.Ring      # model rollouts (SAC's training data)
  nu: dict[str, jax.Array]   # exploration data ν (fixed; empty for MBPO)
  env_state: Any             # brax State of the real env
  episode_step: jax.Array    # steps into the current real episode
  needs_reset: jax.Array     # the last real step ended an episode (or a new epoch begins)
  env_steps: jax.Array       # real steps so far (not counting initial exploration)
  epoch: jax.Array
  model_metrics: Metrics     # metrics of the last model fit
  finite: jax.Array          # False once a NaN / inf was seen (``check_finite``; lazyrl.engine.numerics)
  faults: jax.Array          # int32: bit i once NONFINITE_QUANTITIES[i] was NaN / inf; bit 8+i: first seen
  mm_values: Any = None      # LAMPS-MM: mm.ValueRing of the last K value functions (else None)


class Components(NamedTuple):
  """What a config builds once: :func:`components`."""

  spec: registry.EnvSpec     # sizes, model termination function, whether it reports success
  env: Any                   # the real (Brax) env
  networks: Networks         # SAC's actor and critic
  update: Callable           # one SAC update, ``sac.make_update``
  # The epoch's pieces, as lamps_step calls them (lazyrl.engine.faults may wrap them):
  fit: Callable              # (state, key) -> (model, fit metrics): :func:`_fit`
  rollout: Callable          # (state, model, start, key) -> (rollout buffer, finite): :func:`_rollout`
  train: Callable            # state -> (state, metrics): :func:`_train`


_NO_MESH = jax.sharding.AbstractMesh((), ())


@functools.lru_cache(maxsize=None)
def components(config) -> Components:
  """Env, networks, update function and the epoch's pieces of a config (built once per config);
  the pieces as :func:`lazyrl.engine.faults.wrap` leaves them (unchanged unless the config injects
  a fault)."""
  spec = registry.get_env_spec(config.env)
  # The env's arrays are constants, even when first built in a trace, and made on no mesh: built
  # first inside a shard_map (an epoch over several devices), they would otherwise carry its manual
  # axes into every later trace of the config ("Mesh for all inputs should be equal").
  with jax.sharding.use_abstract_mesh(_NO_MESH), jax.ensure_compile_time_eval():
    env = registry.make_env(config.env, config.backend, config.mjx_solver)
  networks = Networks(spec.observation_size, spec.action_size, config.sac_hidden_size,
                      config.deterministic_policy, action_scale=spec.action_scale)
  update = sac.make_update(config, networks)
  return faults.wrap(config, Components(
      spec=spec, env=env, networks=networks, update=update,
      fit=functools.partial(_fit, config), rollout=functools.partial(_rollout, config),
      train=functools.partial(_train, config)))


# ---- the real environment -----------------------------------------------------------------------

def reset_env(config, key: jax.Array):
  return strong(components(config).env.reset(key))


def env_step(config, env_state, episode_step: jax.Array, needs_reset: jax.Array, act, key: jax.Array):
  """One real step; the env is first reset if the previous step ended an episode.

  ``act(obs) -> action`` is called on the (possibly fresh) observation. An episode ends on true
  termination or at the time limit; the reset happens at the start of the next step (docs/algorithm.md §1.5
  step 1), so a stored transition always holds the true next observation and ``done`` = true
  termination only (truncation is not termination; docs/algorithm.md §1.1). Keeping the env's only reset here
  (the epoch start just sets ``needs_reset``) keeps one copy of the MJX reset in the compiled epoch.

  Returns ``(env_state, episode_step, needs_reset, transition)``.
  """
  env_state = tree_where(needs_reset, reset_env(config, key), env_state)
  episode_step = jnp.where(needs_reset, 0, episode_step)
  action = act(env_state.obs)
  nxt = strong(components(config).env.step(env_state, action))
  terminated = nxt.done > 0.5
  truncated = episode_step + 1 >= config.episode_length
  transition = dict(obs=env_state.obs, action=action, reward=nxt.reward, next_obs=nxt.obs,
                    done=terminated)
  return nxt, (episode_step + 1).astype(jnp.int32), terminated | truncated, transition


# ---- state --------------------------------------------------------------------------------------

def _nu_arrays(config, spec, exploration: Exploration | None) -> dict[str, jax.Array]:
  n = config.nu_size
  if n == 0:
    return {k: jnp.zeros((0,) + s, d) for k, (s, d) in
            replay.transition_spec(spec.observation_size, spec.action_size).items()}
  if exploration is None:
    raise ExplorationError(f"algo {config.algo!r} needs an exploration dataset; pass lazyrl.load_exploration(...)")
  if exploration.env and exploration.env != config.env:
    raise ExplorationError(f"exploration dataset is for env {exploration.env!r}, not {config.env!r}")
  if exploration.per_seed:  # stacked by datasets.format.stack_seeds; under vmap each seed sees its own
    raise ExplorationError(
        f"exploration holds one dataset per seed ({exploration.observations.shape[0]} seeds) and init "
        f"makes one seed's state: map over the seeds (lazyrl.run.runner.init_seeds, or "
        f"jax.vmap(lazyrl.init, in_axes=(None, 0, 0))) or pass one seed's dataset "
        f"(jax.tree.map(lambda a: a[k], exploration))")
  have = exploration.observations.shape[0]
  if have < n:
    raise ExplorationError(
        f"exploration dataset has {have} transitions but the config needs {n} "
        f"(expert_size={config.expert_size} + {config.exploration_to_model_buffer if config.exploration_includes_initial else 0})")
  if exploration.observations.shape[1:] != (spec.observation_size,) or \
     exploration.actions.shape[1:] != (spec.action_size,):
    raise ExplorationError(
        f"exploration dataset shapes {exploration.observations.shape[1:]}/{exploration.actions.shape[1:]} "
        f"do not match env {config.env!r} ({spec.observation_size}/{spec.action_size})")
  return dict(obs=exploration.observations[:n], action=exploration.actions[:n],
              reward=exploration.rewards[:n], next_obs=exploration.next_observations[:n],
              done=exploration.terminals[:n].astype(bool))


@at_config_precision
def init(config, key: jax.Array, exploration: Exploration | None = None) -> TrainingState:
  """The training state of one seed after docs/algorithm.md §1.5 setup (steps 1-5).

  Builds networks, optimizers and buffers, runs ``initial_exploration_steps`` real steps with the
  untrained learner's sampled actions (into ``model_data`` and ``real_data``), then copies the
  first ``exploration_to_model_buffer`` rows of ν into ``model_data``. Jittable and vmappable
  over ``key``.
  """
  c = components(config)
  nu = _nu_arrays(config, c.spec, exploration)
  k_sac, k_model, k_env, k_explore, k_next = jax.random.split(key, 5)
  tspec = replay.transition_spec(c.spec.observation_size, c.spec.action_size)
  sac_state = sac.init_sac(config, c.networks, k_sac)
  model = model_fit.init_model(config, k_model, c.spec.observation_size, c.spec.action_size)
  model_data = replay.init(config.model_data_capacity, tspec)
  real_data = replay.init(config.num_steps, tspec)
  rollout_data = replay.init(config.max_rollout_buffer_capacity, tspec,
                             capacity=config.rollout_buffer_capacity(config.rollout_length(0)))
  # A placeholder of the env state's structure: the first env_step resets it (one MJX reset in
  # the compiled init instead of two).
  env_state = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype),
                           jax.eval_shape(functools.partial(reset_env, config), k_env))

  def explore(carry, key):
    env_state, t, reset, model_data, real_data = carry
    k_act, k_reset = jax.random.split(key)
    act = lambda obs: c.networks.sample(sac_state.actor_params, obs[None], k_act)[0][0]
    env_state, t, reset, tr = env_step(config, env_state, t, reset, act, k_reset)
    return (env_state, t, reset, replay.add(model_data, tr), replay.add(real_data, tr)), None

  if config.initial_exploration_steps:
    (env_state, _, _, model_data, real_data), _ = jax.lax.scan(
        explore, (env_state, jnp.int32(0), jnp.bool_(True), model_data, real_data),
        jax.random.split(k_explore, config.initial_exploration_steps))
  else:
    env_state = reset_env(config, k_env)
  if config.uses_exploration and config.exploration_to_model_buffer:
    m = config.exploration_to_model_buffer
    model_data = replay.add_batch(model_data, {k: v[:m] for k, v in nu.items()})
  model_metrics = {k: jnp.float32(0) for k in MODEL_METRICS}
  if config.uses_mm_loss:
    model_metrics["model_extra_loss"] = jnp.float32(0)
  mm_values = None
  if config.is_mm:
    mm_values = mm.init_ring(config.mm_num_values, sac_state.actor_params, sac_state.critic_params)
  return TrainingState(
      key=k_next, sac=sac_state, model=model, model_data=model_data, real_data=real_data,
      rollouts=rollout_data, nu=nu, env_state=env_state, episode_step=jnp.int32(0),
      needs_reset=jnp.bool_(True), env_steps=jnp.int32(0), epoch=jnp.int32(0),
      model_metrics=model_metrics, finite=jnp.bool_(True), faults=jnp.int32(0), mm_values=mm_values)


# ---- pieces of one real step ----------------------------------------------------------------

def _real_step(config, state: TrainingState) -> TrainingState:
  """Steps 2-3: a mean-action real step into D and the real data; one ν sample into D."""
  networks = components(config).networks
  key, k_reset, k_nu = jax.random.split(state.key, 3)
  act = lambda obs: networks.mean_action(state.sac.actor_params, obs[None])[0]
  env_state, t, reset, tr = env_step(config, state.env_state, state.episode_step, state.needs_reset,
                                     act, k_reset)
  model_data = replay.add(state.model_data, tr)
  if config.uses_exploration:
    j = jax.random.randint(k_nu, (), 0, config.nu_size)
    model_data = replay.add(model_data, {k: v[j] for k, v in state.nu.items()})
  return state.replace(key=key, env_state=env_state, episode_step=t, needs_reset=reset,
                       model_data=model_data, real_data=replay.add(state.real_data, tr))


def _rollout_starts(config, state: TrainingState, k_coin: jax.Array, k_start: jax.Array,
                    k_nu: jax.Array) -> jax.Array:
  """The start states of a fit's branched rollouts (docs/algorithm.md §1.5 step 4c): the learner's real states
  for MBPO-SysID, else states of D, for LAMPS all from ν with probability ``model_exp_ratio``."""
  n = config.rollout_batch_size
  if config.is_sysid:
    return replay.sample(state.real_data, k_start, n)["obs"]
  start = replay.sample(state.model_data, k_start, n)["obs"]
  if config.is_lamps and config.model_exp_ratio > 0:
    use_nu = jax.random.uniform(k_coin) < config.model_exp_ratio
    start = jnp.where(use_nu, replay.sample_rows(state.nu, k_nu, n)["obs"], start)
  return start


def _fit(config, state: TrainingState, key: jax.Array) -> tuple[model_fit.ModelState, Metrics]:
  """Step 4's fit: the ensemble fitted on D (LAMPS-MM: with the value-moment loss over the ring of past
  value functions) and the fit's metrics."""
  extra = None
  if config.uses_mm_loss:
    c = components(config)
    extra = mm.make_value_moment_loss(config, c.networks, c.spec.termination, state.mm_values,
                                      state.model_data, jax.random.fold_in(key, 1))  # the fit's own stream is key's
  return model_fit.fit(config, state.model, state.model_data, key, extra_loss=extra)


def _rollout(config, state: TrainingState, model: model_fit.ModelState, start: jax.Array,
             key: jax.Array) -> tuple[replay.Ring, jax.Array]:
  """Step 4's rollouts: branched rollouts of ``model`` from ``start`` into the rollout buffer. Returns the
  buffer and whether every stored prediction is finite (True without ``check_finite``)."""
  c = components(config)
  sample = functools.partial(c.networks.sample, state.sac.actor_params)
  out = rollouts.branched_rollout(model, sample, c.spec.termination, start,
                                  rollouts.rollout_length(config, state.epoch), state.rollouts, key,
                                  with_finite=config.check_finite)
  return out if config.check_finite else (out, jnp.bool_(True))


def _fit_and_rollout(config, state: TrainingState) -> TrainingState:
  """Step 4: fit the ensemble on D, then branched rollouts into the rollout buffer; the fit's
  metrics, parameters and the rollouts' predictions are checked for NaN / inf."""
  c = components(config)
  key, k_fit, k_coin, k_start, k_nu, k_roll = jax.random.split(state.key, 6)
  model, fit_metrics = c.fit(state, k_fit)
  start = _rollout_starts(config, state, k_coin, k_start, k_nu)
  rollout_data, predictions_ok = c.rollout(state, model, start, k_roll)
  fault_mask, finite = numerics.check(config, state, model_loss=fit_metrics, model_params=model.params,
                                      model_predictions=predictions_ok)
  return state.replace(key=key, model=model, rollouts=rollout_data, model_metrics=fit_metrics,
                       faults=fault_mask, finite=finite)


def sac_batches(config, state: TrainingState, key: jax.Array) -> tuple[replay.Transition, replay.Transition, jax.Array]:
  """One SAC update's data (docs/algorithm.md §1.4-1.5): the critic's batch (model rollouts, or D with
  probability ``real_data_ratio``), the actor's batch (the critic's, or for the disadvantage actor
  loss the ``actor_state_source`` states) and the update's own key. ``benchmarks/floor.py`` times it."""
  bsz = config.sac_batch_size
  k_model, k_real, k_use, k_actor, k_coin, k_nu, k_up = jax.random.split(key, 7)
  critic_batch = replay.sample(state.rollouts, k_model, bsz)
  if config.real_data_ratio > 0:
    use_real = jax.random.uniform(k_use) < config.real_data_ratio
    critic_batch = tree_where(use_real, replay.sample(state.model_data, k_real, bsz), critic_batch)
  actor_batch = critic_batch
  if config.actor_loss == "disadvantage":
    source = config.actor_state_source
    if source == "exploration":
      actor_batch = replay.sample_rows(state.nu, k_nu, bsz)
    else:
      actor_batch = replay.sample(state.real_data, k_actor, bsz)
      if source == "mixture" and config.policy_exp_ratio > 0:
        use_nu = jax.random.uniform(k_coin) < config.policy_exp_ratio
        actor_batch = tree_where(use_nu, replay.sample_rows(state.nu, k_nu, bsz), actor_batch)
  return critic_batch, actor_batch, k_up


def _sac_updates(config, state: TrainingState, acc: Metrics) -> tuple[TrainingState, Metrics]:
  """Step 5: ``num_sac_updates_per_step`` updates (``actor_loss``, docs/algorithm.md §1.4)."""
  update = components(config).update

  def one(carry, key):
    s, acc = carry
    critic_batch, actor_batch, k_up = sac_batches(config, state, key)
    s, m = update(s, critic_batch, actor_batch, k_up)
    acc = {k: acc[k] + m[k] for k in SAC_METRICS} | {"alpha": m["alpha"], "updates": acc["updates"] + 1}
    return (s, acc), None

  def block(args):
    s, acc, key = args
    key, sub = jax.random.split(key)
    (s, acc), _ = jax.lax.scan(one, (s, acc), jax.random.split(sub, config.num_sac_updates_per_step),
                               unroll=config.sac_scan_unroll)
    return s, acc, key

  ready = ((state.rollouts.size >= config.sac_batch_size)
           & ((state.env_steps + 1) % config.sac_updates_every_steps == 0))
  s, acc, key = maybe(ready, block, (state.sac, acc, state.key))
  return state.replace(sac=s, key=key), acc


# ---- the epoch ----------------------------------------------------------------------------------

def _begin_epoch(config, state: TrainingState) -> TrainingState:
  """Epoch start: size the rollout buffer for this epoch's rollout length; reset the real env."""
  capacity = config.rollout_buffer_capacity(rollouts.rollout_length(config, state.epoch))
  lo_len, hi_len = config.rollout_schedule[2:]
  # resize() is scalar-only unless the capacity can shrink (a decreasing schedule): no maybe(), whose
  # batched predicate would make vmap select over (copy) the whole buffer.
  rollout_data = replay.resize(state.rollouts, capacity, can_shrink=hi_len < lo_len)
  return state.replace(rollouts=rollout_data, needs_reset=jnp.bool_(True))


def _count_model_work(config, work: Metrics, fitted: jax.Array, state: TrainingState) -> Metrics:
  """Counts a fit, its model epochs and minibatch steps (what ``benchmarks/floor.py`` counts)."""
  n_train, _, _ = model_fit.holdout_split(config, state.model_data.size)
  epochs = jnp.where(fitted, state.model_metrics["model_train_epochs"], 0.0)
  batches = model_fit.num_minibatches(config, n_train).astype(jnp.float32)
  return {"model_fits": work["model_fits"] + fitted.astype(jnp.float32),
          "model_epochs": work["model_epochs"] + epochs,
          "model_minibatches": work["model_minibatches"] + epochs * batches}


def _train(config, state: TrainingState) -> tuple[TrainingState, Metrics]:
  """The epoch up to its end check: ``epoch_length`` real steps with their fits, rollouts and SAC
  updates, the PDAM diagnostics, LAMPS-MM's ring push, the evaluation, and every metric of
  :func:`lamps_step` but ``nonfinite``. The state's epoch counter is not yet advanced."""
  c = components(config)
  state = _begin_epoch(config, state)

  def step(carry, i):
    state, acc, work = carry
    state = _real_step(config, state)
    if config.epoch_length % config.train_interval == 0:
      # Every epoch starts at a multiple of the interval, so the fit is due at the same step of
      # every epoch for every seed: an unbatched predicate, so vmap runs the fit as a plain loop
      # instead of selecting between the fitted and the old state (a copy of every buffer).
      due = (i + 1) % config.train_interval == 0
    else:
      due = (state.env_steps + 1) % config.train_interval == 0
    state = maybe(due, functools.partial(_fit_and_rollout, config), state)
    work = _count_model_work(config, work, due, state)
    state, acc = _sac_updates(config, state, acc)
    return state.replace(env_steps=state.env_steps + 1), acc, work

  acc0 = {k: jnp.float32(0) for k in SAC_METRICS} | {"alpha": state.sac.alpha, "updates": jnp.int32(0)}
  work0 = {k: jnp.float32(0) for k in MODEL_WORK}
  def body(carry, i):
    return step(carry, i), None

  (state, acc, work), _ = jax.lax.scan(body, (state, acc0, work0), jnp.arange(config.epoch_length))

  diagnostics = {}
  if config.pdam_diagnostics:  # key folded off the state's key: the training stream is unchanged
    diagnostics = pdam.pdam_metrics(
        config, c.networks, c.spec.termination, state.sac, state.model, state.nu, state.model_data,
        state.real_data, jax.random.fold_in(state.key, pdam.KEY_TAG))
  if config.is_mm:
    state = state.replace(mm_values=mm.push(state.mm_values, state.epoch, state.sac.actor_params,
                                            state.sac.critic_params, state.sac.alpha))
  key, k_eval = jax.random.split(state.key)
  evaluation = evaluate(config, state, k_eval, config.num_eval_episodes)

  count = jnp.maximum(acc["updates"], 1).astype(jnp.float32)
  metrics = dict({k: acc[k] / count for k in SAC_METRICS}, alpha=acc["alpha"], **state.model_metrics,
                 **diagnostics, **work, eval_return=evaluation["eval_return"],
                 env_steps=(state.env_steps * config.env_steps_multiplier).astype(jnp.float32),
                 epoch=state.epoch.astype(jnp.float32),
                 sac_updates=acc["updates"].astype(jnp.float32),
                 rollout_length=rollouts.rollout_length(config, state.epoch).astype(jnp.float32),
                 sac_buffer_size=state.rollouts.size.astype(jnp.float32))
  if c.spec.reports_success:
    metrics["success_rate"] = evaluation["success_rate"]
  return state.replace(key=key), metrics


@at_config_precision
def lamps_step(config, state: TrainingState) -> tuple[TrainingState, Metrics]:
  """Exactly one training epoch (docs/algorithm.md §1.5 loop body), then evaluation: the epoch of every
  algorithm (``lamps``, ``lamps-mm``, ``mbpo``, ``mbpo-sysid``, ``mbpo-sysid-2x``; the module
  docstring says how they differ).

  Pure and jittable with ``config`` static; vmappable over ``state``. ``metrics`` holds scalars:
  ``eval_return`` (and ``success_rate`` where the env reports it), ``env_steps`` (as the paper's
  code logs it: x2 for MBPO-SysID), the last model fit's ``model_*``, the epoch's mean SAC
  ``critic_loss``, ``actor_loss``, ``alpha_loss``, ``entropy``, ``batch_reward``, the final
  ``alpha``, ``rollout_length``, ``sac_updates``, ``sac_buffer_size`` (rows of model rollouts),
  the epoch's model work ``model_fits``, ``model_epochs``, ``model_minibatches``, and
  ``nonfinite`` (0, or the bitmask of the ``NONFINITE_QUANTITIES`` that held NaN / inf, and
  shifted by 8 those found first; :func:`lazyrl.engine.numerics.fault_names`); with
  ``pdam_diagnostics`` the ``pdam_*`` terms (:mod:`lazyrl.engine.pdam`), for LAMPS-MM
  ``model_extra_loss`` (the weighted value-moment loss of the last fit).

  The epoch is :func:`_train` (through ``components(config).train``), then its end check of the
  SAC metrics, the actor, the critics and the evaluation (:func:`lazyrl.engine.numerics.check`).
  """
  state, metrics = components(config).train(state)
  sac_state = state.sac
  fault_mask, finite = numerics.check(
      config, state, sac_loss={k: metrics[k] for k in sac.UPDATE_METRICS},
      actor_params=sac_state.actor_params,
      critic_params=(sac_state.critic_params, sac_state.target_critic_params),
      eval_return=metrics["eval_return"])
  metrics["nonfinite"] = fault_mask.astype(jnp.float32)
  return state.replace(epoch=state.epoch + 1, faults=fault_mask, finite=finite), metrics


def lamps_step_seeds(config, states: TrainingState) -> tuple[TrainingState, Metrics]:
  """``jax.vmap(lamps_step, in_axes=(None, 0))`` for seeds that share one clock (the runner's case).

  Every seed of a run is at the same epoch and has made the same number of real steps, so the
  epoch counter and the write pointers, sizes and capacities of ``model_data`` and ``real_data``
  (which grow by the same rows per step in every seed) are taken from seed 0 and passed
  unbatched. The rollout length and the rollout-buffer capacity become unbatched too, and so do
  the trip counts that follow the data's size: the branched-rollout loop, a fit's minibatch loop
  and its holdout score run as plain loops. (With a batched trip count, ``vmap`` turns a loop into
  a ``while`` that selects between the new and the old carry on every trip: the rollout buffer on
  every rollout step, the ensemble's parameters and Adam moments on every minibatch.) Same numbers
  as the plain vmap; the states' layout is unchanged. The seed axis is named
  ``faults.SEED_AXIS`` (the testing aid's ``inject_nonfinite_seed`` reads it).
  """
  def clock(ring: replay.Ring) -> dict[str, jax.Array]:
    return dict(ptr=ring.ptr[0], size=ring.size[0], capacity=ring.capacity[0])

  def one(state, epoch, model_clock, real_clock):
    state = state.replace(epoch=epoch, model_data=state.model_data.replace(**model_clock),
                          real_data=state.real_data.replace(**real_clock))
    return lamps_step(config, state)

  return jax.vmap(one, in_axes=(0, None, None, None), axis_name=faults.SEED_AXIS)(
      states, states.epoch[0], clock(states.model_data), clock(states.real_data))


@at_config_precision
def evaluate(config, state: TrainingState, key: jax.Array, episodes: int) -> Metrics:
  """Mean-action episodes in the real env (docs/algorithm.md §1.5 step 6), vmapped over episodes.

  Returns ``eval_return`` (mean undiscounted return) and ``success_rate`` (fraction of episodes
  with return > 0).
  """
  c = components(config)
  actor_params = state.sac.actor_params

  def episode(k):
    def step(carry):
      s, ret, t = carry
      a = c.networks.mean_action(actor_params, s.obs[None])[0]
      s = strong(c.env.step(s, a))
      return s, ret + s.reward, t + 1

    # Steps until the episode ends (done) or reaches episode_length. Vmapped over episodes and
    # seeds, the loop runs until the last of them ends and holds the ended ones as they were: a
    # batch whose episodes all end early (an untrained policy) stops early, instead of stepping
    # every ended episode on to the full length.
    live = lambda carry: (carry[0].done < 0.5) & (carry[2] < config.episode_length)
    _, ret, _ = jax.lax.while_loop(live, step, (reset_env(config, k), jnp.float32(0), jnp.int32(0)))
    return ret

  returns = jax.vmap(episode)(jax.random.split(key, episodes))
  return {"eval_return": jnp.mean(returns), "success_rate": jnp.mean((returns > 0).astype(jnp.float32)),
          "returns": returns}
