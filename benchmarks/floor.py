#!/usr/bin/env python
"""The floor of one LAMPS epoch: its unit operations timed alone, on the same device, in one run.

    python benchmarks/floor.py --env ant --seeds 1 5
    python benchmarks/floor.py --env halfcheetah --seeds 1 --set sac_hidden_size=256
    python benchmarks/floor.py --env ant --seeds 1 5 --units sac_update sac_sample sac_critic sac_adam sac_polyak

An epoch (docs/algorithm.md §1.5) is made of five kinds of work. Each is timed here inside a ``lax.scan`` with
nothing else in it, vmapped over the seeds exactly as the epoch is:

==================  ==========================================================  =====================
unit                one iteration                                               count per epoch
==================  ==========================================================  =====================
``sac_update``      sample a batch (and the actor's batch) + critic, actor and  ``sac_updates``
                    α update + Polyak (``sac_batch_size``, ``sac_hidden_size``)
``model_step``      one ensemble minibatch: gather, NLL gradient, Adam          ``model_minibatches``
``model_epoch``     per model epoch: the shuffle of the data and the holdout    ``model_epochs``
                    score (over the filled validation slots, at the states'
                    model-data size)
``rollout_step``    one branched-rollout step of ``rollout_batch_size`` starts  ``model_fits`` × length
                    (policy sample, elite sample, termination, masked insert)
``env_step``        one real env step with the mean action (batch = seeds)      ``epoch_length``
``eval_step``       one evaluation step (batch = seeds × eval episodes)         ``episode_length``
``mm_real_values``  LAMPS-MM only: V_k(s') of the data for the K value          ``model_fits``
                    functions (once per fit, at the states' model-data size)
==================  ==========================================================  =====================

For LAMPS-MM (``--algo lamps-mm``) ``model_step`` includes the value-moment loss with all K
slots of the ring filled (as from epoch K on), and ``mm_real_values`` is part of the floor.

The floor of an epoch is Σ count × unit time, with the counts that epoch really had (from its
metrics; :func:`floor_seconds`). ``iteration_time.py`` reports measured epoch time / floor. What
the floor leaves out: per-fit work that is not per minibatch or per model epoch (the normalizer
over the buffer, the bootstrap draw, elite selection), the rollout buffer's resize, and the host.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

UNITS = ("sac_update", "model_step", "model_epoch", "rollout_step", "env_step", "eval_step")
MM_UNITS = ("mm_real_values",)  # LAMPS-MM's per-fit work (floor units of algo lamps-mm)
# Timed ablations of ``sac_update`` (``--units``; not part of the floor): which part of the update
# makes its cost grow with the seeds. ``sac_sample``: the batches alone; ``sac_critic``: batches +
# critic gradient + its Adam step (the same critic step as the update's, bitwise); ``sac_adam``: the
# Adam steps of critic and actor alone (the parameters as gradients); ``sac_polyak``: the target
# update alone.
SAC_PARTS = ("sac_sample", "sac_critic", "sac_adam", "sac_polyak")


def default_units(config) -> tuple[str, ...]:
  """The floor's units for ``config``'s algorithm."""
  return UNITS + (MM_UNITS if config.uses_mm_loss else ())


def device_slug(dev: str) -> str:
  """'cpu', 'h100', 'h200': the file-name tag of a device."""
  return "cpu" if dev == "cpu" else dev.split()[1].lower() if len(dev.split()) > 1 else dev.lower()


def _filled(ring):
  """The ring with every row of its logical capacity counted as data (zeros are fine to time)."""
  return ring.replace(size=ring.capacity)


def unit_functions(config):
  """``{unit: (fn, pick, iterations)}`` for one seed.

  ``fn(state, carry, key) -> carry`` is scanned ``iterations`` times over ``carry = pick(state)``,
  the part of the state the unit writes; the rest of the state is read-only (not copied).
  """
  import optax
  from lazyrl.engine import sac
  from lazyrl.engine import mbrl, mm
  from lazyrl.engine import replay
  from lazyrl.engine import ensemble, model_fit

  comps = mbrl.components(config)
  spec, env, networks, update = comps.spec, comps.env, comps.networks, comps.update
  model_minibatch = model_fit.make_minibatch_step(config)

  def full_ring(state):
    """LAMPS-MM's ring with every slot filled (the value term's cost from epoch K on)."""
    return state.mm_values.replace(filled=jnp.ones_like(state.mm_values.filled))

  def minibatch_step(state, key):
    """The fit's minibatch step; LAMPS-MM's with its value term (V_k(s') as if precomputed)."""
    if not config.uses_mm_loss:
      return model_minibatch
    k = config.mm_num_values
    real = jnp.broadcast_to(state.model_data.data["reward"], (k, state.model_data.storage))  # not a constant
    extra = mm.make_value_moment_loss(config, networks, spec.termination, full_ring(state),
                                      state.model_data, key, real=real)
    return model_fit.make_minibatch_step(config, extra)

  def sac_update(state, sac_state, key):
    critic_batch, actor_batch, k_up = mbrl.sac_batches(config, state, key)
    return update(sac_state, critic_batch, actor_batch, k_up)[0]

  opt = sac.make_optimizer(config)
  critic_grad = jax.grad(sac.make_critic_loss(config, networks))

  def sac_sample(state, acc, key):
    critic_batch, actor_batch, _ = mbrl.sac_batches(config, state, key)
    return acc + sum(jnp.sum(x) for x in jax.tree.leaves((critic_batch, actor_batch))
                     if jnp.issubdtype(x.dtype, jnp.floating))

  def sac_critic(state, s, key):
    critic_batch, _, k_up = mbrl.sac_batches(config, state, key)
    k_critic, _ = jax.random.split(k_up)  # as sac.make_update splits it
    g = critic_grad(s.critic_params, s.actor_params, s.target_critic_params, s.alpha, critic_batch, k_critic)
    u, o = opt.update(g, s.critic_opt_state, s.critic_params)
    return s.replace(critic_params=optax.apply_updates(s.critic_params, u), critic_opt_state=o)

  def sac_adam(state, s, key):
    del state, key
    cu, co = opt.update(s.critic_params, s.critic_opt_state, s.critic_params)
    au, ao = opt.update(s.actor_params, s.actor_opt_state, s.actor_params)
    return s.replace(critic_params=optax.apply_updates(s.critic_params, cu), critic_opt_state=co,
                     actor_params=optax.apply_updates(s.actor_params, au), actor_opt_state=ao)

  def sac_polyak(state, s, key):
    del state, key
    return s.replace(target_critic_params=sac.polyak(s.target_critic_params, s.critic_params, config.sac_tau))

  def model_step(state, model, key):
    data = state.model_data
    rows = jax.random.randint(key, (config.ensemble_size, config.model_batch_size), 0, data.storage)
    d = {k: v[rows] for k, v in data.data.items()}  # (E, B, ...): each member its own rows
    x = ensemble.inputs(d["obs"], d["action"])
    y = ensemble.targets(d["obs"], d["next_obs"], d["reward"])
    valid = jnp.ones((config.model_batch_size,), bool)
    model, _, _ = minibatch_step(state, key)(model, model.normalizer(x), y, valid, rows, key)
    return model

  def model_epoch(state, model, key):
    data = state.model_data  # not filled (measure_units): the holdout has the state's real size
    order = model_fit.random_order(key, data.size, data.storage)
    _, _, count = model_fit.holdout_split(config, data.size)  # as model_fit.fit counts it
    idx = order[:model_fit.validation_width(config, data.storage)]
    x = model.normalizer(ensemble.inputs(data.data["obs"][idx], data.data["action"][idx]))
    y = ensemble.targets(data.data["obs"][idx], data.data["next_obs"][idx], data.data["reward"][idx])
    val = model_fit.holdout_score(model, x, y, count, config.model_score_chunk)
    # Feed the score back so the work is not dead code (a no-op on the parameters' values).
    params = jax.tree.map(lambda p: p + 0.0 * jnp.sum(val), model.params)
    return model.replace(params=params)

  def rollout_step(state, rollout_data, key):
    k_act, k_model = jax.random.split(key)
    model = state.model
    obs = state.model_data.data["obs"][:config.rollout_batch_size]  # start states: drawn once per rollout
    action, _ = networks.sample(state.sac.actor_params, obs, k_act)
    next_obs, reward = model.sample(obs, action, k_model)
    done = jax.vmap(spec.termination)(next_obs)
    return replay.add_batch(rollout_data, dict(obs=obs, action=action, reward=reward,
                                               next_obs=next_obs, done=done), mask=~done)

  def env_step(state, carry, key):
    env_state, t, reset = carry
    act = lambda obs: networks.mean_action(state.sac.actor_params, obs[None])[0]
    env_state, t, reset, _ = mbrl.env_step(config, env_state, t, reset, act, key)
    return env_state, t, reset

  def eval_step(state, env_state, key):
    del key
    def one(s):
      a = networks.mean_action(state.sac.actor_params, s.obs[None])[0]
      return env.step(s, a)
    # The evaluation's batch: num_eval_episodes envs per seed (started from the training env state).
    envs = jax.tree.map(lambda x: jnp.broadcast_to(x, (config.num_eval_episodes,) + x.shape), env_state)
    return jax.tree.map(lambda x: x[0], jax.vmap(one)(envs))

  def mm_real_values(state, acc, key):
    data = state.model_data  # not filled (measure_units): rows [0, size) as a fit computes them
    return acc + jnp.sum(mm.real_values(networks, full_ring(state), data, key)[:, 0])

  model = lambda st: st.model
  return {"sac_update": (sac_update, lambda st: st.sac, 200), "model_step": (model_step, model, 200),
          "model_epoch": (model_epoch, model, 20),
          "rollout_step": (rollout_step, lambda st: st.rollouts, 25),
          "env_step": (env_step, lambda st: (st.env_state, st.episode_step, st.needs_reset), 200),
          "eval_step": (eval_step, lambda st: st.env_state, 200),
          "sac_sample": (sac_sample, lambda st: jnp.float32(0), 200),
          "sac_critic": (sac_critic, lambda st: st.sac, 200), "sac_adam": (sac_adam, lambda st: st.sac, 200),
          "sac_polyak": (sac_polyak, lambda st: st.sac, 200),
          "mm_real_values": (mm_real_values, lambda st: jnp.float32(0), 5)}


def prepare_states(states):
  """``(filled, unfilled_model_data)``: the states with every ring counted as full (the units'
  read-only input), and the model data as given (for the units whose work follows its size)."""
  filled = states.replace(rollouts=jax.vmap(_filled)(states.rollouts),
                          model_data=jax.vmap(_filled)(states.model_data),
                          real_data=jax.vmap(_filled)(states.real_data))
  return filled, states.model_data


def unit_program(config, prepared, name: str, iters: int | None = None):
  """One unit's scan, compiled: ``(compiled, fresh, unit_states, iterations)``.

  ``compiled(unit_states, fresh(), key)`` runs ``iterations`` iterations of the unit (vmapped over
  the seeds) with its carry donated; ``prepared`` is :func:`prepare_states`'s output.
  """
  from lazyrl.util.jax_utils import matmul_precision  # pylint: disable=import-outside-toplevel
  states, unfilled_model_data = prepared
  seeds = int(states.env_steps.shape[0])
  fn, pick, default_iters = unit_functions(config)[name]
  iters = default_iters if iters is None else iters
  # model_epoch's work follows the data the fit really holds (its holdout score runs over the
  # filled validation slots): timed at the given states' model-data size, not the ring's capacity.
  unit_states = (states.replace(model_data=unfilled_model_data) if name in ("model_epoch", "mm_real_values")
                 else states)

  def run(states, carry, key):
    def body(c, k):
      return jax.vmap(fn)(states, c, jax.random.split(k, seeds)), None
    with matmul_precision(config):  # as lamps_step traces them
      return jax.lax.scan(body, carry, jax.random.split(key, iters))[0]

  fresh = lambda: jax.tree.map(jnp.copy, jax.vmap(pick)(unit_states))  # donated: written in place
  compiled = jax.jit(run, donate_argnums=1).lower(unit_states, fresh(), jax.random.key(0)).compile()
  return compiled, fresh, unit_states, iters


def time_program(compiled, fresh, unit_states, reps: int) -> list[float]:
  """Wall seconds of ``reps`` runs of a compiled unit program (:func:`unit_program`), each on a
  fresh carry, after one warm-up run."""
  jax.block_until_ready(compiled(unit_states, fresh(), jax.random.key(1)))  # warm-up
  times = []
  for r in range(reps):
    carry = jax.block_until_ready(fresh())
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(unit_states, carry, jax.random.key(2 + r)))
    times.append(time.perf_counter() - t0)
  return times


def measure_units(config, states, reps: int = 5, units=None, log=sys.stderr) -> dict[str, dict]:
  """Times every unit on ``states`` (the vmapped initial states of the seeds).

  Returns ``{unit: {"per_iteration_s", "compile_s", "iterations", "times_s"}}``: the median over
  ``reps`` runs of the scan, divided by its iteration count.
  """
  units = default_units(config) if units is None else units
  seeds = int(states.env_steps.shape[0])
  prepared = prepare_states(states)
  out = {}
  for name in units:
    t0 = time.perf_counter()
    compiled, fresh, unit_states, iters = unit_program(config, prepared, name)
    compile_s = time.perf_counter() - t0
    times = time_program(compiled, fresh, unit_states, reps)
    out[name] = {"per_iteration_s": float(np.median(times)) / iters, "compile_s": compile_s,
                 "iterations": iters, "times_s": times}
    print(f"[floor] seeds={seeds} {name}: {1e3 * out[name]['per_iteration_s']:.4f} ms/iteration "
          f"(compile {compile_s:.1f}s)", file=log, flush=True)
  return out


def epoch_counts(config, metrics) -> dict[str, float]:
  """How many of each unit one epoch did, from its metrics (means over seeds)."""
  mean = lambda k: float(np.mean(np.asarray(metrics[k])))
  fits = mean("model_fits") if "model_fits" in metrics else config.fits_per_epoch
  if "model_minibatches" in metrics:
    minibatches, model_epochs = mean("model_minibatches"), mean("model_epochs")
  else:  # older metrics: the last fit's epochs for every fit of the epoch (an over-estimate)
    n_train = mean("replay_size") * (1 - config.validation_ratio) if "replay_size" in metrics else 0.0
    model_epochs = fits * mean("model_train_epochs")
    minibatches = model_epochs * np.ceil(n_train / config.model_batch_size)
  counts = {"sac_update": mean("sac_updates"), "model_step": minibatches, "model_epoch": model_epochs,
            "rollout_step": fits * mean("rollout_length"), "env_step": float(config.epoch_length),
            "eval_step": float(config.episode_length)}
  if config.uses_mm_loss:
    counts["mm_real_values"] = fits
  return counts


def floor_seconds(units: dict[str, dict], counts: dict[str, float]) -> tuple[float, dict[str, float]]:
  """Σ count × unit time, and the seconds per unit."""
  parts = {k: counts[k] * units[k]["per_iteration_s"] for k in units if k in counts}
  return float(sum(parts.values())), parts


def main(argv=None) -> int:
  from lazyrl import config as cfg
  from lazyrl.run import runner
  from lazyrl.config import ALGOS
  from lazyrl.envs.registry import env_names
  from lazyrl.errors import LazyRLError
  import common  # pylint: disable=import-outside-toplevel

  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--env", required=True, choices=env_names())
  p.add_argument("--algo", default="lamps", choices=ALGOS)
  p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
  p.add_argument("--reps", type=int, default=5, help="timed runs per unit (median reported)")
  p.add_argument("--units", nargs="+", default=None, choices=UNITS + MM_UNITS + SAC_PARTS,
                 help="units to time (default: the floor's six, lamps-mm also mm_real_values; the "
                      "sac_* ablations split sac_update)")
  p.add_argument("--tag", default="", help="suffix for the result file name")
  p.add_argument("--exploration", default="random", help="'default', 'random' or a path")
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--out", default=os.path.join(HERE, "results"))
  args = p.parse_args(argv)
  if any(s < 1 for s in args.seeds) or args.reps < 1:
    print("floor.py: error: --seeds values and --reps must be >= 1", file=sys.stderr)
    return 2
  try:
    config = cfg.make_config(args.env, args.algo, **dict(cfg.parse_override(s) for s in args.set))
    exploration, source = common.exploration_for(config, args.exploration)
  except LazyRLError as e:
    print(f"floor.py: error: {e}", file=sys.stderr)
    return 2
  os.makedirs(args.out, exist_ok=True)
  dev = common.device_name()
  for seeds in args.seeds:
    states = runner.init_seeds(config, runner.seed_keys(range(seeds)), exploration)
    units = measure_units(config, states, args.reps, units=tuple(args.units) if args.units else None)
    r = {"device": dev, "env": args.env, "algo": args.algo, "seeds": seeds, "units": units,
         "overrides": args.set, "exploration": source, "jax_version": jax.__version__,
         "commit": common.commit()}
    name = f"floor_{args.env}_{args.algo}_{seeds}seeds_{device_slug(dev)}{('_' + args.tag) if args.tag else ''}.json"
    with open(os.path.join(args.out, name), "w") as f:
      json.dump(r, f, indent=2)
    print(json.dumps({"seeds": seeds, **{k: v["per_iteration_s"] for k, v in units.items()}}))
  return 0


if __name__ == "__main__":
  sys.exit(main())
