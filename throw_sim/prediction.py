"""A plan's landing prediction with the Coulomb friction and the initial angles thrown.

At a robust optimum the search drives the first-order Coulomb sensitivity to a residual
of the joints' (the combined objective cancels them), and the friction moves a slow
joint's reversal far from linearly: the expansion in mu_c then misses by factors (a UR5
under a quarter of its gains at 0.7 m: 0.09 mm predicted, 1.38 mm simulated), and so
does its cross term of mu_c with theta(0), from the nominal friction pattern (the
paper's arm at 2 m on the floor under 100 Nm: d x_l / d theta_2 0.12 at mu_c = 0, -0.07
at 0.5, the expansion's 0.24). Here the landing is the plant's own (one batch of throws
of the model's arm) at the Gauss-Legendre nodes of mu_c in [a, b], and at each of them
with every joint's theta(0) alone at the 3-point Gauss-Hermite nodes 0 and +-sqrt(3)
sigma: exact for a landing quadratic in each angle, to the Gauss-Legendre rule in mu_c
(a polynomial of degree 11). The products of two joints' angles are the expansion's
(`_joint_pairs_variance`). With the model sources asked for, each one's part is the
plant's landing with that source alone at its Gauss-Hermite nodes: exact for a landing
quadratic in the source, whose curvature the linear budget misses where the optimum
cancelled the slope (the paper's arm under PD at 5 m: a wrist's viscous friction 0.25 mm
by its slope, 3.9 mm by its curvature), thrown at the two Gauss-Legendre nodes of mu_c
and averaged (the friction changes the source's slope). The sources add as independent.
The paper's eq. 59 and the second-order figures stay beside it. `PlantPrediction` hands it
to the planner, whose free flight's last refine minimizes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.search.plan_table import source_digest
from throw_planner.search.planner import ThrowPlan
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES, Uncertainty
from throw_sim.model_trials import perturbed_arm
from throw_sim.plant import TorqueProgram, simulate_throws

FRICTION_NODES = 6  # Gauss-Legendre nodes over [a, b]: D(mu) to 0.1% of its spread
PREDICTION_SUBSTEPS = 4  # the plant's steps per sample: its sign law converged far below
HERMITE_NODE = np.sqrt(3.0)  # the 3-point rule's outer nodes [std], each of weight 1/6
SOURCE_FRICTION_NODES = np.array([-1.0, 1.0]) / np.sqrt(3.0)  # in [-1, 1], equal weights


@dataclass(frozen=True)
class LandingPrediction:
    """The landings' mean shift from the plan's and their std [m]."""

    shift: float
    std: float

    @property
    def rms_error(self) -> float:
        return float(np.hypot(self.shift, self.std))


@cache
def plant_digest() -> str:
    """A hash of the plant's source (throw_sim): a changed prediction changes plans."""
    return source_digest(Path(__file__).parent)


@dataclass(frozen=True)
class PlantPrediction:
    """`landing_prediction` as the planner's `LandingPredictor` (PlannerConfig.prediction);
    its source's digest is in plan tables' keys."""

    digest: str = field(default_factory=plant_digest)

    def rms_error(self, arm: ArmModel, plan: ThrowPlan, objective: str,
                  torque_limits: tuple[float, ...]) -> float:
        """The drives' limits are the plan's with the servo's reserve."""
        uncertainty = plan.uncertainty
        drive_limits = np.asarray(torque_limits, dtype=float) / (1.0 - arm.servo.torque_reserve)
        return landing_prediction(arm, plan, uncertainty.objective_angle_std(objective),
                                  uncertainty.objective_friction(objective),
                                  drive_limits).rms_error


