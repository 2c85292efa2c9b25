"""LDS experiment: SysID (MLE) vs LAMPS-MM (value moment matching, FTRL) (docs/algorithm.md Part 3).

`run_seed(config, key)` is one seed's `lds_sys_id(mle)`: a `lax.scan` over iterations of
(learner and expert real rollouts → 100 samples (coin 0.5, t ~ U{0..H−1}) → fit from (I, e₁) →
Riccati controller → its P list appended to the value-function buffer → real cost). `run` vmaps it
over seeds. The real world is deterministic, so randomness enters only through the samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp

from lazyrl.exact import buffer as buf_lib
from lazyrl.exact.fitting import METHODS, minimize
from lazyrl.exact.envs import lds

ALGOS = ("sysid", "lamps-mm")
METRICS = ("real_cost",)


@dataclass(frozen=True)
class LdsConfig:
  """Constants of docs/algorithm.md Part 3 (`lds_sys_id.py`)."""

  algo: str = "lamps-mm"  # "lamps-mm" (moment matching) or "sysid" (MLE)
  num_iterations: int = 50
  samples_per_iteration: int = 100
  baseline_prob: float = 0.5
  horizon: int = lds.HORIZON
  value_fn_buffer_size: int = 100  # `VALUE_FN_BUFFER_SIZE` (a deque: the oldest P lists drop out)
  gtol: float = 1e-5
  maxiter: int | None = None
  regularizer: float = lds.MM_REGULARIZER
  optimizer: str = "lbfgs"  # see lazyrl.exact.fitting

  def __post_init__(self):
    if self.algo not in ALGOS:
      raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
    if self.optimizer not in METHODS:
      raise ValueError(f"optimizer must be one of {METHODS}, got {self.optimizer!r}")


def controller(theta, horizon: int):
  """LQR of the time-invariant model θ (`lqr_ltv`): (K [H,1,5], P [H+1,5,5])."""
  return lds.lqr_policy(*lds.model_dynamics(theta, horizon))


def expert(horizon: int):
  """Expert: LQR on the true time-varying system; (K, P)."""
  return lds.lqr_policy(*lds.true_dynamics(horizon))


def real_rollout(K, horizon: int):
  """(xs, us, cost) of u_t = K_t x_t in the (deterministic) real world."""
  return lds.rollout(K, *lds.true_dynamics(horizon))


def sample_transitions(config: LdsConfig, learner, expert_traj, key):
  """100 samples (x_t, u_t, x_{t+1}, t): t ~ U{0..H−1}, the expert's transition with prob. 0.5
  else the learner's (docs/algorithm.md Part 3)."""
  k_coin, k_t = jax.random.split(key)
  b = config.samples_per_iteration
  from_expert = jax.random.uniform(k_coin, (b,)) < config.baseline_prob
  t = jax.random.randint(k_t, (b,), 0, config.horizon)
  (xl, ul), (xe, ue) = learner, expert_traj
  pick = lambda e, l: jnp.where(from_expert[:, None], e, l)
  return {"x": pick(xe[t], xl[t]), "u": pick(ue[t], ul[t]), "x_next": pick(xe[t + 1], xl[t + 1]), "t": t}


def fit(config: LdsConfig, data: buf_lib.Buffer, P_buffer, P_count):
  """`fit_model_mle` / `fit_model_moment` from (I, e₁) (gtol 1e-5, exact gradients)."""
  mask = data.mask()
  if config.algo == "sysid":
    loss = lambda th: lds.mle_loss(th, data.data, mask)
  else:
    P_mask = jnp.arange(P_buffer.shape[0]) < P_count
    stats = lds.moment_statistics(data.data, mask, P_buffer, P_mask)
    loss = lambda th: lds.moment_loss_from_statistics(th, stats, data.data["x"], data.data["u"],
                                                      config.regularizer)
  theta, _ = minimize(loss, lds.initial_params(), config.gtol, config.maxiter, config.optimizer)
  return theta


def _push(P_buffer, P_count, P):
  """Append a P list to the value-function buffer; when full, drop the oldest (deque semantics)."""
  cap = P_buffer.shape[0]
  rolled = jnp.roll(P_buffer, -1, axis=0).at[cap - 1].set(P)
  appended = P_buffer.at[jnp.minimum(P_count, cap - 1)].set(P)
  full = P_count >= cap
  return jnp.where(full, rolled, appended), jnp.minimum(P_count + 1, cap)


def run_seed(config: LdsConfig, key, progress=None):
  """One seed (docs/algorithm.md Part 3 loop); returns ({"real_cost": [K+1]}, expert real cost)."""
  H = config.horizon
  K_exp, _ = expert(H)
  xe, ue, best_cost = real_rollout(K_exp, H)
  theta0 = lds.initial_params()
  K0, P0 = controller(theta0, H)
  cost0 = real_rollout(K0, H)[2]
  cap_P = min(config.value_fn_buffer_size, config.num_iterations + 1)
  P_buffer = jnp.zeros((cap_P,) + P0.shape, P0.dtype).at[0].set(P0)
  n = lds.STATE_DIM
  example = {"x": jnp.zeros(n), "u": jnp.zeros(lds.ACTION_DIM), "x_next": jnp.zeros(n),
             "t": jnp.zeros((), jnp.int32)}
  data0 = buf_lib.empty(config.num_iterations * config.samples_per_iteration, example)

  def iteration(carry, inp):
    K, data, P_buffer, P_count = carry
    it, k = inp
    xl, ul, _ = real_rollout(K, H)
    data = buf_lib.append(data, sample_transitions(config, (xl, ul), (xe, ue), k))
    theta = fit(config, data, P_buffer, P_count)
    K, P = controller(theta, H)
    P_buffer, P_count = _push(P_buffer, P_count, P)
    if progress is not None:
      jax.debug.callback(progress, it)
    return (K, data, P_buffer, P_count), real_rollout(K, H)[2]

  keys = jax.random.split(key, config.num_iterations)
  init = (K0, data0, P_buffer, jnp.ones((), jnp.int32))
  _, costs = jax.lax.scan(iteration, init, (jnp.arange(config.num_iterations), keys))
  return {"real_cost": jnp.concatenate([cost0[None], costs])}, best_cost


def run(config: LdsConfig, keys, progress=None):
  """All seeds as one jitted `vmap`; returns (series [S, K+1], expert cost [S])."""
  return jax.jit(jax.vmap(partial(run_seed, config, progress=progress)))(keys)
