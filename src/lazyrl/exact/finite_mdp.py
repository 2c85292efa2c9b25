"""Small finite MDPs, exactly: values, occupancies and the paper's performance-difference identities.

Setting (paper §3–4, Appendix A, cost notation): discounted infinite horizon, γ ∈ [0, 1), states
S, actions A, transition kernel M[s, a, s'], cost c[s, a], start distribution ρ, stochastic policy
π[s, a]. V^π_M = (I − γP_π)⁻¹c_π, Q^π_M(s, a) = c(s, a) + γ Σ_{s'} M(s'|s, a)V^π_M(s'),
J(π, M) = ρ·V^π_M, and the normalised occupancy d^π_M(s, a) = (1−γ) Σ_t γ^t Pr(s_t = s, a_t = a).
All functions are plain jnp (no jit needed); use float64 (`jax.enable_x64`) for exact checks.

Identities (equalities; the paper's lemmas are the bounds obtained from them):
* simulation lemma: J(π, M) − J(π, M*) = γ/(1−γ) · E_{d^π_{M*}}[Δ^π_M(s, a)], where
  Δ^π_M(s, a) = E_{s'~M(s,a)}V^π_M(s') − E_{s'~M*(s,a)}V^π_M(s');
* PDAM (Lemma 4.1, exact form): for any π̂, comparator π' and model M̂, with V̂ = V^π̂_M̂, Q̂ = Q^π̂_M̂,
  J(π̂, M*) − J(π', M*) = 1/(1−γ)·E_{d^{π'}_{M*}}[V̂(s) − Q̂(s, a)]
                        + γ/(1−γ)·E_{d^{π'}_{M*}}[Δ(s, a)] − γ/(1−γ)·E_{d^{π̂}_{M*}}[Δ(s, a)],
  Δ = E_{M̂}V̂ − E_{M*}V̂ (the first term is the disadvantage of π̂ on the comparator's (exploration)
  distribution; the other two are value-moment errors under both distributions);
* PDPM (Lemma 3.1) follows by |Δ(s, a)| ≤ span(V̂)·TV(M̂(s, a), M*(s, a)) ≤ ‖V̂‖_∞·‖M̂(s,a) − M*(s,a)‖₁.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _dirichlet1(key, shape):
  """Rows ~ Dirichlet(1, …, 1) over the last axis (normalised i.i.d. Exp(1) draws)."""
  e = jax.random.exponential(key, shape, jnp.zeros(()).dtype)
  return e / jnp.sum(e, axis=-1, keepdims=True)


def random_mdp(key, num_states: int, num_actions: int):
  """(M [S,A,S], c [S,A] ∈ [0,1), ρ [S]) with Dirichlet(1) rows."""
  k1, k2, k3 = jax.random.split(key, 3)
  M = _dirichlet1(k1, (num_states, num_actions, num_states))
  c = jax.random.uniform(k2, (num_states, num_actions), jnp.zeros(()).dtype)
  return M, c, _dirichlet1(k3, (num_states,))


def random_policy(key, num_states: int, num_actions: int):
  """π [S, A] with Dirichlet(1) rows."""
  return _dirichlet1(key, (num_states, num_actions))


def policy_kernel(M, pi):
  """P_π[s, s'] = Σ_a π(a|s) M(s'|s, a)."""
  return jnp.einsum("sa,sat->st", pi, M)


def value(M, c, pi, gamma):
  """V^π_M = (I − γP_π)⁻¹ c_π."""
  S = M.shape[0]
  return jnp.linalg.solve(jnp.eye(S, dtype=M.dtype) - gamma * policy_kernel(M, pi), jnp.sum(pi * c, 1))


def q_value(M, c, V, gamma):
  """Q(s, a) = c(s, a) + γ Σ_{s'} M(s'|s, a)V(s')."""
  return c + gamma * M @ V


def expected_next(M, V):
  """E_{s'~M(s,a)} V(s'), [S, A]."""
  return M @ V


def performance(M, c, rho, pi, gamma):
  """J(π, M) = ρ·V^π_M."""
  return rho @ value(M, c, pi, gamma)


def occupancy(M, rho, pi, gamma):
  """d^π_M(s, a) = (1−γ) Σ_t γ^t Pr(s_t = s)π(a|s): d_S = (1−γ)ρᵀ(I − γP_π)⁻¹."""
  S = M.shape[0]
  d_s = (1 - gamma) * jnp.linalg.solve((jnp.eye(S, dtype=M.dtype) - gamma * policy_kernel(M, pi)).T, rho)
  return d_s[:, None] * pi


def simulation_lemma_rhs(M, M_star, c, rho, pi, gamma):
  """γ/(1−γ)·E_{d^π_{M*}}[E_{M}V^π_M − E_{M*}V^π_M] (equals J(π, M) − J(π, M*))."""
  V = value(M, c, pi, gamma)
  delta = expected_next(M, V) - expected_next(M_star, V)
  return gamma / (1 - gamma) * jnp.sum(occupancy(M_star, rho, pi, gamma) * delta)


def pdam_terms(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma):
  """The three terms of the exact PDAM identity (module docstring); their sum equals
  J(π̂, M*) − J(π', M*). Returns (disadvantage, moment error under d^{π'}, moment error under d^{π̂})."""
  V = value(M_hat, c, pi_hat, gamma)
  Q = q_value(M_hat, c, V, gamma)
  delta = expected_next(M_hat, V) - expected_next(M_star, V)
  d_ref = occupancy(M_star, rho, pi_ref, gamma)
  d_hat = occupancy(M_star, rho, pi_hat, gamma)
  disadvantage = jnp.sum(d_ref * (V[:, None] - Q)) / (1 - gamma)
  return disadvantage, gamma / (1 - gamma) * jnp.sum(d_ref * delta), -gamma / (1 - gamma) * jnp.sum(d_hat * delta)


def pdpm_bound(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma):
  """PDPM (Lemma 3.1) upper bound on J(π̂, M*) − J(π', M*): the disadvantage plus
  γ/(1−γ)·span(V̂)·(E_{d^{π'}}[TV] + E_{d^{π̂}}[TV]), TV(s, a) = ½‖M̂(s,a) − M*(s,a)‖₁."""
  V = value(M_hat, c, pi_hat, gamma)
  disadvantage = pdam_terms(M_hat, M_star, c, rho, pi_hat, pi_ref, gamma)[0]
  tv = 0.5 * jnp.sum(jnp.abs(M_hat - M_star), axis=-1)
  span = jnp.max(V) - jnp.min(V)
  d_ref = occupancy(M_star, rho, pi_ref, gamma)
  d_hat = occupancy(M_star, rho, pi_hat, gamma)
  return disadvantage + gamma / (1 - gamma) * span * (jnp.sum(d_ref * tv) + jnp.sum(d_hat * tv))
