"""Compiled linearization and trapezoidal sweeps of `sensitivity` (numba).

The numpy path in `sensitivity` and `second_order` forms every 3x3 block of eqs 21-29
for all candidates and samples at once, some seventy full-size array passes per
evaluation, plus a Python loop over the samples for the adjoint. Here one loop
iteration handles one candidate, sample by sample, with the same equations in scalar
form: the linearization F1, F2, M^-1 (eqs 21, 22, from the analytic inverse-dynamics
derivatives of `ArmModel.inverse_dynamics_derivatives`), the blocks S, U, W of the
trapezoidal step (`sensitivity._Transitions`, eqs 26-28) and the adjoint (eqs 47-54) or
forward (eq. 25) sweep. The tests hold both paths equal to 1e-10.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from throw_planner.arm import ArmModel
from throw_planner.compiled import (
    angle_differences,
    arm_arguments,
    balanced,
    inverse9,
    joint_space,
    sincos,
    threads_for,
)
from throw_planner.motion import ThrowMotion


@njit(cache=True, inline="always", error_model="numpy")
def _store(values: tuple, out) -> None:
    """A row-major 3x3 9-tuple into a (3, 3) array."""
    for a in range(3):
        for b in range(3):
            out[a, b] = values[3 * a + b]


@njit(cache=True, inline="always", error_model="numpy")
def _negative_product(a: tuple, b: tuple, out) -> None:
    """out = -a b for row-major 3x3 9-tuples, into a (3, 3) array."""
    for row in range(3):
        for column in range(3):
            out[row, column] = -(a[3 * row] * b[column] + a[3 * row + 1] * b[3 + column]
                                 + a[3 * row + 2] * b[6 + column])


@njit(cache=True, inline="always", error_model="numpy")
def linearization(theta, theta_dot, theta_ddot, coupling, gravity_moment, viscous, gravity,
                  f1, f2, mass_inverse):
    """F1, F2 and M^-1 (eqs 21, 22) at one sample: F = -M^-1 d tau/d(theta, theta_dot).

    theta, theta_dot, theta_ddot are (3,); f1, f2, mass_inverse (3, 3) receive the
    result. The 3x3 blocks in between are tuples: registers, not memory.
    """
    a1 = theta[0]  # absolute angles a_j, their rates w_j and accelerations e_j
    a2 = a1 + theta[1]
    a3 = a2 + theta[2]
    w1 = theta_dot[0]
    w2 = w1 + theta_dot[1]
    w3 = w2 + theta_dot[2]
    e1 = theta_ddot[0]
    e2 = e1 + theta_ddot[1]
    e3 = e2 + theta_ddot[2]
    s1, c1 = sincos(a1)
    s2, c2 = sincos(a2)
    s3, c3 = sincos(a3)
    c12, c13, c23, s12, s13, s23 = angle_differences(s1, c1, s2, c2, s3, c3)
    p11, p22, p33 = coupling[0, 0], coupling[1, 1], coupling[2, 2]
    p12, p13, p23 = coupling[0, 1], coupling[0, 2], coupling[1, 2]
    m12, m13, m23 = p12 * c12, p13 * c13, p23 * c23  # M_jk in absolute angles
    mass = joint_space((p11, m12, m13, m12, p22, m23, m13, m23, p33))
    # d tau / d a: P_jk (sin(a_j - a_k) e_k - cos(a_j - a_k) w_k^2) off the diagonal;
    # on it -g w_j sin a_j minus the row's others
    x12 = p12 * (s12 * e2 - c12 * w2 * w2)
    x13 = p13 * (s13 * e3 - c13 * w3 * w3)
    x21 = p12 * (-s12 * e1 - c12 * w1 * w1)
    x23 = p23 * (s23 * e3 - c23 * w3 * w3)
    x31 = p13 * (-s13 * e1 - c13 * w1 * w1)
    x32 = p23 * (-s23 * e2 - c23 * w2 * w2)
    x11 = -gravity * gravity_moment[0] * s1 - x12 - x13
    x22 = -gravity * gravity_moment[1] * s2 - x21 - x23
    x33 = -gravity * gravity_moment[2] * s3 - x31 - x32
    by_angle = joint_space((x11, x12, x13, x21, x22, x23, x31, x32, x33))
    # d tau / d a_dot: 2 P_jk sin(a_j - a_k) w_k, then the viscous term
    v12, v13, v23 = 2.0 * p12 * s12 * w2, 2.0 * p13 * s13 * w3, 2.0 * p23 * s23 * w3
    v21, v31, v32 = -2.0 * p12 * s12 * w1, -2.0 * p13 * s13 * w1, -2.0 * p23 * s23 * w2
    d = joint_space((0.0, v12, v13, v21, 0.0, v23, v31, v32, 0.0))
    by_rate = (d[0] + viscous[0], d[1], d[2], d[3], d[4] + viscous[1], d[5], d[6], d[7],
               d[8] + viscous[2])
    inverse = inverse9(mass)
    _store(inverse, mass_inverse)
    _negative_product(inverse, by_angle, f1)
    _negative_product(inverse, by_rate, f2)


@njit(cache=True, inline="always", error_model="numpy")
def _schur(h, f1_next, f2_next, schur):
    """S = (I - h F2_{i+1} - h^2 F1_{i+1})^-1 of the trapezoidal step (eq. 27)."""
    hh = h * h
    inverse = inverse9((1.0 - h * f2_next[0, 0] - hh * f1_next[0, 0],
                        -h * f2_next[0, 1] - hh * f1_next[0, 1],
                        -h * f2_next[0, 2] - hh * f1_next[0, 2],
                        -h * f2_next[1, 0] - hh * f1_next[1, 0],
                        1.0 - h * f2_next[1, 1] - hh * f1_next[1, 1],
                        -h * f2_next[1, 2] - hh * f1_next[1, 2],
                        -h * f2_next[2, 0] - hh * f1_next[2, 0],
                        -h * f2_next[2, 1] - hh * f1_next[2, 1],
                        1.0 - h * f2_next[2, 2] - hh * f1_next[2, 2]))
    _store(inverse, schur)


@njit(cache=True, inline="always", error_model="numpy")
def _step(h, f1_now, f2_now, f1_next, f2_next, schur, coupled, damped):
    """S, U, W of the trapezoidal step (see `sensitivity._Transitions`, eqs 26-28)."""
    _schur(h, f1_next, f2_next, schur)
    for a in range(3):
        for b in range(3):
            coupled[a, b] = 0.0
            damped[a, b] = 0.0
            for c in range(3):
                eye_c = 1.0 if c == b else 0.0
                coupled[a, b] += schur[a, c] * (f1_now[c, b] + f1_next[c, b])
                damped[a, b] += schur[a, c] * (eye_c + h * f2_now[c, b]
                                               + h * h * f1_next[c, b])


@njit(cache=True, inline="always", error_model="numpy")
def _friction_torque(mass_now, delta_now, mass_next, delta_next, out):
    """M_i^-1 delta_i + M_{i+1}^-1 delta_{i+1} into out (3,)."""
    for a in range(3):
        out[a] = 0.0
        for c in range(3):
            out[a] += mass_now[a, c] * delta_now[c] + mass_next[a, c] * delta_next[c]


@njit(cache=True, inline="always", error_model="numpy")
def _friction_response(schur, mass_now, delta_now, mass_next, delta_next, torque, out):
    """s = S (M_i^-1 delta_i + M_{i+1}^-1 delta_{i+1}) into out, with torque (3,) scratch;
    then B1_i delta_i + B2_i delta_{i+1} = h [h s; s]."""
    _friction_torque(mass_now, delta_now, mass_next, delta_next, torque)
    for a in range(3):
        out[a] = schur[a, 0] * torque[0] + schur[a, 1] * torque[1] + schur[a, 2] * torque[2]


@njit(cache=True, inline="always")
def _buffers():
    """Per-candidate scratch of the sweeps: F1, F2 and M^-1 of two samples, S, U, W, a 3x3
    and three 3-vectors."""
    return (np.empty((2, 3, 3)), np.empty((2, 3, 3)), np.empty((2, 3, 3)), np.empty((3, 3)),
            np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3),
            np.empty(3))


@njit(cache=True, parallel=True, error_model="numpy")
def _adjoint_sweep(theta, theta_dot, theta_ddot, patterns, coulomb, time_step, first_slot,
                  gradient, candidates, coupling, gravity_moment, viscous, gravity):
    """d x_l / d theta(0) (K, 3) and the torque patterns' d x_l / d p (K, P) (eqs 47-54)
    by one adjoint sweep of eq. 25, of the candidates listed (NaN for the others); with
    `coulomb`, the Coulomb pattern delta_i = -sign(theta_dot_i) (eqs 51, 52) comes first.

    Motion arrays are (3, K, Nmax) with candidate k's samples from first_slot[k];
    patterns are P of them like delta_i (P, 3, K, Nmax); gradient is d x_l / d q_N (K, 6).
    """
    count, slots = theta.shape[1], theta.shape[2]
    first_pattern = 1 if coulomb else 0
    pattern_count = patterns.shape[0]
    initial = np.full((count, 3), np.nan)
    sensitivities = np.full((count, first_pattern + pattern_count), np.nan)
    for iteration in prange(len(candidates)):
        k = candidates[balanced(iteration, len(candidates))]
        h = 0.5 * time_step[k]
        f1, f2, mass, schur, _, signs, scratch, _, through_schur, torque = _buffers()
        top = gradient[k, :3].copy()  # lambda_{i+1}, d x_l / d theta part
        bottom = gradient[k, 3:].copy()  # d x_l / d theta_dot part
        total = np.zeros(first_pattern + pattern_count)
        last = slots - 1
        linearization(theta[:, k, last], theta_dot[:, k, last], theta_ddot[:, k, last],
                      coupling, gravity_moment, viscous, gravity, f1[last % 2], f2[last % 2],
                      mass[last % 2])
        for c in range(3):  # delta_i = -sign(theta_dot_i) (eqs 51, 52), kept like F1, F2
            signs[last % 2, c] = -np.sign(theta_dot[c, k, last])
        for i in range(last - 1, first_slot[k] - 1, -1):
            now, following = i % 2, (i + 1) % 2
            linearization(theta[:, k, i], theta_dot[:, k, i], theta_ddot[:, k, i], coupling,
                          gravity_moment, viscous, gravity, f1[now], f2[now], mass[now])
            for c in range(3):
                signs[now, c] = -np.sign(theta_dot[c, k, i])
            _schur(h, f1[following], f2[following], schur)
            # lambda_{i+1} h [h s; s] (eqs 53, 54), then lambda_i = lambda_{i+1} A_i (eq. 26):
            # A_i = [[I + h^2 U, h (I + W)], [h U, W]]. With m = h top + bottom, every term
            # is m^T S times a matrix (U = S (F1_i + F1_{i+1}), W = S (I + h F2_i +
            # h^2 F1_{i+1}), s = S torque): v = S^T m once, no 3x3 products.
            for a in range(3):
                scratch[2, a] = h * top[a] + bottom[a]  # m
            for c in range(3):
                through_schur[c] = 0.0  # v = S^T m
                for a in range(3):
                    through_schur[c] += scratch[2, a] * schur[a, c]
            if coulomb:
                _friction_torque(mass[now], signs[now], mass[following], signs[following],
                                 torque)
                for c in range(3):
                    total[0] += h * through_schur[c] * torque[c]
            for p in range(pattern_count):
                _friction_torque(mass[now], patterns[p, :, k, i], mass[following],
                                 patterns[p, :, k, i + 1], torque)
                for c in range(3):
                    total[first_pattern + p] += h * through_schur[c] * torque[c]
            for b in range(3):
                new_top, new_bottom = top[b], h * top[b]
                for c in range(3):
                    eye = 1.0 if c == b else 0.0
                    new_top += h * through_schur[c] * (f1[now, c, b] + f1[following, c, b])
                    new_bottom += through_schur[c] * (eye + h * f2[now, c, b]
                                                      + h * h * f1[following, c, b])
                scratch[0, b], scratch[1, b] = new_top, new_bottom
            for b in range(3):
                top[b], bottom[b] = scratch[0, b], scratch[1, b]
        initial[k] = top
        sensitivities[k] = total
    return initial, sensitivities


@njit(cache=True, error_model="numpy")
def _release_gradients(theta, theta_dot, lengths, gravity, landing_height):
    """The predicted landing (K,) and d x_l / d q_N (K, 6) from release states (3, K),
    the scalar form of `sensitivity.release_gradient` (eqs 34-47)."""
    count = theta.shape[1]
    landing = np.empty(count)
    gradient = np.empty((count, 6))
    for k in range(count):
        angle, rate = 0.0, 0.0
        cos, sin, rates = np.empty(3), np.empty(3), np.empty(3)
        for j in range(3):  # absolute angles and rates
            angle += theta[j, k]
            rate += theta_dot[j, k]
            cos[j], sin[j], rates[j] = np.cos(angle), np.sin(angle), rate
        # dF/dtheta (2, 3) and d(dF/dtheta theta_dot)/dtheta (eq. 36): suffix sums
        jacobian, velocity_jacobian = np.empty((2, 3)), np.empty((2, 3))
        jx, jy, vx, vy = 0.0, 0.0, 0.0, 0.0
        for j in range(2, -1, -1):
            jx -= lengths[j] * sin[j]
            jy += lengths[j] * cos[j]
            vx -= lengths[j] * cos[j] * rates[j]
            vy -= lengths[j] * sin[j] * rates[j]
            jacobian[0, j], jacobian[1, j] = jx, jy
            velocity_jacobian[0, j], velocity_jacobian[1, j] = vx, vy
        x = lengths[0] * cos[0] + lengths[1] * cos[1] + lengths[2] * cos[2]
        y = lengths[0] * sin[0] + lengths[1] * sin[1] + lengths[2] * sin[2]
        x_dot, y_dot = 0.0, 0.0  # eq. 34
        for j in range(3):
            x_dot += jacobian[0, j] * theta_dot[j, k]
            y_dot += jacobian[1, j] * theta_dot[j, k]
        # ballistics.landing_gradient: T = (y_dot + D) / g, D = sqrt(y_dot^2 + 2 g (y - y_l))
        root = np.sqrt(y_dot * y_dot + 2.0 * gravity * (y - landing_height))
        flight = (y_dot + root) / gravity
        by_position = (1.0 + 0.0 * root, x_dot / root)
        by_velocity = (flight, x_dot * flight / root)
        landing[k] = x + x_dot * flight
        for j in range(3):  # eqs 35, 47
            gradient[k, j] = (by_position[0] * jacobian[0, j] + by_position[1] * jacobian[1, j]
                              + by_velocity[0] * velocity_jacobian[0, j]
                              + by_velocity[1] * velocity_jacobian[1, j])
            gradient[k, 3 + j] = (by_velocity[0] * jacobian[0, j]
                                  + by_velocity[1] * jacobian[1, j])
    return landing, gradient


@njit(cache=True, parallel=True, error_model="numpy")
def _forward_sweep(theta, theta_dot, theta_ddot, friction, time_step, first_slot, coupling,
                  gravity_moment, viscous, gravity):
    """d q_i / d p_j along each motion (eq. 25 run forward) and d theta_ddot_i / d p_j.

    p_0..2 are the initial angles (q_0 = e_j), p_3 is mu_c entering as the torque
    mu_c delta_i (eqs 50-52). Returns (K, 4, 6, Nmax) and (K, 4, 3, Nmax); slots before
    a candidate's first sample hold its initial response.
    """
    count, slots = theta.shape[1], theta.shape[2]
    states = np.zeros((count, 4, 6, slots))
    accelerations = np.zeros((count, 4, 3, slots))
    for iteration in prange(count):
        k = balanced(iteration, count)
        h = 0.5 * time_step[k]
        f1, f2, mass, schur, coupled, damped, scratch, response, mixed, _ = _buffers()
        first = first_slot[k]
        state = np.zeros((4, 6))
        for j in range(3):
            state[j, j] = 1.0
        linearization(theta[:, k, first], theta_dot[:, k, first], theta_ddot[:, k, first],
                      coupling, gravity_moment, viscous, gravity, f1[first % 2],
                      f2[first % 2], mass[first % 2])
        for i in range(slots):
            now = i % 2
            if i > first:
                previous = (i - 1) % 2
                linearization(theta[:, k, i], theta_dot[:, k, i], theta_ddot[:, k, i],
                              coupling, gravity_moment, viscous, gravity, f1[now], f2[now],
                              mass[now])
                _step(h, f1[previous], f2[previous], f1[now], f2[now], schur, coupled,
                      damped)
                _friction_response(schur, mass[previous], friction[:, k, i - 1], mass[now],
                                   friction[:, k, i], mixed, response)
                for j in range(4):  # q_{i+1} = A_i q_i (+ h [h s; s] for mu_c), eq. 25
                    for a in range(3):
                        top, bottom = state[j, a], 0.0
                        for b in range(3):
                            eye = 1.0 if a == b else 0.0
                            top += h * h * coupled[a, b] * state[j, b] + h * (
                                eye + damped[a, b]) * state[j, 3 + b]
                            bottom += h * coupled[a, b] * state[j, b] + (
                                damped[a, b] * state[j, 3 + b])
                        if j == 3:
                            top += h * h * response[a]
                            bottom += h * response[a]
                        scratch[0, a], scratch[1, a] = top, bottom
                    for a in range(3):
                        state[j, a], state[j, 3 + a] = scratch[0, a], scratch[1, a]
            for j in range(4):
                for a in range(6):
                    states[k, j, a, i] = state[j, a]
                if i >= first:  # d theta_ddot = F1 d theta + F2 d theta_dot (eq. 21)
                    for a in range(3):
                        value = 0.0
                        for b in range(3):
                            value += f1[now, a, b] * state[j, b] + f2[now, a, b] * (
                                state[j, 3 + b])
                            if j == 3:
                                value += mass[now, a, b] * friction[b, k, i]
                        accelerations[k, j, a, i] = value
    return states, accelerations


def adjoint_sweep(arm: ArmModel, motion: ThrowMotion, patterns: np.ndarray,
                  gradient: np.ndarray, coulomb: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """d x_l / d theta(0) (K, 3) and d x_l / d p (K, P) of each feasible motion (NaN for
    the others: most of a free-flight grid) for P torque patterns (P, 3, K, Nmax) like
    delta_i, compiled; with `coulomb`, the Coulomb pattern's first (K, 1 + P)."""
    candidates = np.flatnonzero(motion.feasible)
    theta, theta_dot, theta_ddot, patterns, time_step, first_slot = motion_arguments(
        motion, patterns)
    threads_for(len(candidates) * motion.slot_count)
    return _adjoint_sweep(theta, theta_dot, theta_ddot, patterns, bool(coulomb), time_step,
                          first_slot, np.ascontiguousarray(gradient), candidates,
                          *arm_arguments(arm))


