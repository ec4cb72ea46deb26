"""Landing sensitivity along the throw (paper Sec. III-B and IV, eqs 20-58).

The dynamics are linearized along the nominal motion (eqs 20-23), discretized with
the trapezoidal rule (eqs 24-29) and chained to the release (eqs 30-33). The landing
sensitivities (eqs 47-54) are then row vectors times the chained maps; `evaluate`
computes them with one backward (adjoint) sweep of eq. 25, which equals
d x_l/d q_N times the products of eqs 31-33 without forming them. `chain` forms the
products literally for one candidate, as a reference and for users who want them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throw_planner.model.arm import ArmModel, effective_inertias, inverse3, matmul3
from throw_planner.model.servo import loop_gains
from throw_planner.motion.ballistics import ThrowTask, landing_gradient, landing_x
from throw_planner.motion.trajectory import ThrowMotion, throw_motion
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.coulomb_pattern import coulomb_pattern


@dataclass(frozen=True)
class DiscreteModel:
    """q_{i+1} = A_i q_i + B1_i tau_i + B2_i tau_{i+1} + C_i (eq. 25) for every slot.

    Arrays are (K, Nmax-1, ...): transition i -> i+1 of each candidate; transitions
    before a candidate's first sample are the identity with zero input.
    """

    state: np.ndarray  # A_i (K, Nmax-1, 6, 6), eq. 26
    input_now: np.ndarray  # B1_i (K, Nmax-1, 6, 3), eq. 27
    input_next: np.ndarray  # B2_i (K, Nmax-1, 6, 3), eq. 28
    offset: np.ndarray  # C_i (K, Nmax-1, 6), eq. 29


@dataclass(frozen=True)
class ReleaseEvaluation:
    """Sensitivities of the landing point for each candidate release x."""

    motion: ThrowMotion
    landing_x: np.ndarray  # (K,) nominal landing predicted from q_N, eq. 40
    release_gradient: np.ndarray  # d x_l / d q_N (K, 6), eq. 47
    initial_angle_sensitivity: np.ndarray  # d x_l / d theta(0) (K, 3), eq. 49
    coulomb_sensitivity: np.ndarray  # d x_l / d mu_c (K,), eq. 54

    @property
    def feasible(self) -> np.ndarray:
        return self.motion.feasible

    def take(self, k: int) -> ReleaseEvaluation:
        """Candidate k alone (K = 1)."""
        pick = slice(k, k + 1)
        return ReleaseEvaluation(self.motion.take(k), self.landing_x[pick],
                                 self.release_gradient[pick],
                                 self.initial_angle_sensitivity[pick],
                                 self.coulomb_sensitivity[pick])

    @property
    def initial_angle_index(self) -> np.ndarray:
        """I_init (eq. 57)."""
        return np.linalg.norm(self.initial_angle_sensitivity, axis=1)

    @property
    def coulomb_index(self) -> np.ndarray:
        """I_Co (eq. 58)."""
        return np.abs(self.coulomb_sensitivity)


def linearize(arm: ArmModel, motion: ThrowMotion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blocks of A^c = [[0, I], [F1, F2]] and B^c = [[0], [M^-1]] (eqs 21, 22).

    F1 = d theta_ddot / d theta and F2 = d theta_ddot / d theta_dot of the forward
    dynamics at (q_i, tau_i), by implicit differentiation of the analytic inverse
    dynamics: F = -M^-1 d tau / d(theta, theta_dot), with the arm's held servo in d tau and
    M (the closed loop, `servo.loop_gains`). Arrays are (3, 3, K, Nmax).
    """
    d_theta, d_theta_dot = arm.inverse_dynamics_derivatives(
        motion.theta, motion.theta_dot, motion.theta_ddot)
    mass = arm.mass_matrix(motion.theta)
    if not arm.servo.open_loop:
        stiffness, damping, inertia = loop_gains(arm.servo, arm.torque_gain)
        joints = np.arange(3)
        d_theta[joints, joints] += stiffness[:, None, None]
        d_theta_dot[joints, joints] += damping[:, None, None]
        mass[joints, joints] -= inertia[:, None, None]
    mass_inverse = inverse3(mass)
    return -matmul3(mass_inverse, d_theta), -matmul3(mass_inverse, d_theta_dot), mass_inverse


