"""The arm's model errors and the torques they act as (the uncertainty budget's sources).

With a parameter p of the plant off by dp, the arm runs the commanded torques tau as
if a torque pattern dp were added to the nominal model's, with

    pattern = d tau_applied / dp - d ID / dp  at (theta, theta_dot, theta_ddot),

ID the inverse dynamics (eq. 17) and tau_applied = (1 + k) tau + o:

    torque gain k_j:            tau_j e_j
    torque offset o_j:          e_j
    viscous friction b_j:       -theta_dot_j e_j
    link mass m_j, payload:     -d ID / dp (ID is linear in them: exact)
    link length l_j:            -d ID / dp (ID is quadratic in it: to first order)

The landing sensitivities carry these patterns to the release
(`sensitivity.model_sensitivity`); the identification fits them to recorded throws
(`model.identification`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel, dynamic_parameters

PER_JOINT_SOURCES = ("link_mass", "link_length", "viscous_friction", "torque_gain",
                     "torque_offset")
SOURCES = (*(f"{kind}_{j + 1}" for kind in PER_JOINT_SOURCES for j in range(JOINT_COUNT)),
           "payload_mass")
"""Model parameters beyond the paper's two, by the names of the uncertainty budget."""

PARAMETER_STEP = 1e-3  # [kg or m] central differences of P and w in a mass or a length


def kind_and_joint(source: str) -> tuple[str, int | None]:
    """("link_mass", 0) for link_mass_1; ("payload_mass", None) for the payload."""
    kind, _, joint = source.rpartition("_")
    return (kind, int(joint) - 1) if joint.isdigit() else (source, None)


def check_sources(sources: tuple[str, ...]) -> None:
    unknown = set(sources) - set(SOURCES)
    if unknown:
        raise ValueError(f"unknown model sources {sorted(unknown)}; known: {', '.join(SOURCES)}")


def torque_patterns_along(arm: ArmModel, theta: np.ndarray, theta_dot: np.ndarray,
                          theta_ddot: np.ndarray, torque: np.ndarray,
                          sources: tuple[str, ...] = SOURCES) -> dict[str, np.ndarray]:
    """The pattern of each source at joint states (3, *batch) under commanded torques
    (3, *batch), each (3, *batch)."""
    check_sources(sources)
    unit = np.eye(JOINT_COUNT).reshape((JOINT_COUNT, JOINT_COUNT) + (1,) * (torque.ndim - 1))
    patterns, dynamic = {}, []
    for source in sources:
        kind, j = kind_and_joint(source)
        if kind == "torque_gain":
            patterns[source] = unit[j] * torque[j]
        elif kind == "torque_offset":
            patterns[source] = unit[j] + np.zeros(torque.shape)
        elif kind == "viscous_friction":
            patterns[source] = -unit[j] * theta_dot[j]
        else:  # a link mass or length, the payload: -d ID / dp
            dynamic.append(source)
    if dynamic:  # all from one configuration of the motions
        derivatives = arm.inverse_dynamics_parameter_derivatives(
            theta, theta_dot, theta_ddot, dynamic_parameter_derivatives(arm, tuple(dynamic)))
        patterns.update(zip(dynamic, -derivatives, strict=True))
    return {source: np.ascontiguousarray(patterns[source]) for source in sources}


@lru_cache(maxsize=64)  # per arm and sources: every evaluation of a search asks
def dynamic_parameter_derivatives(arm: ArmModel,
                                  sources: tuple[str, ...]) -> tuple[np.ndarray, ...]:
    """`dynamic_parameter_derivative` of each source, stacked: dP, dQ (S, 3, 3) and dw,
    du (S, 3)."""
    stacked = tuple(np.array(values) for values in zip(
        *(dynamic_parameter_derivative(arm, source) for source in sources), strict=True))
    for values in stacked:  # shared by the cache
        values.flags.writeable = False
    return stacked


@lru_cache(maxsize=64)  # per arm and source; a plan's budget asks for seven
def dynamic_parameter_derivative(arm: ArmModel, source: str) -> tuple[np.ndarray, ...]:
    """dP/dp, dQ/dp (3, 3) and dw/dp, du/dp (3,) of a mass or length source, by central
    differences: exact for P, Q, w and u, which are at most quadratic in them. A mass
    keeps its link's centre of mass and radius of gyration."""
    kind, joint = kind_and_joint(source)

    def shifted(delta: float) -> tuple[np.ndarray, ...]:
        lengths, masses = list(arm.link_lengths), list(arm.link_masses)
        payload = arm.payload_mass + delta if kind == "payload_mass" else arm.payload_mass
        if joint is not None:
            (masses if kind == "link_mass" else lengths)[joint] += delta
        return dynamic_parameters(lengths, masses, payload, arm.mass_model, arm.link_com,
                                  arm.link_gyration)

    derivatives = tuple((up - down) / (2 * PARAMETER_STEP) for up, down in zip(
        shifted(PARAMETER_STEP), shifted(-PARAMETER_STEP), strict=True))
    for values in derivatives:  # shared by the cache
        values.flags.writeable = False
    return derivatives