def release_gradients(arm: ArmModel, motion: ThrowMotion,
                      landing_height: float) -> tuple[np.ndarray, np.ndarray]:
    """The predicted landing (K,) and d x_l / d q_N (K, 6) of each motion, compiled."""
    return _release_gradients(np.ascontiguousarray(motion.theta[:, :, -1]),
                              np.ascontiguousarray(motion.theta_dot[:, :, -1]), arm.lengths,
                              float(arm.gravity), float(landing_height))


def forward_sweep(arm: ArmModel, motion: ThrowMotion,
                  delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-order responses of each motion (see `_forward_sweep`), compiled."""
    threads_for(motion.theta[0].size)
    return _forward_sweep(*motion_arguments(motion, delta), *arm_arguments(arm))


def motion_arguments(motion: ThrowMotion, delta: np.ndarray) -> tuple:
    """A motion's arrays as the compiled sweeps take them."""
    return (*(np.ascontiguousarray(values, dtype=float)
              for values in (motion.theta, motion.theta_dot, motion.theta_ddot, delta)),
            np.ascontiguousarray(motion.time_step, dtype=float),
            motion.first_slot.astype(np.int64))


def compile_ahead() -> None:
    """Compile the sweeps for the planner's argument types, or load them from numba's cache."""
    motion = np.zeros((3, 1, 3))
    eye, zeros = np.eye(3), np.zeros(3)
    first, step = np.zeros(1, dtype=np.int64), np.full(1, 1e-3)
    _adjoint_sweep(motion, motion, motion, motion[None], True, step, first, np.zeros((1, 6)),
                   np.zeros(1, dtype=np.int64), eye, zeros, zeros, 9.81)
    _forward_sweep(motion, motion, motion, motion, step, first, eye, zeros, zeros, 9.81)
    _release_gradients(np.zeros((3, 1)), np.zeros((3, 1)), zeros, 9.81, 0.0)


if __name__ == "__main__":
    compile_ahead()