def servo_hold_reason(arm: ArmModel, theta: np.ndarray) -> str:
    """Why the arm's held servo cannot follow it through joint angles theta (3, N) ('' if
    it can): a damping D whose hold D T reaches a joint's effective inertia 1 / (M^-1)_jj
    there. The hold's inertia term (`servo.loop_gains`) is a first-order model; the loop
    itself oscillates from D T = 2 I, and this keeps it at half of that."""
    if arm.servo.open_loop:
        return ""
    effective = effective_inertias(arm.mass_matrix(np.asarray(theta, dtype=float))).min(axis=1)
    held = 2.0 * loop_gains(arm.servo, arm.torque_gain)[2]  # D T
    for j in np.flatnonzero(held >= effective):
        gains = ", ".join(f"{v:g}" for v in arm.servo.kd)
        return (f"controller.kd [{gains}] at controller.rate {arm.servo.rate:g} Hz is too high "
                f"for joint {j + 1}: its damping times the hold, {held[j]:.3g} kg m^2, "
                f"reaches its effective inertia, {effective[j]:.3g} kg m^2 (the held command "
                f"oscillates from twice that); lower kd or raise the rate")
    return ""


@dataclass(frozen=True)
class _Transitions:
    """3x3 blocks of the trapezoidal step i -> i+1 (eqs 26-28), arrays (3, 3, K, Nmax-1).

    With h = Delta T / 2, F' = F_{i+1} and S = (I - h F2' - h^2 F1')^-1, the inverse
    (I - h A^c_{i+1})^-1 = [[I + h^2 S F1', h S], [h S F1', S]], and so
    A_i = [[I + h^2 U, h (I + W)], [h U, W]] with U = S (F1 + F1'), W = S (I + h F2 + h^2 F1').
    """

    h: np.ndarray  # (K,)
    schur: np.ndarray  # S
    coupled: np.ndarray  # U
    damped: np.ndarray  # W


def _transitions(motion: ThrowMotion, f1: np.ndarray, f2: np.ndarray) -> _Transitions:
    h = 0.5 * motion.time_step[:, None]
    eye = np.eye(3).reshape(3, 3, 1, 1)
    f1_now, f1_next, f2_now, f2_next = f1[..., :-1], f1[..., 1:], f2[..., :-1], f2[..., 1:]
    schur = inverse3(eye - h * f2_next - h * h * f1_next)
    coupled = matmul3(schur, f1_now + f1_next)
    damped = matmul3(schur, eye + h * f2_now + h * h * f1_next)
    return _Transitions(motion.time_step * 0.5, schur, coupled, damped)


def _state_matrices(motion: ThrowMotion, step: _Transitions) -> np.ndarray:
    """A_i (eq. 26) of every transition, (K, Nmax-1, 6, 6); the identity before a start."""
    h = step.h[:, None, None, None]
    coupled, damped = (np.moveaxis(m, (0, 1), (-2, -1)) for m in (step.coupled, step.damped))
    state = np.empty((*coupled.shape[:2], 6, 6))
    state[..., :3, :3] = h * h * coupled + np.eye(3)
    state[..., :3, 3:] = h * (damped + np.eye(3))
    state[..., 3:, :3] = h * coupled
    state[..., 3:, 3:] = damped
    state[_padded(motion)] = np.eye(6)
    return state


def _padded(motion: ThrowMotion) -> np.ndarray:
    """(K, Nmax-1) transitions before a candidate's first sample."""
    return np.arange(motion.slot_count - 1)[None, :] < motion.first_slot[:, None]


def discretize(arm: ArmModel, motion: ThrowMotion) -> DiscreteModel:
    """Trapezoidal discretization of the linearized dynamics (eqs 24-29), explicitly."""
    f1, f2, mass_inverse = linearize(arm, motion)
    step = _transitions(motion, f1, f2)
    h = step.h[:, None]
    state = _state_matrices(motion, step)  # eq. 26
    schur_inputs = [matmul3(step.schur, mass_inverse[..., :-1]),
                    matmul3(step.schur, mass_inverse[..., 1:])]
    input_now, input_next = (_blocks(h * h * si, None, h * si, None) for si in schur_inputs)
    # eq. 23: C^c_i = q_dot_i - A^c_i q_i - B^c_i tau_i = [0; theta_ddot - F1 theta - F2 theta_dot
    # - M^-1 tau], and eq. 29: C_i = (I - h A^c_{i+1})^-1 h (C^c_i + C^c_{i+1}).
    applied = (arm.applied_torque(motion.torque, motion.theta_dot) if arm.actuated
               else motion.torque)  # what moves the joints
    offset_c = motion.theta_ddot - matmul3(f1, motion.theta) - matmul3(f2, motion.theta_dot) - (
        matmul3(mass_inverse, applied))
    offset_sum = h * (offset_c[:, :, :-1] + offset_c[:, :, 1:])
    offset_v = matmul3(step.schur, offset_sum)
    offset = np.moveaxis(np.concatenate([h * offset_v, offset_v]), 0, -1)
    # Transitions before a candidate's first sample do nothing.
    padded = _padded(motion)
    return DiscreteModel(state, np.where(padded[..., None, None], 0.0, input_now),
                         np.where(padded[..., None, None], 0.0, input_next),
                         np.where(padded[..., None], 0.0, offset))


