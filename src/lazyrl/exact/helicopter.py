"""Helicopter hover experiment: SysID (iLQR) vs LAMPS (one LQR pass at hover) (docs/algorithm.md §2.7–2.9).

`run_seed(config, key, expert)` is one seed's whole experiment: the nominal model, π₀ (iLQR on it),
the exploration data ν, then a `lax.scan` over iterations (real rollout with early stop → 100 samples
→ BFGS fit with restarts → plan → statistics). `run(config, keys)` vmaps it over seeds. Both
algorithms, given the same seed key, share θ_nom, π₀ and ν (the original reseeds numpy before each),
and also every later random draw (common random numbers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp

from lazyrl.exact import buffer as buf_lib
from lazyrl.exact import helicopter_fit as hfit
from lazyrl.exact.fitting import METHODS
from lazyrl.exact.control import FeedForwardController, IlqrConfig, hover_controller, identity_cost, ilqr, rollout
from lazyrl.exact.envs import helicopter as heli

ALGOS = ("sysid", "lamps")
METRICS = ("real_cost", "lqr_calls", "model_cost", "expert_model_cost", "model_error")


@dataclass(frozen=True)
class HelicopterConfig:
  """Constants of docs/algorithm.md §2.8 (`hover_sys_id.py`) and the planner/fit settings of §2.5–2.7."""

  algo: str = "lamps"  # "lamps" (pdl=True) or "sysid"
  num_iterations: int = 20
  samples_per_iteration: int = 100
  baseline_prob: float = 0.5
  horizon: int = heli.HORIZON
  dt: float = heli.DT
  num_expert_rollouts: int = 10  # ν = 10 noisy expert rollouts (1000 transitions)
  num_eval_rollouts: int = 100
  num_restarts: int = 4
  restart_scale: float = 0.1
  bfgs_gtol: float = 1e-3
  bfgs_maxiter: int | None = None  # None: scipy's default 200·20
  optimizer: str = "lbfgs"  # "lbfgs" (optax, default) or "bfgs" (jax.scipy); see fitting.py
  early_stop_norm: float = heli.EARLY_STOP_NORM
  correct_rotation: bool = False
  ilqr: IlqrConfig = field(default_factory=IlqrConfig)

  def __post_init__(self):
    if self.algo not in ALGOS:
      raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
    if self.optimizer not in METHODS:
      raise ValueError(f"optimizer must be one of {METHODS}, got {self.optimizer!r}")


def _dynamics(config: HelicopterConfig, params):
  return lambda x, u: heli.step(x, u, params, config.dt, None, config.correct_rotation)


def _cost(config: HelicopterConfig, dtype):
  return identity_cost(heli.STATE_DIM, heli.ACTION_DIM, config.horizon, 0.5, dtype)


def plan_sysid(config: HelicopterConfig, params):
  """SysID planner (iLQR to convergence, docs/algorithm.md §2.6); returns (controller, LQR calls)."""
  x0 = jnp.zeros(heli.STATE_DIM, params.dtype)
  res = ilqr(_dynamics(config, params), x0, _cost(config, params.dtype), config.horizon, config.ilqr)
  return res.controller, res.num_lqr_calls


def plan_lamps(config: HelicopterConfig, params):
  """LAMPS policy step: one backward pass at hover (docs/algorithm.md §2.6); returns (controller, 1)."""
  x0 = jnp.zeros(heli.STATE_DIM, params.dtype)
  ctrl = hover_controller(_dynamics(config, params), x0, _cost(config, params.dtype), config.horizon,
                          config.ilqr)
  return ctrl, jnp.ones((), jnp.int32)


def expert_controller(config: HelicopterConfig):
  """π* = SysID planner on θ* (noise-free); returns (controller, LQR calls) (docs/algorithm.md §2.8 step 2)."""
  return plan_sysid(config, jnp.asarray(heli.TRUE_PARAMS))


def real_rollout(config: HelicopterConfig, ctrl: FeedForwardController, key, early_stop: bool):
  """`rollout(..., add_noise=True)` in the real world θ* (docs/algorithm.md §2.3), fixed length H with masks.

  Returns (xs [H+1, n], us [H, m], valid [H] (transition t kept), cost). With early stop the
  episode ends at the first t with |[x_t; u_t]| > 5: transitions 0..t−1 are kept and the cost is
  the stage costs up to and including t, without a terminal cost.
  """
  params = jnp.asarray(heli.TRUE_PARAMS, ctrl.k.dtype)
  noise = heli.sample_noise(key, (config.horizon,))
  sf = config.ilqr.standard_form

  def body(carry, inp):
    x, done, cost = carry
    t, w = inp
    u = ctrl.act(x, t, sf)
    c = heli.stage_cost(x, u)
    stop = early_stop & (jnp.linalg.norm(jnp.concatenate([x, u])) > config.early_stop_norm)
    cost = cost + jnp.where(done, 0.0, c)
    valid = ~(done | stop)
    x_next = heli.step(x, u, params, config.dt, w, config.correct_rotation)
    return (x_next, done | stop, cost), (x, u, valid)

  x0 = jnp.zeros(heli.STATE_DIM, params.dtype)
  init = (x0, jnp.zeros((), bool), jnp.zeros((), params.dtype))
  (x_last, done, cost), (xs, us, valid) = jax.lax.scan(body, init, (jnp.arange(config.horizon), noise))
  cost = cost + jnp.where(done, 0.0, heli.terminal_cost(x_last))
  return jnp.concatenate([xs, x_last[None]]), us, valid, cost


def real_cost(config: HelicopterConfig, ctrl: FeedForwardController, key):
  """`costs`: mean real-world cost over `num_eval_rollouts` noisy rollouts, no early stop (§2.9)."""
  keys = jax.random.split(key, config.num_eval_rollouts)
  return jnp.mean(jax.vmap(lambda k: real_rollout(config, ctrl, k, False)[3])(keys))


def model_cost(config: HelicopterConfig, ctrl: FeedForwardController, params):
  """One noise-free rollout of ``ctrl`` in the model ``params`` (`costs_model`, §2.9)."""
  x0 = jnp.zeros(heli.STATE_DIM, params.dtype)
  return rollout(_dynamics(config, params), ctrl, x0, _cost(config, params.dtype),
                 config.ilqr.standard_form)[2]


def fit_loss(config: HelicopterConfig, params, data: dict, mask):
  """ℓ(θ) of docs/algorithm.md §2.7 on a data set (used for the logged `model_errors` on ν)."""
  return hfit.fit_loss(params, data, mask, config.dt, config.correct_rotation)


def fit_model(config: HelicopterConfig, data: buf_lib.Buffer, nominal, key):
  """`fit_model`: BFGS (gtol 1e-3) from θ_nom and 4 restarts θ_nom + 0.1·N(0, I); best loss (§2.7)."""
  params, _ = hfit.fit_model(data.data, data.mask(), nominal, key, config.num_restarts,
                             config.restart_scale, config.bfgs_gtol, config.bfgs_maxiter, config.dt,
                             config.correct_rotation, config.optimizer)
  return params


def exploration_data(config: HelicopterConfig, expert: FeedForwardController, key):
  """ν: `num_expert_rollouts` noisy expert rollouts, no early stop, stored as transitions (docs/algorithm.md §2.8 step 3)."""
  keys = jax.random.split(key, config.num_expert_rollouts)
  xs, us, _, _ = jax.vmap(lambda k: real_rollout(config, expert, k, False))(keys)
  n = config.num_expert_rollouts * config.horizon
  return {"x": xs[:, :-1].reshape(n, -1), "u": us.reshape(n, -1), "x_next": xs[:, 1:].reshape(n, -1)}


def sample_transitions(config: HelicopterConfig, nu: dict, xs, us, valid, key):
  """100 samples: each from ν with prob. 0.5 (always if the rollout kept no transition), else a
  uniformly random kept transition of the learner's rollout (docs/algorithm.md §2.8 step 5)."""
  k_coin, k_nu, k_roll = jax.random.split(key, 3)
  b = config.samples_per_iteration
  n_valid = jnp.sum(valid)
  from_nu = (jax.random.uniform(k_coin, (b,)) < config.baseline_prob) | (n_valid == 0)
  i_nu = jax.random.randint(k_nu, (b,), 0, nu["x"].shape[0])
  i_roll = jax.random.randint(k_roll, (b,), 0, jnp.maximum(n_valid, 1))
  pick = lambda a, r: jnp.where(from_nu[:, None], a[i_nu], r[i_roll])
  return {"x": pick(nu["x"], xs[:-1]), "u": pick(nu["u"], us), "x_next": pick(nu["x_next"], xs[1:])}


