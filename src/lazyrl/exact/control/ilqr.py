"""Controllers, linearisation, rollouts and iLQR with line search (docs/algorithm.md §2.4–2.6).

Everything is a pure function of explicit arrays; `dynamics(x, u) -> x'` is a closure over the
model parameters (noise-free planning model). iLQR's outer loop (≤ ``max_iterations`` backward
passes) and its line search (≤ ``line_search_steps`` step sizes α = 1, ½, ¼, …) are
`lax.while_loop`s, with a counter of LQR calls (backward passes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from lazyrl.exact.control.lqr import lqr_backward_tv


@dataclass(frozen=True)
class IlqrConfig:
  """Static iLQR settings (docs/algorithm.md §2.5–2.6).

  linearization: "fd" (central differences with step ``fd_eps``, the original) or "jacfwd".
  standard_form: False = the original controller `(1−α)ū + αk + K(x − (1−α)x̄)` (docs/algorithm.md §2.4);
  True = the textbook `ū + αk + K(x − x̄)` (an extra, not the default).
  """

  max_iterations: int = 100
  line_search_steps: int = 20
  fd_eps: float = 0.01
  linearization: str = "fd"
  standard_form: bool = False

  def __post_init__(self):
    if self.linearization not in ("fd", "jacfwd"):
      raise ValueError(f"linearization must be 'fd' or 'jacfwd', got {self.linearization!r}")


@struct.dataclass
class QuadraticCost:
  """Stage ½|x−x*_t|²_Q + ½|u−u*_t|²_R + offset, terminal ½|x−x*_H|²_Qf + offset.

  The helicopter's cost (docs/algorithm.md §2.3) is Q = R = Qf = I, zero targets and offset 0.5 (the constant 1
  of the augmented state [x; 1]).
  """

  Q: jax.Array
  R: jax.Array
  Qf: jax.Array
  x_target: jax.Array  # [H+1, n]
  u_target: jax.Array  # [H, m]
  offset: jax.Array

  def stage(self, x, u, t):
    dx, du = x - self.x_target[t], u - self.u_target[t]
    return 0.5 * dx @ self.Q @ dx + 0.5 * du @ self.R @ du + self.offset

  def terminal(self, x):
    dx = x - self.x_target[-1]
    return 0.5 * dx @ self.Qf @ dx + self.offset


def identity_cost(n: int, m: int, horizon: int, offset: float = 0.5, dtype=None) -> QuadraticCost:
  """The helicopter hover cost of docs/algorithm.md §2.3 (Q = R = Qf = I, zero targets, offset 0.5)."""
  dtype = dtype or jnp.zeros(()).dtype
  eye_n = jnp.eye(n, dtype=dtype)
  return QuadraticCost(eye_n, jnp.eye(m, dtype=dtype), eye_n, jnp.zeros((horizon + 1, n), dtype),
                       jnp.zeros((horizon, m), dtype), jnp.asarray(offset, dtype))


@struct.dataclass
class FeedForwardController:
  """`LinearControllerWithFeedForwardAndNoOffset(k, K, x̄, ū)` with its line-search α (docs/algorithm.md §2.4)."""

  k: jax.Array  # [H, m]
  K: jax.Array  # [H, m, n]
  x_bar: jax.Array  # [H+1, n]
  u_bar: jax.Array  # [H, m]
  alpha: jax.Array  # scalar

  def act(self, x, t, standard_form: bool = False):
    """u_t = (1−α)ū_t + αk_t + K_t(x − (1−α)x̄_t) (default) or ū_t + αk_t + K_t(x − x̄_t)."""
    a = self.alpha
    if standard_form:
      return self.u_bar[t] + a * self.k[t] + self.K[t] @ (x - self.x_bar[t])
    return (1 - a) * self.u_bar[t] + a * self.k[t] + self.K[t] @ (x - (1 - a) * self.x_bar[t])

  def with_alpha(self, alpha):
    """`LineSearchController(c, α)`."""
    return self.replace(alpha=jnp.asarray(alpha, self.alpha.dtype))


@struct.dataclass
class IlqrResult:
  controller: FeedForwardController
  cost: jax.Array  # noise-free model cost of the returned controller
  num_lqr_calls: jax.Array  # backward passes, including the initial hover one
  iterations: jax.Array  # accepted iLQR steps
  cost_history: jax.Array  # [max_iterations + 1]: cost after each accepted step, NaN-padded


def linearize(dynamics: Callable, x_bar, u_bar, eps: float = 0.01, method: str = "fd"):
  """A_t = ∂f/∂x, B_t = ∂f/∂u at (x̄_t, ū_t), t < H (docs/algorithm.md §2.5), returns (A [H,n,n], B [H,n,m]).

  "fd": central differences `(f(x̄+εe_i) − f(x̄−εe_i)) / 2ε` on each coordinate (the original);
  "jacfwd": exact forward-mode Jacobians.
  """
  xs = x_bar[: u_bar.shape[0]]
  if method == "jacfwd":
    return jax.vmap(jax.jacfwd(dynamics, argnums=(0, 1)))(xs, u_bar)
  n, m = xs.shape[1], u_bar.shape[1]

  def one(x, u):
    z = jnp.concatenate([x, u])
    pert = eps * jnp.eye(n + m, dtype=z.dtype)
    f = jax.vmap(lambda zz: dynamics(zz[:n], zz[n:]))
    jac = (f(z + pert) - f(z - pert)).T / (2 * eps)  # [n, n+m]
    return jac[:, :n], jac[:, n:]

  return jax.vmap(one)(xs, u_bar)


def rollout(dynamics: Callable, controller: FeedForwardController, x0, cost: QuadraticCost,
            standard_form: bool = False):
  """Noise-free rollout in a model from x0 for H steps; returns (xs [H+1,n], us [H,m], total cost)."""
  H = controller.k.shape[0]

  def body(x, t):
    u = controller.act(x, t, standard_form)
    return dynamics(x, u), (x, u, cost.stage(x, u, t))

  x_last, (xs, us, cs) = jax.lax.scan(body, x0, jnp.arange(H))
  xs = jnp.concatenate([xs, x_last[None]], axis=0)
  return xs, us, jnp.sum(cs) + cost.terminal(x_last)


def solve_controller(dynamics: Callable, x_bar, u_bar, cost: QuadraticCost, config: IlqrConfig):
  """`solve_controller`: linearise along (x̄, ū) and run one backward pass (one LQR call, docs/algorithm.md §2.5)."""
  A, B = linearize(dynamics, x_bar, u_bar, config.fd_eps, config.linearization)
  k, K = lqr_backward_tv(A, B, x_bar, u_bar, cost.x_target, cost.u_target, cost.Q, cost.R, cost.Qf)
  return FeedForwardController(k, K, x_bar, u_bar, jnp.ones((), x_bar.dtype))


def hover_controller(dynamics: Callable, x0, cost: QuadraticCost, horizon: int, config: IlqrConfig):
  """LAMPS policy step (`optimal_hover_controller_psdp_2`, docs/algorithm.md §2.6): one backward pass along
  x̄ = x0 (here the hover state), ū = 0. Counts 1 LQR call."""
  n = x0.shape[0]
  m = cost.R.shape[0]
  x_bar = jnp.broadcast_to(x0, (horizon + 1, n))
  u_bar = jnp.zeros((horizon, m), x0.dtype)
  return solve_controller(dynamics, x_bar, u_bar, cost, config)


def ilqr(dynamics: Callable, x0, cost: QuadraticCost, horizon: int, config: IlqrConfig) -> IlqrResult:
  """SysID planner `optimal_hover_controller_ilqr` (docs/algorithm.md §2.6).

  Start from the hover controller (1 call) and its model rollout (x̄, ū, J). Then up to
  ``max_iterations`` times: a backward pass along (x̄, ū) (1 call); line search α = 1, ½, …,
  2^{−(steps−1)}: accept the first α whose model cost is strictly < J; if none, stop (that pass is
  still counted). Cost never increases.
  """
  sf = config.standard_form
  ctrl0 = hover_controller(dynamics, x0, cost, horizon, config)
  xs0, us0, j0 = rollout(dynamics, ctrl0, x0, cost, sf)
  history0 = jnp.full((config.max_iterations + 1,), jnp.nan, j0.dtype).at[0].set(j0)
  init = (ctrl0, xs0, us0, j0, jnp.ones((), jnp.int32), jnp.zeros((), jnp.int32),
          jnp.zeros((), bool), history0)

  def outer_cond(s):
    *_, calls, it, done, _h = s
    return (~done) & (calls - 1 < config.max_iterations)

  def outer_body(s):
    ctrl, xs, us, j, calls, it, done, hist = s
    new = solve_controller(dynamics, xs, us, cost, config)

    def ls_cond(ls):
      i, accepted = ls[0], ls[1]
      return (~accepted) & (i < config.line_search_steps)

    def ls_body(ls):
      i, _, _, _, _, _ = ls
      alpha = jnp.asarray(0.5, xs.dtype) ** i
      cand = new.with_alpha(alpha)
      xs_c, us_c, j_c = rollout(dynamics, cand, x0, cost, sf)
      return i + 1, j_c < j, alpha, xs_c, us_c, j_c

    ls0 = (jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.ones((), xs.dtype), xs, us, j)
    _, accepted, alpha, xs_c, us_c, j_c = jax.lax.while_loop(ls_cond, ls_body, ls0)
    pick = lambda a, b: jnp.where(accepted, a, b)
    ctrl = jax.tree.map(pick, new.with_alpha(alpha), ctrl)
    it_new = it + accepted.astype(jnp.int32)
    hist = jnp.where(accepted, hist.at[it_new].set(j_c), hist)
    return (ctrl, pick(xs_c, xs), pick(us_c, us), pick(j_c, j), calls + 1, it_new, ~accepted, hist)

  ctrl, _, _, j, calls, it, _, hist = jax.lax.while_loop(outer_cond, outer_body, init)
  return IlqrResult(ctrl, j, calls, it, hist)
