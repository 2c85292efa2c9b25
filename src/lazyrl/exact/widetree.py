"""WideTree experiment: Hedge over {M^bad, M^good}, SysID vs LAMPS-MM losses (docs/algorithm.md §4.2).

`run_seed(config, key)` is one seed's `run()`: a `lax.scan` over iterations of (one learner and one
expert episode in the real world → 6 transitions aggregated → each model's loss on the whole data
set, one fresh model sample per transition → Hedge update with ε = 0.9 → next model sampled from
the weights, its policy played). `run` vmaps it over seeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp

from lazyrl.exact import online
from lazyrl.exact import buffer as buf_lib
from lazyrl.exact.envs import widetree as wt

ALGOS = ("sysid", "lamps-mm")
METRICS = ("p_good", "p_bad", "real_cost")


@dataclass(frozen=True)
class WideTreeConfig:
  """Constants of docs/algorithm.md §4.2 (`widetree_sys_id.py` defaults)."""

  algo: str = "lamps-mm"  # "lamps-mm" (value moment loss) or "sysid" (classification loss)
  num_iterations: int = 100
  n_leaves: int = wt.N_LEAVES
  n_models: int = 2
  eps: float = online.HEDGE_EPS

  def __post_init__(self):
    if self.algo not in ALGOS:
      raise ValueError(f"algo must be one of {ALGOS}, got {self.algo!r}")
    if self.n_models < 2:
      raise ValueError(f"n_models must be >= 2 (one bad, at least one good), got {self.n_models}")
    if self.n_leaves % wt.NUM_BUCKETS:
      raise ValueError(f"n_leaves must be a multiple of {wt.NUM_BUCKETS}, got {self.n_leaves}")


def expected_real_cost(policy):
  """Exact real-world expected cost of a policy: P(reach state 2) = 0.3 if it goes right at the root."""
  return jnp.where(policy[wt.ROOT] == 1, 1 - wt.SUCCESS_PROB, wt.SUCCESS_PROB).astype(jnp.zeros(()).dtype)


def model_losses(config: WideTreeConfig, models: wt.Tree, data: buf_lib.Buffer, key):
  """Each model's loss on the whole aggregated data set (fresh samples per model), [n_models]."""
  d, mask = data.data, data.mask()
  value = wt.values(config.n_leaves)

  def one(tree, k):
    if config.algo == "sysid":
      return wt.classification_loss(tree, d["s"], d["a"], d["s_next"], mask, k)
    return wt.value_moment_loss(tree, d["s"], d["a"], d["s_next"], mask, value, k)

  return jax.vmap(one)(models, jax.random.split(key, config.n_models))


def _metrics(probs, policy):
  return {"p_good": jnp.sum(probs[1:]), "p_bad": probs[0], "real_cost": expected_real_cost(policy)}


def run_seed(config: WideTreeConfig, key, progress=None):
  """One seed of `run()` (docs/algorithm.md §4.2); returns metric -> [K+1] (index 0 = before any update)."""
  k_models, k_init, k_pol, k_exp, k_loop = jax.random.split(key, 5)
  models = wt.model_class(k_models, config.n_models, config.n_leaves)
  real = wt.real_world(config.n_leaves)
  pick = lambda i: jax.tree.map(lambda x: x[i], models)
  policy = wt.optimal_policy(pick(jax.random.randint(k_init, (), 0, config.n_models)), k_pol, config.n_leaves)
  expert_policy = wt.optimal_policy(real, k_exp, config.n_leaves)
  hedge = online.hedge_init(config.n_models)
  example = {"s": jnp.zeros((), jnp.int32), "a": jnp.zeros((), jnp.int32), "c": jnp.zeros(()),
             "s_next": jnp.zeros((), jnp.int32)}
  data = buf_lib.empty(2 * wt.EPISODE_LENGTH * config.num_iterations, example)

  def iteration(carry, inp):
    policy, hedge, data = carry
    it, k = inp
    k_learn, k_expert, k_loss, k_next, k_newpol = jax.random.split(k, 5)
    learner = wt.episode(real, policy, k_learn)
    expert = wt.episode(real, expert_policy, k_expert)
    batch = {name: jnp.concatenate([l, e]) for name, l, e in zip(("s", "a", "c", "s_next"), learner, expert)}
    data = buf_lib.append(data, batch)
    hedge = online.hedge_update(hedge, model_losses(config, models, data, k_loss), config.eps)
    policy = wt.optimal_policy(pick(online.hedge_sample(hedge, k_next)), k_newpol, config.n_leaves)
    if progress is not None:
      jax.debug.callback(progress, it)
    return (policy, hedge, data), _metrics(online.hedge_probs(hedge), policy)

  keys = jax.random.split(k_loop, config.num_iterations)
  _, series = jax.lax.scan(iteration, (policy, hedge, data), (jnp.arange(config.num_iterations), keys))
  first = _metrics(online.hedge_probs(hedge), policy)
  return {m: jnp.concatenate([first[m][None], series[m]]) for m in METRICS}


def run(config: WideTreeConfig, keys, progress=None):
  """All seeds as one jitted `vmap`; returns metric -> [S, K+1]. The expert's real cost is 0.3."""
  return jax.jit(jax.vmap(partial(run_seed, config, progress=progress)))(keys)