def _stats(config, ctrl, params, expert, nu, calls, key):
  nu_mask = jnp.ones(nu["x"].shape[0], bool)
  return {
      "real_cost": real_cost(config, ctrl, key),
      "lqr_calls": calls,
      "model_cost": model_cost(config, ctrl, params),
      "expert_model_cost": model_cost(config, expert, params),
      "model_error": fit_loss(config, params, nu, nu_mask),
  }


def run_seed(config: HelicopterConfig, key, expert: FeedForwardController, progress=None):
  """One seed of `hover_sys_id(pdl)` (docs/algorithm.md §2.8). Returns (metric -> [K+1], expert real cost)."""
  plan = plan_lamps if config.algo == "lamps" else plan_sysid
  k_nom, k_nu, k_eval0, k_loop, k_best = jax.random.split(key, 5)
  nominal = heli.nominal_params(k_nom)
  ctrl0, calls0 = plan_sysid(config, nominal)  # both algorithms start with iLQR on θ_nom
  nu = exploration_data(config, expert, k_nu)
  stats0 = _stats(config, ctrl0, nominal, expert, nu, calls0, k_eval0)
  capacity = config.num_iterations * config.samples_per_iteration
  data0 = buf_lib.empty(capacity, {k: v[0] for k, v in nu.items()})

  def iteration(carry, inp):
    ctrl, data, calls = carry
    n, k = inp
    k_roll, k_samp, k_fit, k_eval = jax.random.split(k, 4)
    xs, us, valid, _ = real_rollout(config, ctrl, k_roll, True)
    data = buf_lib.append(data, sample_transitions(config, nu, xs, us, valid, k_samp))
    params = fit_model(config, data, nominal, k_fit)
    ctrl, c = plan(config, params)
    calls = calls + c
    if progress is not None:
      jax.debug.callback(progress, n)
    return (ctrl, data, calls), _stats(config, ctrl, params, expert, nu, calls, k_eval)

  keys = jax.random.split(k_loop, config.num_iterations)
  _, stats = jax.lax.scan(iteration, (ctrl0, data0, calls0), (jnp.arange(config.num_iterations), keys))
  series = {m: jnp.concatenate([stats0[m][None], stats[m]]) for m in METRICS}
  return series, real_cost(config, expert, k_best)


def run(config: HelicopterConfig, keys, progress=None):
  """All seeds as one jitted `vmap` of :func:`run_seed`; returns (series [S, K+1], expert costs [S],
  expert LQR calls)."""

  @jax.jit
  def go(keys):
    expert, expert_calls = expert_controller(config)
    series, best = jax.vmap(partial(run_seed, config, expert=expert, progress=progress))(keys)
    return series, best, expert_calls

  return go(keys)
