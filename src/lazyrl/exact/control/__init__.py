"""Finite-horizon LQR and iLQR (docs/algorithm.md §2.4–2.6, Part 3)."""

from lazyrl.exact.control.ilqr import (
    FeedForwardController,
    IlqrConfig,
    IlqrResult,
    QuadraticCost,
    hover_controller,
    identity_cost,
    ilqr,
    linearize,
    rollout,
    solve_controller,
)
from lazyrl.exact.control.lqr import lqr_backward_tv, riccati_ltv

__all__ = [
    "FeedForwardController", "IlqrConfig", "IlqrResult", "QuadraticCost", "hover_controller",
    "identity_cost", "ilqr", "linearize", "rollout", "solve_controller", "lqr_backward_tv",
    "riccati_ltv",
]
