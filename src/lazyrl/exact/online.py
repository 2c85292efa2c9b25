"""No-regret learners over a finite model class (paper Alg. 2 / Alg. 4; docs/algorithm.md §4.2).

* Hedge (exponential weights, = FTRL with an entropic regulariser on the simplex):
  w_j ← w_j·exp(−ε·ℓ_j), played distribution w/Σw. Weights are kept as log-weights, which is the
  same update without underflow over long runs.
* FTL: play argmin_j of the cumulative loss.
* FTRL: argmin_j of cumulative loss + a regulariser (a generic helper for finite classes).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

HEDGE_EPS = 0.9  # the WideTree experiment's learning rate


@struct.dataclass
class HedgeState:
  log_weights: jax.Array  # [n]


def hedge_init(n: int, dtype=None) -> HedgeState:
  """Uniform weights 1/n."""
  dtype = dtype or jnp.zeros(()).dtype
  return HedgeState(jnp.full((n,), -jnp.log(n), dtype))


def hedge_update(state: HedgeState, losses, eps: float = HEDGE_EPS) -> HedgeState:
  """w_j ← w_j·exp(−ε·ℓ_j) (in log space)."""
  return HedgeState(state.log_weights - eps * losses)


def hedge_probs(state: HedgeState):
  """The normalised weights w/Σw."""
  return jax.nn.softmax(state.log_weights)


def hedge_sample(state: HedgeState, key):
  """Draw a model index from w/Σw."""
  return jax.random.categorical(key, state.log_weights)


def ftl_choice(cumulative_losses):
  """Follow-The-Leader: argmin_j Σ_t ℓ_t(j) (first index on ties)."""
  return jnp.argmin(cumulative_losses)


def ftrl_choice(cumulative_losses, regularizer):
  """Follow-The-Regularised-Leader on a finite class: argmin_j Σ_t ℓ_t(j) + R(j)."""
  return jnp.argmin(cumulative_losses + regularizer)