def landing_prediction(arm: ArmModel, plan: ThrowPlan, initial_angle_std: float,
                       coulomb_friction: float | tuple[float, float],
                       torque_limits: np.ndarray | None = None,
                       model_uncertainty: Uncertainty | None = None) -> LandingPrediction:
    """theta(0) ~ N(0, sigma^2 I) per joint and mu_c fixed or uniform in [a, b] on every
    joint, and with model_uncertainty every model source with its std, independent; arm
    is the plan's (its servo included)."""
    low, high = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (2,))
    if low == high:
        frictions, weights = np.array([low]), np.ones(1)
    else:
        nodes, weights = np.polynomial.legendre.leggauss(FRICTION_NODES)
        frictions, weights = low + 0.5 * (high - low) * (nodes + 1.0), 0.5 * weights
    program = TorqueProgram.of_plan(plan)
    # the model sources' nodes are thrown at mu_c's 2-point Gauss-Legendre nodes
    source_frictions = 0.5 * (low + high) + 0.5 * (high - low) * SOURCE_FRICTION_NODES
    step = HERMITE_NODE * initial_angle_std
    angle_nodes = np.concatenate([np.zeros((1, 3)), step * np.eye(3), -step * np.eye(3)])
    offsets = np.concatenate([np.zeros((3, 3)), np.tile(angle_nodes, (len(frictions), 1))])
    landings = simulate_throws(arm, program, offsets,
                               np.concatenate([[0.0], source_frictions,
                                               np.repeat(frictions, len(angle_nodes))]),
                               PREDICTION_SUBSTEPS, landing_height=plan.flight.landing_height,
                               torque_limits=torque_limits).landing_x
    at_nodes = landings[3:].reshape(len(frictions), len(angle_nodes))
    centre = at_nodes[:, :1]
    # per mu_c node and joint
    angle_mean, angle_variance = _hermite_moments(at_nodes[:, 4:] - centre,
                                                  at_nodes[:, 1:4] - centre)
    mean = centre[:, 0] - landings[0] + angle_mean.sum(axis=1)  # E[x_l - x_l(0) | mu_c]
    shift = float(weights @ mean)
    variance = float(weights @ angle_variance.sum(axis=1) + weights @ (mean - shift) ** 2
                     + _joint_pairs_variance(plan, initial_angle_std))
    if model_uncertainty is not None:
        model_shift, model_variance = _model_moments(arm, plan, program, model_uncertainty,
                                                     source_frictions, landings[1:3],
                                                     torque_limits)
        shift, variance = shift + model_shift, variance + model_variance
    return LandingPrediction(shift, float(np.sqrt(variance)))


def _hermite_moments(low: np.ndarray,
                     high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance of a landing offset by the 3-point Gauss-Hermite rule, from its
    values at -sqrt(3) std and +sqrt(3) std (0 at the centre; weights 1/6, 2/3, 1/6)."""
    mean = (low + high) / 6.0
    return mean, (low * low + high * high) / 6.0 - mean * mean


def _joint_pairs_variance(plan: ThrowPlan, initial_angle_std: float) -> float:
    """The variance of the initial angles' products theta_i theta_j (i < j), which the
    per-joint nodes do not see: the expansion's, sigma^4 sum_{i<j} H_ij^2."""
    hessian = plan.expansion.hessian[:3, :3]
    off_diagonal = hessian - np.diag(np.diag(hessian))
    return float(0.5 * initial_angle_std**4 * np.sum(off_diagonal * off_diagonal))


def _model_moments(arm: ArmModel, plan: ThrowPlan, program: TorqueProgram,
                   uncertainty: Uncertainty, frictions: np.ndarray, nominal: np.ndarray,
                   torque_limits: np.ndarray | None) -> tuple[float, float]:
    """The model sources' mean shift and variance, each source's by its Gauss-Hermite
    nodes (`_hermite_moments`) thrown at each mu_c of frictions
    (nominal: the landings there without the source) and averaged over them, summed."""
    shift = variance = 0.0
    for source, std in uncertainty.source_stds().items():
        if source not in MODEL_SOURCES or std == 0.0:
            continue
        offsets = []
        for node in (-HERMITE_NODE * std, HERMITE_NODE * std):
            trial_arm, delay = perturbed_arm(arm, {source: node})
            offsets.append(simulate_throws(
                trial_arm, program, np.zeros((len(frictions), 3)), frictions,
                PREDICTION_SUBSTEPS, landing_height=plan.flight.landing_height,
                release_delay=delay, torque_limits=torque_limits).landing_x - nominal)
        mean, spread = _hermite_moments(*offsets)
        shift += float(np.mean(mean))
        variance += float(np.mean(spread))
    return shift, variance
