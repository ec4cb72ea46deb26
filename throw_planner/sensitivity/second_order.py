"""Second-order landing prediction: the curvature the linearization leaves out.

The paper predicts the landing spread from the first-order sensitivities (eqs 49, 54,
59). A search that drives them towards zero (a free flight can) leaves the spread to
second-order terms, which the linear prediction does not see. Here the Hessian of
x_l in p = (theta(0), mu_c) comes from the same linearized, trapezoidal model: the
first-order sensitivities are re-evaluated along the motion moved by +-eps times its
first-order response to each p_j (propagated forward with eq. 25), and central
differences of them give the Hessian's columns. The friction pattern stays the
nominal one (eqs 51-52).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from throw_planner.model.arm import ArmModel, matmul3
from throw_planner.motion.trajectory import ThrowMotion
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.coulomb_pattern import coulomb_pattern
from throw_planner.sensitivity.linearization import (
    ReleaseEvaluation,
    discretize,
    evaluate_motion,
    linearize,
)

ANGLE_STEP = 1e-4  # [rad] of the central differences
FRICTION_STEP = 1e-3  # [Nm]


@dataclass(frozen=True)
class LandingExpansion:
    """x_l(p) ~ x_l + g.p + p.H.p / 2 for p = (theta(0) offsets, mu_c)."""

    gradient: np.ndarray  # (4,): d x_l / d theta(0) (eq. 49), d x_l / d mu_c (eq. 54)
    hessian: np.ndarray  # (4, 4)

    def moments(self, initial_angle_std: float,
                coulomb_friction: float | tuple[float, float]) -> tuple[float, float]:
        """Mean shift and variance of x_l for theta(0) ~ N(0, sigma^2 I) and mu_c fixed or
        uniform in [a, b], independent (exact for the quadratic expansion)."""
        h, curvature = self.gradient[3], self.hessian[3, 3]
        low, high = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (2,))
        mu1, mu2, mu3, mu4 = (uniform_moment(low, high, k) for k in (1, 2, 3, 4))
        # D = h mu + c mu^2 / 2, the part in mu_c alone
        friction_mean = h * mu1 + 0.5 * curvature * mu2
        friction_square = h * h * mu2 + h * curvature * mu3 + 0.25 * curvature**2 * mu4
        return self.with_friction(initial_angle_std, coulomb_friction, friction_mean,
                                  friction_square - friction_mean**2)

    def with_friction(self, initial_angle_std: float,
                      coulomb_friction: float | tuple[float, float], friction_mean: float,
                      friction_variance: float) -> tuple[float, float]:
        """`moments` with the part in mu_c alone, D(mu_c), of the given mean and variance
        (the expansion's own, or a better one's): the initial angles' terms and their
        cross terms with mu_c added (D is independent of them, and the cross terms'
        covariance with it vanishes: E[theta(0)] = 0)."""
        g, angle_hessian, cross = self.gradient[:3], self.hessian[:3, :3], self.hessian[:3, 3]
        low, high = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (2,))
        mu1, mu2 = uniform_moment(low, high, 1), uniform_moment(low, high, 2)
        s2 = initial_angle_std**2
        mean = 0.5 * s2 * np.trace(angle_hessian) + friction_mean
        variance = (s2 * g @ g + 0.5 * s2 * s2 * np.sum(angle_hessian * angle_hessian)
                    + s2 * mu2 * cross @ cross + 2.0 * s2 * mu1 * g @ cross
                    + friction_variance)
        return float(mean), float(max(variance, 0.0))

    def mean_square_error(self, initial_angle_std: float,
                          coulomb_friction: float | tuple[float, float]) -> float:
        """E[(x_l(p) - x_l)^2]: the variance plus the squared mean shift (a miss of the
        target). At first order with mu_c fixed: sigma^2 I_init^2 + mu_c^2 (d x_l/d mu_c)^2."""
        mean, variance = self.moments(initial_angle_std, coulomb_friction)
        return variance + mean * mean


def uniform_moment(low: float, high: float, k: int) -> float:
    """E[mu^k] for mu uniform in [low, high] (mu = low when they are equal)."""
    if high == low:
        return float(low**k)
    return float((high ** (k + 1) - low ** (k + 1)) / ((k + 1) * (high - low)))


def landing_expansion(arm: ArmModel, evaluation: ReleaseEvaluation,
                      landing_height: float = 0.0) -> LandingExpansion:
    """The gradient and Hessian of x_l in (theta(0), mu_c) for one candidate (K = 1)."""
    return landing_expansions(arm, evaluation, landing_height)[0]


def landing_expansions(arm: ArmModel, evaluation: ReleaseEvaluation,
                       landing_height: float = 0.0, compiled: bool = True,
                       directions: tuple[bool, bool] = (True, True)) -> list[LandingExpansion]:
    """landing_expansion of every candidate, in one batch; compiled, in one kernel
    (`sensitivity_kernel.second_order`) equal to this numpy path to 1e-10.

    `directions` (theta(0), mu_c) says which parameters' Hessian rows to form (two of
    the 8 moved copies each); the Hessian is then 0 in the rows and columns of the
    others. For an objective whose std of theta(0) or whose mu_c range is 0,
    `LandingExpansion.moments` gives the same numbers with the parameter left out.
    """
    motion = evaluation.motion
    count = len(motion.release_x)
    steps = np.array([ANGLE_STEP] * 3 + [FRICTION_STEP])
    formed = np.array([directions[0]] * 3 + [directions[1]])
    first_order = np.column_stack([evaluation.initial_angle_sensitivity,
                                   evaluation.coulomb_sensitivity])
    if compiled:
        hessians = sensitivity_kernel.second_order(arm, motion, steps, landing_height, formed)
        return _expansions(first_order, hessians, formed)
    responses, accelerations = first_order_responses(arm, motion, compiled=False)
    # (theta, theta_dot, theta_ddot) moved by +eps_j, then -eps_j, times the response to
    # p_j: 8 copies along the batch axis, copy m = 4 * sign + j of candidate k at m K + k
    scaled = steps[None, :, None, None] * np.concatenate([responses, accelerations], axis=2)
    moved = np.concatenate([scaled, -scaled], axis=1).transpose(2, 1, 0, 3)  # (9, 8, K, N)
    nominal = np.concatenate([motion.theta, motion.theta_dot, motion.theta_ddot])
    states = (nominal[:, None] + moved).reshape(9, 8 * count, motion.slot_count)
    batch = _repeat(motion, 8, theta=states[:3], theta_dot=states[3:6],
                    theta_ddot=states[6:])
    pattern = coulomb_pattern(motion.theta_dot)  # the nominal one (eqs 51-52)
    moved_evaluation = evaluate_motion(arm, batch, landing_height,
                                       np.concatenate([pattern] * 8, axis=1), compiled=False)
    gradients = np.column_stack([moved_evaluation.initial_angle_sensitivity,
                                 moved_evaluation.coulomb_sensitivity]).reshape(8, count, 4)
    hessians = (gradients[:4] - gradients[4:]) / (2.0 * steps[:, None, None])  # (4, K, 4)
    return _expansions(first_order, np.moveaxis(hessians, 1, 0), formed)


def _expansions(first_order: np.ndarray, hessians: np.ndarray,
                formed: np.ndarray) -> list[LandingExpansion]:
    """Expansions of first-order gradients (K, 4) and the Hessians' rows (K, 4, 4) by
    central differences, symmetrized, 0 in the rows and columns not formed."""
    symmetric = 0.5 * (hessians + np.swapaxes(hessians, 1, 2))
    symmetric[:, ~formed] = 0.0
    symmetric[:, :, ~formed] = 0.0
    return [LandingExpansion(gradient, hessian)
            for gradient, hessian in zip(first_order, symmetric, strict=True)]


def first_order_responses(arm: ArmModel, motion: ThrowMotion,
                          compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """d q_i / d p_j along each motion (eq. 25 run forward), (K, 4, 6, Nmax), and
    d theta_ddot_i / d p_j = F1 d theta_i + F2 d theta_dot_i (+ M^-1 delta_i for mu_c,
    eq. 21), (K, 4, 3, Nmax); slots before a candidate's first sample hold its start.

    p_0..2 are the initial angles (q_0 = e_j), p_3 is mu_c, entering as the torque
    mu_c delta_i (eqs 50-52). The compiled sweep and this numpy one agree to 1e-10.
    """
    delta = coulomb_pattern(motion.theta_dot)
    if compiled:
        return sensitivity_kernel.forward_sweep(arm, motion, delta)
    model = discretize(arm, motion)
    pattern = np.moveaxis(delta, 0, -1)  # (K, Nmax, 3)
    friction_input = (np.einsum("kiab,kib->kia", model.input_now, pattern[:, :-1])
                      + np.einsum("kiab,kib->kia", model.input_next, pattern[:, 1:]))
    count, slots = len(motion.release_x), motion.slot_count
    responses = np.zeros((count, 4, slots, 6))
    responses[:, :3, 0, :3] = np.eye(3)
    for i in range(slots - 1):
        responses[:, :, i + 1] = np.einsum("kab,kjb->kja", model.state[:, i], responses[:, :, i])
        responses[:, 3, i + 1] += friction_input[:, i]
    responses = np.moveaxis(responses, 2, 3)
    f1, f2, mass_inverse = linearize(arm, motion)
    accelerations = np.stack(
        [matmul3(f1, np.moveaxis(responses[:, j, :3], 0, 1))
         + matmul3(f2, np.moveaxis(responses[:, j, 3:], 0, 1))
         + (matmul3(mass_inverse, delta) if j == 3 else 0.0) for j in range(4)])
    return responses, np.moveaxis(accelerations, 2, 0)


def _repeat(motion: ThrowMotion, times: int, **joints: np.ndarray) -> ThrowMotion:
    """The candidates of a motion repeated `times` times along the batch axis; joint
    arrays given (theta=..., of the repeated shape) are taken instead of repeated."""
    def tile(values: np.ndarray, axis: int) -> np.ndarray:
        return np.concatenate([values] * times, axis=axis)

    release = motion.release
    repeated = {name: joints[name] if name in joints else tile(getattr(motion, name), 1)
                for name in ("theta", "theta_dot", "theta_ddot", "torque")}
    return replace(
        motion, release_x=tile(motion.release_x, 0),
        release=replace(release, position=tile(release.position, 1),
                        velocity=tile(release.velocity, 1), time=tile(release.time, 0),
                        orientation=tile(release.orientation, 0)),
        sample_count=tile(motion.sample_count, 0), time_step=tile(motion.time_step, 0),
        time=tile(motion.time, 0), peak_torque=tile(motion.peak_torque, 0),
        feasible=tile(motion.feasible, 0),
        reason=motion.reason * times, elbow_clearance=tile(motion.elbow_clearance, 0),
        limit_margins=tile(motion.limit_margins, 0), **repeated)
