"""A plan's landing prediction with the Coulomb friction thrown, not expanded.

At a robust optimum the search drives the first-order Coulomb sensitivity to a residual
of the joints' (the combined objective cancels them), and the friction moves a slow
joint's reversal far from linearly: the expansion in mu_c then misses by factors (a UR5
under a quarter of its gains at 0.7 m: 0.09 mm predicted, 1.38 mm simulated). Here the
part in mu_c alone, D(mu) = x_l(mu) - x_l(0) with mu on every joint, is the plant's own
landing at the Gauss-Legendre nodes of [a, b] (one batch of throws of the model's arm),
its mean and variance under mu uniform there exact to the quadrature; the initial angles'
part and their cross terms with mu are the second-order expansion's
(`LandingExpansion.with_friction`). The paper's eq. 59 and the second-order figures
stay beside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.search.planner import ThrowPlan
from throw_sim.plant import TorqueProgram, simulate_throws

FRICTION_NODES = 6  # Gauss-Legendre nodes over [a, b]: D(mu) to 0.1% of its spread
PREDICTION_SUBSTEPS = 4  # the plant's steps per sample: its sign law converged far below


@dataclass(frozen=True)
class LandingPrediction:
    """The landings' mean shift from the plan's and their std [m]."""

    shift: float
    std: float

    @property
    def rms_error(self) -> float:
        return float(np.hypot(self.shift, self.std))


def landing_prediction(arm: ArmModel, plan: ThrowPlan, initial_angle_std: float,
                       coulomb_friction: float | tuple[float, float],
                       torque_limits: np.ndarray | None = None) -> LandingPrediction:
    """theta(0) ~ N(0, sigma^2 I) per joint and mu_c fixed or uniform in [a, b] on every
    joint, independent; arm is the plan's (its servo included)."""
    low, high = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (2,))
    if low == high:
        frictions, weights = np.array([low]), np.ones(1)
    else:
        nodes, weights = np.polynomial.legendre.leggauss(FRICTION_NODES)
        frictions, weights = low + 0.5 * (high - low) * (nodes + 1.0), 0.5 * weights
    landings = simulate_throws(arm, TorqueProgram.of_plan(plan), np.zeros((len(frictions) + 1, 3)),
                               np.concatenate([[0.0], frictions]), PREDICTION_SUBSTEPS,
                               landing_height=plan.flight.landing_height,
                               torque_limits=torque_limits).landing_x
    response = landings[1:] - landings[0]  # D(mu)
    friction_mean = float(weights @ response)
    friction_variance = float(weights @ (response - friction_mean) ** 2)
    shift, variance = plan.expansion.with_friction(initial_angle_std, (low, high),
                                                   friction_mean, friction_variance)
    return LandingPrediction(shift, float(np.sqrt(variance)))
