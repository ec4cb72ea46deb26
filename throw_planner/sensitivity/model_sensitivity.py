"""Landing sensitivity to the arm's model parameters (the paper's eqs 50-54, extended).

The paper treats one model error besides the initial angles: Coulomb friction, a
torque mu_c delta_i along the motion (eqs 50-52) that the discretized dynamics carry
to the release (eqs 53, 54). Every parameter p of the plant enters the same way. The
arm runs the nominal torques tau_i; with p off by dp its forward dynamics
theta_ddot = M^-1 (tau_applied(p) - h(q, p)) move as if a torque

    pattern_i dp,   pattern_i = d tau_applied / dp - d ID / dp  at (q_i, theta_ddot_i)

were added, with ID the inverse dynamics (eq. 17). So d x_l / dp is the Coulomb sweep
of `sensitivity.evaluate_motion` with delta_i replaced by pattern_i
(`sensitivity.pattern_sensitivities`):

    torque gain k_j (tau_applied = (1 + k) tau):  tau_j,i e_j
    torque offset o_j:                            e_j
    viscous friction b_j:                         -theta_dot_j,i e_j
    link mass m_j, payload mass, link length l_j: -d ID / dp (ID is linear in P and
                                                  w, which central differences
                                                  give exactly)

Compiled, one adjoint sweep gives g_i = d x_l / d tau_i (`sensitivity_kernel.
torque_sensitivity`) and d x_l / d p = sum_i g_i . pattern_i. Every pattern above is
linear in a few per-sample quantities, so these sums reduce to per-candidate moments
(`sensitivity_kernel.source_moments`) that each source then weighs: no pattern array.

A link length also moves the end-effector at the release for the same joint state
(eq. 34): d x_e / d l_j = (cos a_j, sin a_j), d x_e_dot / d l_j = a_dot_j (-sin a_j,
cos a_j), which the landing gradient (eqs 41-46) turns into d x_l / d l_j.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel, cumulative
from throw_planner.model.perturbation import (
    SOURCES,
    check_sources,
    dynamic_parameter_derivatives,
    kind_and_joint,
    torque_patterns_along,
)
from throw_planner.motion.ballistics import landing_gradient
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.linearization import (
    ReleaseEvaluation,
    pattern_sensitivities,
    release_gradient,
)


def parameter_sensitivities(arm: ArmModel, evaluation: ReleaseEvaluation,
                            landing_height: float = 0.0, compiled: bool = True,
                            sources: tuple[str, ...] = SOURCES) -> dict[str, np.ndarray]:
    """d x_l / d p (K,) of each candidate for the sources (of SOURCES), NaN if infeasible;
    the compiled path (moments of d x_l / d tau_i) equals the numpy one (a sweep of each
    source's torque pattern) to 1e-10."""
    if compiled:
        out = _sensitivities_from_moments(arm, evaluation, sources, landing_height)
    else:
        out = pattern_sensitivities(arm, evaluation.motion,
                                    torque_patterns(arm, evaluation, sources), landing_height,
                                    compiled=False)
    if any(source.startswith("link_length") for source in sources):
        release = (sensitivity_kernel.release_length_terms(arm, evaluation.motion,
                                                           landing_height) if compiled
                   else _release_length_terms(arm, evaluation, landing_height))
        for j in range(JOINT_COUNT):
            if f"link_length_{j + 1}" in out:
                out[f"link_length_{j + 1}"] = out[f"link_length_{j + 1}"] + release[j]
    return out


def _sensitivities_from_moments(arm: ArmModel, evaluation: ReleaseEvaluation,
                                sources: tuple[str, ...],
                                landing_height: float) -> dict[str, np.ndarray]:
    """d x_l / d p = sum_i g_i . pattern_i through the moments of g (see the module)."""
    check_sources(sources)
    if not sources:
        return {}
    motion = evaluation.motion
    _, gradient = release_gradient(arm, motion, landing_height, compiled=True)
    by_torque, by_unit, by_rate, by_force, by_gravity = sensitivity_kernel.source_moments(
        motion, sensitivity_kernel.torque_sensitivity(arm, motion, gradient))
    linear, dynamic = _split_sources(sources)
    out = {}
    if dynamic:  # -d ID / dp: sum_a G_a (sum_k (dP_ak T_ak + dQ_ak T'_ak)
        #            + g (dw_a cos a_a - du_a sin a_a)), all at once
        d_coupling, d_coupling_sine, d_moment, d_moment_sine = dynamic_parameter_derivatives(
            arm, dynamic)
        (force, force_sine), (weight, weight_sine) = by_force, by_gravity
        values = -(np.einsum("kab,sab->ks", force, d_coupling)
                   + np.einsum("kab,sab->ks", force_sine, d_coupling_sine)
                   + arm.gravity * (weight @ d_moment.T - weight_sine @ d_moment_sine.T))
        out = {source: values[:, s] for s, source in enumerate(dynamic)}
    moments = {"torque_gain": by_torque, "torque_offset": by_unit, "viscous_friction": -by_rate}
    for source, kind, j in linear:
        out[source] = moments[kind][:, j]
    return {source: out[source] for source in sources}


@lru_cache(maxsize=64)  # every evaluation of a combined search asks for the same sources
def _split_sources(sources: tuple[str, ...]) -> tuple[tuple, tuple[str, ...]]:
    """(source, kind, joint) of the sources whose pattern is tau_j, 1 or -theta_dot_j on
    their joint (gains, offsets, viscous friction), and the names of the others (masses,
    lengths: -d ID / dp)."""
    kinds = [(source, *kind_and_joint(source)) for source in sources]
    linear = tuple(row for row in kinds
                   if row[1] in ("torque_gain", "torque_offset", "viscous_friction"))
    return linear, tuple(row[0] for row in kinds if row not in linear)


def torque_patterns(arm: ArmModel, evaluation: ReleaseEvaluation,
                    sources: tuple[str, ...] = SOURCES) -> dict[str, np.ndarray]:
    """pattern_i of each source along each motion, (3, K, Nmax)."""
    motion = evaluation.motion
    return torque_patterns_along(arm, motion.theta, motion.theta_dot, motion.theta_ddot,
                                 motion.torque, sources)


def _release_length_terms(arm: ArmModel, evaluation: ReleaseEvaluation,
                          landing_height: float) -> np.ndarray:
    """d x_l / d l_j through the end-effector's release state at fixed joints, (3, K)."""
    motion = evaluation.motion
    theta, theta_dot = motion.theta[:, :, -1], motion.theta_dot[:, :, -1]
    alpha, alpha_dot = cumulative(theta), cumulative(theta_dot)
    position = arm.tip_position(theta)
    velocity = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_dot)
    d_position, d_velocity = landing_gradient(position, velocity, arm.gravity, landing_height)
    d_tip = np.stack([np.cos(alpha), np.sin(alpha)])  # (2, 3, K)
    d_tip_velocity = alpha_dot * np.stack([-np.sin(alpha), np.cos(alpha)])
    return (np.einsum("iK,ijK->jK", d_position, d_tip)
            + np.einsum("iK,ijK->jK", d_velocity, d_tip_velocity))