def friction_pattern(motion: ThrowMotion) -> np.ndarray:
    """delta_i of the nominal motion (eqs 51-52, `coulomb_pattern`), (K, Nmax, 3)."""
    return np.moveaxis(coulomb_pattern(motion.theta_dot), 0, -1)


def release_gradient(arm: ArmModel, motion: ThrowMotion, landing_height: float = 0.0,
                     compiled: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Predicted landing and d x_l / d q_N (K, 6) from the release state (eqs 34-47); the
    compiled path (`sensitivity_kernel.release_gradients`) equals this to 1e-10."""
    if compiled:
        return sensitivity_kernel.release_gradients(arm, motion, landing_height)
    theta, theta_dot = motion.theta[:, :, -1], motion.theta_dot[:, :, -1]
    position, jacobian, velocity_jacobian = arm.tip_state(theta, theta_dot)  # (2, 3, K)
    velocity = np.sum(jacobian * theta_dot, axis=1)  # eq. 34
    d_position, d_velocity = landing_gradient(position, velocity, arm.gravity, landing_height)
    d_theta = np.sum(d_position[:, None] * jacobian
                     + d_velocity[:, None] * velocity_jacobian, axis=0)  # eqs 35, 47
    d_theta_dot = np.sum(d_velocity[:, None] * jacobian, axis=0)
    gradient = np.concatenate([d_theta, d_theta_dot]).T
    return landing_x(position, velocity, arm.gravity, landing_height), gradient


def chain(model: DiscreteModel, k: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The maps of eq. 30 for candidate k, formed literally (eqs 31-33).

    Returns script-A (6, 6), script-B (6, 3 Nmax) acting on the stacked torques of all
    slots (zero columns for slots before the first sample) and script-C (6,).
    """
    state, b1, b2, c = (model.state[k], model.input_now[k], model.input_next[k],
                        model.offset[k])
    steps = state.shape[0]
    suffix = [np.eye(6)] * (steps + 1)  # suffix[j] = A_{N-1} ... A_j
    for j in range(steps - 1, -1, -1):
        suffix[j] = suffix[j + 1] @ state[j]
    blocks = [np.zeros((6, 3)) for _ in range(steps + 1)]
    for j in range(steps):
        blocks[j] += suffix[j + 1] @ b1[j]
        blocks[j + 1] += suffix[j + 1] @ b2[j]
    offset = sum(suffix[j + 1] @ c[j] for j in range(steps))
    return suffix[0], np.concatenate(blocks, axis=1), offset


def evaluate(arm: ArmModel, task: ThrowTask, release_x: np.ndarray, sample_time: float,
             torque_limits: np.ndarray | None = None) -> ReleaseEvaluation:
    """Landing sensitivities for each candidate release x on the task's parabola."""
    return evaluate_motion(arm, throw_motion(arm, task, release_x, sample_time, torque_limits),
                           task.landing_height)


def evaluate_motion(arm: ArmModel, motion: ThrowMotion, landing_height: float = 0.0,
                    friction: np.ndarray | None = None,
                    compiled: bool = True) -> ReleaseEvaluation:
    """Landing sensitivities of each candidate motion (eqs 47-54), NaN if infeasible.

    `friction` is the pattern delta_i (3, K, Nmax); by default Coulomb's (eqs 51-52). The
    compiled sweep (`sensitivity.kernel`) and the numpy one (`adjoint_sensitivities`, the
    reference) agree to 1e-10.
    """
    predicted_landing, gradient = release_gradient(arm, motion, landing_height, compiled)
    patterns = np.empty((0, *motion.theta.shape)) if friction is None else friction[None]
    initial, coulomb = _sweep(arm, motion, gradient, patterns, compiled, friction is None)
    coulomb = coulomb[:, 0]
    infeasible = ~motion.feasible
    for values in (predicted_landing, gradient, initial, coulomb):
        values[infeasible] = np.nan
    return ReleaseEvaluation(motion, predicted_landing, gradient, initial, coulomb)


def pattern_sensitivities(arm: ArmModel, motion: ThrowMotion, patterns: dict[str, np.ndarray],
                          landing_height: float = 0.0,
                          compiled: bool = True) -> dict[str, np.ndarray]:
    """d x_l / d p (K,) for torque patterns (3, K, Nmax) in place of delta_i (eqs 53, 54),
    sharing one release gradient and one sweep; NaN if infeasible."""
    if not patterns:
        return {}
    _, gradient = release_gradient(arm, motion, landing_height, compiled)
    coulomb = _sweep(arm, motion, gradient, np.stack(list(patterns.values())), compiled)[1]
    coulomb[~motion.feasible] = np.nan
    return {name: coulomb[:, p] for p, name in enumerate(patterns)}


def _sweep(arm: ArmModel, motion: ThrowMotion, gradient: np.ndarray, patterns: np.ndarray,
           compiled: bool, coulomb: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """d x_l / d theta(0) (K, 3) and d x_l / d p (K, P) for patterns (P, 3, K, Nmax); with
    `coulomb`, the pattern delta_i of eqs 51-52 first (K, 1 + P)."""
    if compiled:
        return sensitivity_kernel.adjoint_sweep(arm, motion, patterns, gradient, coulomb)
    if coulomb:
        patterns = np.concatenate([coulomb_pattern(motion.theta_dot)[None], patterns])
    results = [adjoint_sensitivities(arm, motion, gradient, delta) for delta in patterns]
    return results[0][0], np.stack([coulomb for _, coulomb in results], axis=-1)


def adjoint_sensitivities(arm: ArmModel, motion: ThrowMotion, gradient: np.ndarray,
                          delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d x_l / d theta(0) (K, 3) and d x_l / d mu_c (K,) from d x_l / d q_N, in numpy.

    The adjoint lambda_i = d x_l/d q_N A_{N-1} ... A_i runs backward over the A_i of
    eq. 26; with s = S (M_i^-1 delta_i + M_{i+1}^-1 delta_{i+1}) (see _Transitions),
    B1_i delta_i + B2_i delta_{i+1} = h [h s; s].
    """
    f1, f2, mass_inverse = linearize(arm, motion)
    step = _transitions(motion, f1, f2)
    friction = matmul3(mass_inverse, delta)
    friction_response = matmul3(step.schur, friction[:, :, :-1] + friction[:, :, 1:])
    # lambda_{i+1} (B1_i delta_i + B2_i delta_{i+1}) = h [h s; s] with s the response
    response = np.moveaxis(friction_response, 0, -1) * ~_padded(motion)[..., None]
    friction_input = step.h[:, None, None] * np.concatenate(
        [step.h[:, None, None] * response, response], axis=-1)
    state = _state_matrices(motion, step)
    adjoint = gradient[:, None, :]
    adjoints = np.empty((len(gradient), motion.slot_count - 1, 6))
    for i in range(motion.slot_count - 2, -1, -1):
        adjoints[:, i] = adjoint[:, 0]  # lambda_{i+1}
        adjoint = adjoint @ state[:, i]
    initial = adjoint[:, 0, :3]  # d x_l / d q_N script-A [I; 0], eqs 48, 49
    coulomb = np.einsum("kia,kia->k", adjoints, friction_input)  # eqs 53, 54
    return initial, coulomb


def _blocks(top_left, top_right, bottom_left, bottom_right) -> np.ndarray:
    """Assemble (3, 3|n, K, S) blocks into (K, S, 6, 6|n); None marks a one-column-block input."""
    if top_right is None:
        matrix = np.concatenate([top_left, bottom_left])
    else:
        matrix = np.concatenate([np.concatenate([top_left, top_right], axis=1),
                                 np.concatenate([bottom_left, bottom_right], axis=1)])
    return np.moveaxis(matrix, (0, 1), (-2, -1))
