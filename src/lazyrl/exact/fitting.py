"""Quasi-Newton model fitting with exact gradients (docs/algorithm.md §2.7, Part 3).

The original fits with scipy's BFGS (forward-difference gradients, |∇|_∞ < gtol). Here gradients are
exact (`jax.grad`) and the optimiser is one of
* "lbfgs" (default): optax L-BFGS (memory 20 ≥ the parameter count of the helicopter) with a
  strong-Wolfe zoom line search inside a `lax.while_loop`, stopped by the same |∇|_∞ < gtol test;
* "bfgs": `jax.scipy.optimize.minimize(method="BFGS")`. On the helicopter fit its line search
  often fails, frequently after a single iteration (measured on 150 fits of the first three
  iterations: 100 ended on a failed line search, some at losses ~1000× above scipy BFGS's, while
  L-BFGS matched scipy on all of them), so it is not the default.
Restarts are a `vmap` over initial points; the lowest final loss wins (FTL on the aggregated data:
every fit restarts from the nominal model, never from the previous fit).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import optax
from jax.scipy.optimize import minimize as jax_minimize

METHODS = ("lbfgs", "bfgs")


def lbfgs(loss: Callable, x0, gtol: float, maxiter: int | None = None, memory_size: int = 20,
          max_linesearch_steps: int = 30):
  """optax L-BFGS + zoom line search until |∇loss|_∞ < gtol or ``maxiter`` (default 200·dim)
  iterations. Returns (x, loss(x))."""
  maxiter = 200 * x0.size if maxiter is None else maxiter
  opt = optax.lbfgs(memory_size=memory_size,
                    linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps))
  value_and_grad = optax.value_and_grad_from_state(loss)

  def cond(carry):
    _, _, it, gnorm = carry
    return (it < maxiter) & (gnorm >= gtol)

  def body(carry):
    x, state, it, _ = carry
    value, grad = value_and_grad(x, state=state)
    updates, state = opt.update(grad, state, x, value=value, grad=grad, value_fn=loss)
    x = optax.apply_updates(x, updates)
    g_new = optax.tree_utils.tree_get(state, "grad")
    return x, state, it + 1, jnp.max(jnp.abs(g_new))

  g0 = jax.grad(loss)(x0)
  carry = (x0, opt.init(x0), jnp.zeros((), jnp.int32), jnp.max(jnp.abs(g0)))
  x = jax.lax.while_loop(cond, body, carry)[0]
  x = jnp.where(jnp.all(jnp.isfinite(x)), x, x0)
  return x, loss(x)


def bfgs(loss: Callable, x0, gtol: float, maxiter: int | None = None):
  """`jax.scipy.optimize.minimize(method="BFGS")` with ∞-norm tolerance ``gtol``; returns (x, loss(x))."""
  options = {"gtol": gtol}
  if maxiter is not None:
    options["maxiter"] = maxiter
  res = jax_minimize(loss, x0, method="BFGS", options=options)
  x = jnp.where(jnp.all(jnp.isfinite(res.x)), res.x, x0)
  return x, loss(x)


def minimize(loss: Callable, x0, gtol: float, maxiter: int | None = None, method: str = "lbfgs"):
  """Dispatch to :func:`lbfgs` or :func:`bfgs`; returns (x, loss(x))."""
  if method == "lbfgs":
    return lbfgs(loss, x0, gtol, maxiter)
  if method == "bfgs":
    return bfgs(loss, x0, gtol, maxiter)
  raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def minimize_with_restarts(loss: Callable, x0, key, num_restarts: int, scale: float, gtol: float,
                           maxiter: int | None = None, method: str = "lbfgs"):
  """Minimise from x0 and from ``num_restarts`` points x0 + scale·N(0, I); keep the lowest final
  loss (`fit_model`, docs/algorithm.md §2.7). Returns (x, loss(x))."""
  noise = scale * jax.random.normal(key, (num_restarts,) + x0.shape, x0.dtype)
  starts = jnp.concatenate([x0[None], x0[None] + noise], axis=0)
  xs, fs = jax.vmap(lambda s: minimize(loss, s, gtol, maxiter, method))(starts)
  fs = jnp.where(jnp.isfinite(fs), fs, jnp.inf)
  best = jnp.argmin(fs)
  return xs[best], fs[best]
