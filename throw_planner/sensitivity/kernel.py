"""Compiled linearization and trapezoidal sweeps of `sensitivity` (numba).

The numpy path in `sensitivity` and `second_order` forms every 3x3 block of eqs 21-29
for all candidates and samples at once, some seventy full-size array passes per
evaluation, plus a Python loop over the samples for the adjoint. Here one loop
iteration handles one candidate, sample by sample, with the same equations in scalar
form: the linearization F1, F2, M^-1 (eqs 21, 22, from the analytic inverse-dynamics
derivatives of `ArmModel.inverse_dynamics_derivatives`), the blocks S, U, W of the
trapezoidal step (`sensitivity._Transitions`, eqs 26-28) and the adjoint (eqs 47-54) or
forward (eq. 25) sweep. On them: the second order of `second_order.landing_expansions`
in one kernel, the adjoint's d x_l / d tau_i and its moments for `model_sensitivity`,
and the uncertainty budget's release terms (link lengths, the release delay's slope
and delayed landings). The tests hold both paths equal to 1e-10.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from throw_planner.model.arm import ArmModel
from throw_planner.model.compiled import (
    angle_differences,
    arm_arguments,
    balanced,
    inverse9,
    joint_space,
    rotated_couplings,
    run_kernel,
    sincos,
)
from throw_planner.model.servo import loop_gains
from throw_planner.motion.ballistics import ReleaseState
from throw_planner.motion.follow_through import FollowThrough, braking_path
from throw_planner.motion.quintic import quintic_rest_to_state
from throw_planner.motion.trajectory import ThrowMotion
from throw_planner.sensitivity.coulomb_pattern import compiled_coulomb_value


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
def linearization(theta, theta_dot, theta_ddot, coupling, gravity_moment, joint_gains, gravity,
                  f1, f2, mass_inverse):
    """F1, F2 and M^-1 (eqs 21, 22) at one sample: F = -M^-1 d tau/d(theta, theta_dot).

    theta, theta_dot, theta_ddot are (3,); joint_gains (3, 3) is [viscous friction plus
    the servo's damping; its stiffness; its inertia] (`joint_arguments`); f1, f2,
    mass_inverse (3, 3) receive the result. The 3x3 blocks in between are tuples:
    registers, not memory.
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
    # M_jk in absolute angles: A_jk
    m12, m13, m23, b12, b13, b23 = rotated_couplings(
        coupling, c12, c13, c23, s12, s13, s23)
    mass = joint_space((coupling[0, 0, 0], m12, m13, m12, coupling[0, 1, 1], m23, m13, m23,
                        coupling[0, 2, 2]))
    held = joint_gains[2]  # the inertia the servo's hold takes from the diagonal
    mass = (mass[0] - held[0], mass[1], mass[2], mass[3], mass[4] - held[1], mass[5],
            mass[6], mass[7], mass[8] - held[2])
    # d tau / d a: B_jk e_k - A_jk w_k^2 off the diagonal (B_kj = -B_jk); on it
    # -g (w_j sin a_j + u_j cos a_j) minus the row's others
    x12 = b12 * e2 - m12 * w2 * w2
    x13 = b13 * e3 - m13 * w3 * w3
    x21 = -b12 * e1 - m12 * w1 * w1
    x23 = b23 * e3 - m23 * w3 * w3
    x31 = -b13 * e1 - m13 * w1 * w1
    x32 = -b23 * e2 - m23 * w2 * w2
    w, u = gravity_moment[0], gravity_moment[1]
    x11 = -gravity * (w[0] * s1 + u[0] * c1) - x12 - x13
    x22 = -gravity * (w[1] * s2 + u[1] * c2) - x21 - x23
    x33 = -gravity * (w[2] * s3 + u[2] * c3) - x31 - x32
    by_angle = joint_space((x11, x12, x13, x21, x22, x23, x31, x32, x33))
    # d tau / d a_dot: 2 B_jk w_k, then viscous friction and the servo's damping
    v12, v13, v23 = 2.0 * b12 * w2, 2.0 * b13 * w3, 2.0 * b23 * w3
    v21, v31, v32 = -2.0 * b12 * w1, -2.0 * b13 * w1, -2.0 * b23 * w2
    d = joint_space((0.0, v12, v13, v21, 0.0, v23, v31, v32, 0.0))
    rate, stiffness = joint_gains[0], joint_gains[1]
    by_rate = (d[0] + rate[0], d[1], d[2], d[3], d[4] + rate[1], d[5], d[6], d[7],
               d[8] + rate[2])
    # and the servo's stiffness on d tau / d theta
    by_angle = (by_angle[0] + stiffness[0], by_angle[1], by_angle[2], by_angle[3],
                by_angle[4] + stiffness[1], by_angle[5], by_angle[6], by_angle[7],
                by_angle[8] + stiffness[2])
    inverse = inverse9(mass)
    _store(inverse, mass_inverse)
    _negative_product(inverse, by_angle, f1)
    _negative_product(inverse, by_rate, f2)


@njit(cache=True, inline="always", error_model="numpy")
def _pattern_value(theta_dot, first, last, i):
    """Coulomb's delta_i (`coulomb_pattern`) of one joint's velocities (slots,), its
    neighbours within samples first..last."""
    return compiled_coulomb_value(theta_dot[max(i - 1, first)], theta_dot[i],
                                  theta_dot[min(i + 1, last)])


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
def _adjoint_sweep(theta, theta_dot, theta_ddot, patterns, coulomb, store_torque, time_step,
                  first_slot, gradient, candidates, coupling, gravity_moment, joint_gains, gravity):
    """d x_l / d theta(0) (K, 3) and the torque patterns' d x_l / d p (K, P) (eqs 47-54)
    by one adjoint sweep of eq. 25, of the candidates listed (NaN for the others); with
    `coulomb`, the Coulomb pattern delta_i = -sign(theta_dot_i) (eqs 51, 52) comes first;
    with `store_torque`, d x_l / d tau_i (3, K, Nmax), else an empty (3, 0, 0).

    Motion arrays are (3, K, Nmax) with candidate k's samples from first_slot[k];
    patterns are P of them like delta_i (P, 3, K, Nmax); gradient is d x_l / d q_N (K, 6).
    """
    count, slots = theta.shape[1], theta.shape[2]
    initial = np.full((count, 3), np.nan)
    sensitivities = np.full((count, (1 if coulomb else 0) + patterns.shape[0]), np.nan)
    torque_sensitivity = (np.zeros((3, count, slots)) if store_torque
                          else np.zeros((3, 0, 0)))
    for iteration in prange(len(candidates)):
        k = candidates[balanced(iteration, len(candidates))]
        _adjoint_candidate(k, theta, theta_dot, theta_ddot, patterns, coulomb, store_torque,
                           0.5 * time_step[k], first_slot[k], gradient[k], coupling,
                           gravity_moment, joint_gains, gravity, initial, sensitivities,
                           torque_sensitivity)
    return initial, sensitivities, torque_sensitivity


@njit(cache=True, error_model="numpy")  # called once a candidate: not inlined (compile time)
def _adjoint_candidate(k, theta, theta_dot, theta_ddot, patterns, coulomb, store_torque, h,
                       first, gradient, coupling, gravity_moment, joint_gains, gravity, initial,
                       sensitivities, torque_sensitivity):
    """`_adjoint_sweep` of candidate k (samples first.. of the motion arrays, h = dT / 2,
    gradient its d x_l / d q_N (6,)) into row k of initial, sensitivities and, with
    `store_torque`, torque_sensitivity."""
    slots = theta.shape[2]
    first_pattern = 1 if coulomb else 0
    pattern_count = patterns.shape[0]
    f1, f2, mass, schur, _, signs, scratch, _, through_schur, torque = _buffers()
    top = gradient[:3].copy()  # lambda_{i+1}, d x_l / d theta part
    bottom = gradient[3:].copy()  # d x_l / d theta_dot part
    total = np.zeros(first_pattern + pattern_count)
    last = slots - 1
    for i in range(last, first - 1, -1):  # one call site of the inlined linearization
        now, following = i % 2, (i + 1) % 2
        linearization(theta[:, k, i], theta_dot[:, k, i], theta_ddot[:, k, i], coupling,
                      gravity_moment, joint_gains, gravity, f1[now], f2[now], mass[now])
        for c in range(3):  # delta_i (eqs 51, 52, `coulomb_pattern`), kept like F1, F2
            signs[now, c] = _pattern_value(theta_dot[c, k], first, last, i)
        if i == last:
            continue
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
        if store_torque:  # the terms above are d x_l / d tau . pattern: h M^-T v
            for b in range(3):
                at_now, at_following = 0.0, 0.0
                for c in range(3):
                    at_now += mass[now, c, b] * through_schur[c]
                    at_following += mass[following, c, b] * through_schur[c]
                torque_sensitivity[b, k, i] += h * at_now
                torque_sensitivity[b, k, i + 1] += h * at_following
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


@njit(cache=True, error_model="numpy")
def _release_gradients(theta, theta_dot, geometry, gravity, landing_height):
    # geometry (5,) is ArmModel.geometry: the link lengths, then joint 1's axis x, y
    """The predicted landing (K,) and d x_l / d q_N (K, 6) from release states (3, K),
    the scalar form of `sensitivity.release_gradient` (eqs 34-47)."""
    count = theta.shape[1]
    landing = np.empty(count)
    gradient = np.empty((count, 6))
    for k in range(count):
        landing[k] = _release_gradient(theta[:, k], theta_dot[:, k], geometry, gravity,
                                       landing_height, gradient[k])
    return landing, gradient


@njit(cache=True, inline="always", error_model="numpy")
def _release_gradient(theta, theta_dot, geometry, gravity, landing_height, gradient):
    """The predicted landing of one release state (3,), and d x_l / d q_N into gradient (6,)."""
    angle, rate = 0.0, 0.0
    cos, sin, rates = np.empty(3), np.empty(3), np.empty(3)
    for j in range(3):  # absolute angles and rates
        angle += theta[j]
        rate += theta_dot[j]
        cos[j], sin[j], rates[j] = np.cos(angle), np.sin(angle), rate
    # dF/dtheta (2, 3) and d(dF/dtheta theta_dot)/dtheta (eq. 36): suffix sums
    jacobian, velocity_jacobian = np.empty((2, 3)), np.empty((2, 3))
    jx, jy, vx, vy = 0.0, 0.0, 0.0, 0.0
    for j in range(2, -1, -1):
        jx -= geometry[j] * sin[j]
        jy += geometry[j] * cos[j]
        vx -= geometry[j] * cos[j] * rates[j]
        vy -= geometry[j] * sin[j] * rates[j]
        jacobian[0, j], jacobian[1, j] = jx, jy
        velocity_jacobian[0, j], velocity_jacobian[1, j] = vx, vy
    x = geometry[3] + geometry[0] * cos[0] + geometry[1] * cos[1] + geometry[2] * cos[2]
    y = geometry[4] + geometry[0] * sin[0] + geometry[1] * sin[1] + geometry[2] * sin[2]
    x_dot, y_dot = 0.0, 0.0  # eq. 34
    for j in range(3):
        x_dot += jacobian[0, j] * theta_dot[j]
        y_dot += jacobian[1, j] * theta_dot[j]
    landing, by_x, by_y, by_x_dot, by_y_dot = _landing_partials(x, y, x_dot, y_dot, gravity,
                                                                landing_height)
    for j in range(3):  # eqs 35, 47
        gradient[j] = (by_x * jacobian[0, j] + by_y * jacobian[1, j]
                       + by_x_dot * velocity_jacobian[0, j] + by_y_dot * velocity_jacobian[1, j])
        gradient[3 + j] = by_x_dot * jacobian[0, j] + by_y_dot * jacobian[1, j]
    return landing


@njit(cache=True, inline="always", error_model="numpy")
def _landing_partials(x, y, x_dot, y_dot, gravity, landing_height):
    """x_l and d x_l / d (x, y, x_dot, y_dot) of a release state, the scalar
    `ballistics.landing_gradient`: T = (y_dot + D) / g, D = sqrt(y_dot^2 + 2 g (y - y_l))."""
    root = np.sqrt(y_dot * y_dot + 2.0 * gravity * (y - landing_height))
    flight = (y_dot + root) / gravity
    return x + x_dot * flight, 1.0 + 0.0 * root, x_dot / root, flight, x_dot * flight / root


@njit(cache=True, inline="always", error_model="numpy")
def _tip_state(theta, theta_dot, geometry, cos, sin, rates):
    """The end-effector's x, y, x_dot, y_dot (eq. 34) of one joint state (3,), with the
    absolute angles' cosines and sines and the absolute rates into cos, sin, rates (3,)."""
    angle, rate = 0.0, 0.0
    x, y, x_dot, y_dot = geometry[3], geometry[4], 0.0, 0.0  # from joint 1's axis
    for j in range(3):
        angle += theta[j]
        rate += theta_dot[j]
        cos[j], sin[j], rates[j] = np.cos(angle), np.sin(angle), rate
        x += geometry[j] * cos[j]
        y += geometry[j] * sin[j]
        x_dot -= geometry[j] * sin[j] * rate
        y_dot += geometry[j] * cos[j] * rate
    return x, y, x_dot, y_dot


@njit(cache=True, error_model="numpy")
def _release_delay_slopes(position, velocity, gravity, landing_height):
    """d x_l / d x_r . x_r_dot (K,) of release states (2, K): `uncertainty.
    release_delay_slope`'s landing slope in the delay of the release."""
    slopes = np.empty(position.shape[1])
    for k in range(position.shape[1]):
        x_dot, y_dot = velocity[0, k], velocity[1, k]
        _, by_x, by_y, _, _ = _landing_partials(position[0, k], position[1, k], x_dot, y_dot,
                                                gravity, landing_height)
        slopes[k] = by_x * x_dot + by_y * y_dot
    return slopes


def release_delay_slopes(release: ReleaseState, gravity: float,
                         landing_height: float) -> np.ndarray:
    """`_release_delay_slopes` of release states, compiled."""
    return _release_delay_slopes(np.ascontiguousarray(release.position, dtype=float),
                                 np.ascontiguousarray(release.velocity, dtype=float),
                                 float(gravity), float(landing_height))


@njit(cache=True, error_model="numpy")
def _release_length_terms(theta, theta_dot, geometry, gravity, landing_height):
    """d x_l / d l_j (3, K) through the end-effector's release state at fixed joints, from
    release states (3, K): d x_e / d l_j = (cos a_j, sin a_j), d x_e_dot / d l_j =
    a_dot_j (-sin a_j, cos a_j) (eq. 34), weighed by the landing gradient (eqs 41-46)."""
    count = theta.shape[1]
    terms = np.empty((3, count))
    cos, sin, rates = np.empty(3), np.empty(3), np.empty(3)
    for k in range(count):
        x, y, x_dot, y_dot = _tip_state(theta[:, k], theta_dot[:, k], geometry, cos, sin, rates)
        _, by_x, by_y, by_x_dot, by_y_dot = _landing_partials(x, y, x_dot, y_dot, gravity,
                                                              landing_height)
        for j in range(3):
            terms[j, k] = (by_x * cos[j] + by_y * sin[j]
                           + rates[j] * (-by_x_dot * sin[j] + by_y_dot * cos[j]))
    return terms


def release_length_terms(arm: ArmModel, motion: ThrowMotion,
                         landing_height: float) -> np.ndarray:
    """`_release_length_terms` of each motion, compiled."""
    return _release_length_terms(*_release_joints(motion), arm.geometry, float(arm.gravity),
                                 float(landing_height))


@njit(cache=True, parallel=True, error_model="numpy")
def _forward_sweep(theta, theta_dot, theta_ddot, friction, time_step, first_slot, coupling,
                  gravity_moment, joint_gains, gravity):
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
        _forward_candidate(theta[:, k], theta_dot[:, k], theta_ddot[:, k], friction[:, k],
                           0.5 * time_step[k], first_slot[k], coupling, gravity_moment,
                           joint_gains, gravity, states[k], accelerations[k])
    return states, accelerations


@njit(cache=True, error_model="numpy")  # called once a candidate: not inlined (compile time)
def _forward_candidate(theta, theta_dot, theta_ddot, friction, h, first, coupling,
                       gravity_moment, joint_gains, gravity, states, accelerations):
    """`_forward_sweep` of one motion (3, Nmax) from slot `first` (h = dT / 2) into its
    states (4, 6, Nmax) and accelerations (4, 3, Nmax), zeros on entry."""
    slots = theta.shape[1]
    f1, f2, mass, schur, coupled, damped, scratch, response, mixed, _ = _buffers()
    state = np.zeros((4, 6))
    for j in range(3):
        state[j, j] = 1.0
    for i in range(slots):
        now = i % 2
        if i >= first:  # one call site of the inlined linearization (compile time)
            linearization(theta[:, i], theta_dot[:, i], theta_ddot[:, i], coupling,
                          gravity_moment, joint_gains, gravity, f1[now], f2[now], mass[now])
        if i > first:
            previous = (i - 1) % 2
            _step(h, f1[previous], f2[previous], f1[now], f2[now], schur, coupled, damped)
            _friction_response(schur, mass[previous], friction[:, i - 1], mass[now],
                               friction[:, i], mixed, response)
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
                states[j, a, i] = state[j, a]
            if i >= first:  # d theta_ddot = F1 d theta + F2 d theta_dot (eq. 21)
                for a in range(3):
                    value = 0.0
                    for b in range(3):
                        value += f1[now, a, b] * state[j, b] + f2[now, a, b] * (
                            state[j, 3 + b])
                        if j == 3:
                            value += mass[now, a, b] * friction[b, i]
                    accelerations[j, a, i] = value


@njit(cache=True, parallel=True, error_model="numpy")
def _second_order(theta, theta_dot, theta_ddot, time_step, first_slot, candidates, steps,
                  directions, geometry, landing_height, coupling, gravity_moment, joint_gains,
                  gravity):
    """The Hessian columns of `second_order.landing_expansions` (K, 4, 4), unsymmetrized,
    for the candidates listed (NaN for the others): per candidate, its first-order
    responses (the forward sweep); then, per candidate and copy, the 8 motions moved by
    +-steps_j times the response to p_j and their d x_l / d (theta(0), mu_c) by the adjoint
    with the nominal delta_i, all copies at once (a single candidate's share the threads);
    row j is the central difference of the moved gradients along p_j, 0 where
    directions[j] is False (its two copies are not swept)."""
    count, slots = theta.shape[1], theta.shape[2]
    listed, last = len(candidates), slots - 1
    pattern = np.empty((listed, 1, 3, 1, slots))  # the nominal delta_i (eqs 51-52)
    states, accelerations = np.zeros((listed, 4, 6, slots)), np.zeros((listed, 4, 3, slots))
    for iteration in prange(listed):
        c = balanced(iteration, listed)
        k = candidates[c]
        first = first_slot[k]
        for joint in range(3):
            for i in range(slots):
                pattern[c, 0, joint, 0, i] = _pattern_value(theta_dot[joint, k], first, last, i)
        _forward_candidate(theta[:, k], theta_dot[:, k], theta_ddot[:, k], pattern[c, 0, :, 0],
                           0.5 * time_step[k], first, coupling, gravity_moment, joint_gains,
                           gravity, states[c], accelerations[c])
    # copy m = 4 * sign + j: the motion moved by +steps_j (m < 4), then -steps_j
    moved_initial, moved_coulomb = np.zeros((listed, 8, 3)), np.zeros((listed, 8))
    for iteration in prange(8 * listed):
        c, m = divmod(balanced(iteration, 8 * listed), 8)
        j = m % 4
        if not directions[j]:
            continue
        k = candidates[c]
        moved = (np.empty((3, 1, slots)), np.empty((3, 1, slots)), np.empty((3, 1, slots)))
        for a in range(3):
            for i in range(slots):
                shift = (steps[j] * states[c, j, a, i], steps[j] * states[c, j, 3 + a, i],
                         steps[j] * accelerations[c, j, a, i])
                if m >= 4:
                    shift = (-shift[0], -shift[1], -shift[2])
                moved[0][a, 0, i] = theta[a, k, i] + shift[0]
                moved[1][a, 0, i] = theta_dot[a, k, i] + shift[1]
                moved[2][a, 0, i] = theta_ddot[a, k, i] + shift[2]
        gradient = np.empty((1, 6))
        _release_gradient(moved[0][:, 0, last], moved[1][:, 0, last], geometry, gravity,
                          landing_height, gradient[0])
        initial, coulomb = np.zeros((1, 3)), np.zeros((1, 1))
        _adjoint_candidate(0, moved[0], moved[1], moved[2], pattern[c], False, False,
                           0.5 * time_step[k], first_slot[k], gradient[0], coupling,
                           gravity_moment, joint_gains, gravity, initial, coulomb,
                           np.zeros((3, 0, 0)))
        moved_initial[c, m], moved_coulomb[c, m] = initial[0], coulomb[0, 0]
    hessians = np.full((count, 4, 4), np.nan)
    for c in range(listed):
        for j in range(4):
            for a in range(3):
                hessians[candidates[c], j, a] = (moved_initial[c, j, a]
                                                 - moved_initial[c, 4 + j, a]) / (2.0 * steps[j])
            hessians[candidates[c], j, 3] = (moved_coulomb[c, j]
                                             - moved_coulomb[c, 4 + j]) / (2.0 * steps[j])
    return hessians


def joint_arguments(arm: ArmModel) -> tuple:
    """The arm's dynamics as the sweeps take them: `arm_arguments` with its viscous
    frictions replaced by joint_gains (3, 3), [b + damping; stiffness; inertia] of its
    servo (`servo.loop_gains`; zeros in open loop): the closed loop's linearization."""
    coupling, gravity_moment, viscous, gravity = arm_arguments(arm)
    stiffness, damping, inertia = loop_gains(arm.servo, arm.torque_gain)
    return coupling, gravity_moment, np.stack([viscous + damping, stiffness, inertia]), gravity


def adjoint_sweep(arm: ArmModel, motion: ThrowMotion, patterns: np.ndarray,
                  gradient: np.ndarray, coulomb: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """d x_l / d theta(0) (K, 3) and d x_l / d p (K, P) of each feasible motion (NaN for
    the others: most of a free-flight grid) for P torque patterns (P, 3, K, Nmax) like
    delta_i, compiled; with `coulomb`, the Coulomb pattern's first (K, 1 + P)."""
    initial, sensitivities, _ = _run_adjoint(arm, motion, patterns, gradient, coulomb, False)
    return initial, sensitivities


def torque_sensitivity(arm: ArmModel, motion: ThrowMotion, gradient: np.ndarray) -> np.ndarray:
    """d x_l / d tau_i (3, K, Nmax) of each feasible motion (0 for the others and before a
    candidate's first sample), the adjoint's costate through B1_i, B2_i (eqs 53, 54): every
    torque pattern's d x_l / d p is then sum_i d x_l / d tau_i . pattern_i."""
    return _run_adjoint(arm, motion, np.empty((0, *motion.theta.shape)), gradient, False,
                        True)[2]


def _run_adjoint(arm: ArmModel, motion: ThrowMotion, patterns: np.ndarray, gradient: np.ndarray,
                 coulomb: bool, store_torque: bool) -> tuple:
    """`_adjoint_sweep` of each feasible motion."""
    candidates = feasible_candidates(motion)
    theta, theta_dot, theta_ddot, patterns, time_step, first_slot = motion_arguments(
        motion, patterns)
    return run_kernel(len(candidates) * motion.slot_count, _adjoint_sweep, theta, theta_dot,
                      theta_ddot, patterns, bool(coulomb), store_torque, time_step, first_slot,
                      np.ascontiguousarray(gradient), candidates, *joint_arguments(arm))


@njit(cache=True, parallel=True, error_model="numpy")
def _source_moments(theta, theta_dot, theta_ddot, torque, torque_sensitivity, first_slot,
                    candidates):
    """Sums over each listed candidate's samples of g_i = d x_l / d tau_i against what the
    model sources' torque patterns are linear in (`model_sensitivity`): per joint j,
    sum g_j tau_j, sum g_j and sum g_j theta_dot_j (K, 3); with G = cumulative(g) (the
    joints' sums of tau = S^T E), the pair sum G_a T_ak, sum G_a T'_ak (2, K, 3, 3) and the
    pair sum G_a cos a_a, sum G_a sin a_a (2, K, 3), T and T' the force terms of
    `arm._force_terms`. NaN for the others."""
    count, slots = theta.shape[1], theta.shape[2]
    by_torque, by_unit, by_rate = (np.full((count, 3), np.nan), np.full((count, 3), np.nan),
                                   np.full((count, 3), np.nan))
    by_force, by_gravity = np.full((2, count, 3, 3), np.nan), np.full((2, count, 3), np.nan)
    for iteration in prange(len(candidates)):
        k = candidates[balanced(iteration, len(candidates))]
        linear, unit, rate = np.zeros(3), np.zeros(3), np.zeros(3)
        force, weight = np.zeros((2, 3, 3)), np.zeros((2, 3))
        for i in range(first_slot[k], slots):
            g1, g2, g3 = (torque_sensitivity[0, k, i], torque_sensitivity[1, k, i],
                          torque_sensitivity[2, k, i])
            for j in range(3):
                g = torque_sensitivity[j, k, i]
                linear[j] += g * torque[j, k, i]
                unit[j] += g
                rate[j] += g * theta_dot[j, k, i]
            cumulative = (g1, g1 + g2, g1 + g2 + g3)
            a1 = theta[0, k, i]
            a2 = a1 + theta[1, k, i]
            a3 = a2 + theta[2, k, i]
            w1 = theta_dot[0, k, i]
            w2 = w1 + theta_dot[1, k, i]
            w3 = w2 + theta_dot[2, k, i]
            e1 = theta_ddot[0, k, i]
            e2 = e1 + theta_ddot[1, k, i]
            e3 = e2 + theta_ddot[2, k, i]
            s1, c1 = sincos(a1)
            s2, c2 = sincos(a2)
            s3, c3 = sincos(a3)
            c12, c13, c23, s12, s13, s23 = angle_differences(s1, c1, s2, c2, s3, c3)
            # T_jk = sin(a_j - a_k) w_k^2 + cos(a_j - a_k) e_k
            terms = (e1, s12 * w2 * w2 + c12 * e2, s13 * w3 * w3 + c13 * e3,
                     -s12 * w1 * w1 + c12 * e1, e2, s23 * w3 * w3 + c23 * e3,
                     -s13 * w1 * w1 + c13 * e1, -s23 * w2 * w2 + c23 * e2, e3)
            # T'_jk = sin(a_j - a_k) e_k - cos(a_j - a_k) w_k^2
            sine_terms = (-w1 * w1, s12 * e2 - c12 * w2 * w2, s13 * e3 - c13 * w3 * w3,
                          -s12 * e1 - c12 * w1 * w1, -w2 * w2, s23 * e3 - c23 * w3 * w3,
                          -s13 * e1 - c13 * w1 * w1, -s23 * e2 - c23 * w2 * w2, -w3 * w3)
            cosines, sines = (c1, c2, c3), (s1, s2, s3)
            for a in range(3):
                weight[0, a] += cumulative[a] * cosines[a]
                weight[1, a] += cumulative[a] * sines[a]
                for b in range(3):
                    force[0, a, b] += cumulative[a] * terms[3 * a + b]
                    force[1, a, b] += cumulative[a] * sine_terms[3 * a + b]
        by_torque[k], by_unit[k], by_rate[k] = linear, unit, rate
        by_force[:, k], by_gravity[:, k] = force, weight
    return by_torque, by_unit, by_rate, by_force, by_gravity


def source_moments(motion: ThrowMotion, torque_sensitivity: np.ndarray) -> tuple:
    """`_source_moments` of each feasible motion, compiled."""
    candidates = feasible_candidates(motion)
    theta, theta_dot, theta_ddot, torque, _, first_slot = motion_arguments(motion,
                                                                            motion.torque)
    return run_kernel(len(candidates) * motion.slot_count, _source_moments, theta, theta_dot,
                      theta_ddot, torque, torque_sensitivity, first_slot, candidates)


def release_gradients(arm: ArmModel, motion: ThrowMotion,
                      landing_height: float) -> tuple[np.ndarray, np.ndarray]:
    """The predicted landing (K,) and d x_l / d q_N (K, 6) of each motion, compiled."""
    return _release_gradients(*_release_joints(motion), arm.geometry, float(arm.gravity),
                              float(landing_height))


def forward_sweep(arm: ArmModel, motion: ThrowMotion,
                  delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-order responses of each motion (see `_forward_sweep`), compiled."""
    return run_kernel(motion.theta[0].size, _forward_sweep, *motion_arguments(motion, delta),
                      *joint_arguments(arm))


_braking_path = njit(cache=True, error_model="numpy")(braking_path)
_quintic = njit(cache=True, error_model="numpy")(quintic_rest_to_state)


@njit(cache=True, error_model="numpy")
def _delayed_landings(delays, start_theta, end_pose, end_velocity, duration, release_theta,
                      release_theta_dot, release_theta_ddot, braking_duration, braking_travel,
                      geometry, gravity, landing_height):
    """x_l of the ball let go at t_r + delay (D,), from the end-effector's planned state
    then: on the quintic (eq. 11) before the release, on the braking path after it (the
    scalar form of `ballistics.landing_x` of `follow_through.nominal_release_state`)."""
    cos, sin, rates = np.empty(3), np.empty(3), np.empty(3)
    start_x, start_y, _, _ = _tip_state(start_theta, np.zeros(3), geometry, cos, sin, rates)
    start = np.array([start_x, start_y, start_theta.sum() - 0.5 * np.pi])  # [x, y, phi]
    early = (duration + np.minimum(delays, 0.0)) / duration
    pose, pose_rate, _ = _quintic(start.reshape(3, 1), end_pose.reshape(3, 1),
                                  end_velocity.reshape(3, 1), duration, early.reshape(1, -1))
    theta, theta_dot, _ = _braking_path(release_theta, release_theta_dot, release_theta_ddot,
                                        braking_duration,
                                        np.maximum(delays, 0.0) / braking_duration,
                                        braking_travel)
    landings = np.empty(len(delays))
    for d in range(len(delays)):
        x, y, x_dot, y_dot = pose[0, d], pose[1, d], pose_rate[0, d], pose_rate[1, d]
        if delays[d] > 0:  # on the braking path
            x, y, x_dot, y_dot = _tip_state(theta[:, d], theta_dot[:, d], geometry, cos, sin,
                                            rates)
        landings[d] = _landing_partials(x, y, x_dot, y_dot, gravity, landing_height)[0]
    return landings


def delayed_landings(arm: ArmModel, motion: ThrowMotion, braking: FollowThrough,
                     delays: np.ndarray, landing_height: float) -> np.ndarray:
    """`_delayed_landings` of candidate 0 of a motion (K = 1) with its follow-through,
    compiled; ValueError for a delay outside the motion and the braking."""
    delays = np.ascontiguousarray(delays, dtype=float)
    release = motion.release
    duration = float(release.time[0])
    if delays.size and (delays.min() < -duration or delays.max() > braking.duration):
        raise ValueError(f"release delays must be within [{-duration:g}, {braking.duration:g}] s")
    return _delayed_landings(
        delays, np.ascontiguousarray(motion.theta[:, 0, int(motion.first_slot[0])]),
        np.array([release.position[0, 0], release.position[1, 0], release.orientation[0]]),
        np.array([release.velocity[0, 0], release.velocity[1, 0], 0.0]), duration,
        *(np.ascontiguousarray(values[:, 0, -1])
          for values in (motion.theta, motion.theta_dot, motion.theta_ddot)),
        float(braking.duration), float(braking.travel), arm.geometry, float(arm.gravity),
        float(landing_height))


def second_order(arm: ArmModel, motion: ThrowMotion, steps: np.ndarray, landing_height: float,
                 directions: np.ndarray) -> np.ndarray:
    """`_second_order` of each feasible motion, compiled."""
    candidates = feasible_candidates(motion)
    theta, theta_dot, theta_ddot, _, time_step, first_slot = motion_arguments(
        motion, np.empty(0))
    directions = np.asarray(directions, dtype=np.bool_)
    # the thread count as for all four directions (9 sweeps a throw), whatever directions
    # asks: with fewer, a thread's share is smaller, and the choice stays the measured one
    return run_kernel(9 * len(candidates) * motion.slot_count, _second_order, theta,
                      theta_dot, theta_ddot, time_step, first_slot, candidates,
                      np.asarray(steps, dtype=float), directions, arm.geometry,
                      float(landing_height), *joint_arguments(arm))


def _release_joints(motion: ThrowMotion) -> tuple[np.ndarray, np.ndarray]:
    """theta and theta_dot at the release (3, K), contiguous, as the kernels take them."""
    return (np.ascontiguousarray(motion.theta[:, :, -1]),
            np.ascontiguousarray(motion.theta_dot[:, :, -1]))


def feasible_candidates(motion: ThrowMotion) -> np.ndarray:
    """The indices of the feasible motions (ndarray.nonzero: a fifth of np.flatnonzero's
    call cost, which counts for the few throws a search evaluates at a time)."""
    return motion.feasible.nonzero()[0]


def motion_arguments(motion: ThrowMotion, delta: np.ndarray) -> tuple:
    """A motion's arrays as the compiled sweeps take them."""
    return (*(np.ascontiguousarray(values, dtype=float)
              for values in (motion.theta, motion.theta_dot, motion.theta_ddot, delta)),
            np.ascontiguousarray(motion.time_step, dtype=float),
            motion.first_slot.astype(np.int64))


def compile_ahead() -> None:
    """Compile the sweeps for the planner's argument types, or load them from numba's cache."""
    motion = np.zeros((3, 1, 3))
    zeros, geometry = np.zeros(3), np.zeros(5)
    dynamics = joint_arguments(ArmModel())
    first, step = np.zeros(1, dtype=np.int64), np.full(1, 1e-3)
    for store_torque in (False, True):
        _adjoint_sweep(motion, motion, motion, motion[None], True, store_torque, step, first,
                       np.zeros((1, 6)), np.zeros(1, dtype=np.int64), *dynamics)
    _source_moments(motion, motion, motion, motion, motion, first, np.zeros(1, dtype=np.int64))
    _forward_sweep(motion, motion, motion, motion, step, first, *dynamics)
    _release_gradients(np.zeros((3, 1)), np.zeros((3, 1)), geometry, 9.81, 0.0)
    _release_length_terms(np.zeros((3, 1)), np.zeros((3, 1)), geometry, 9.81, 0.0)
    _release_delay_slopes(np.zeros((2, 1)), np.zeros((2, 1)), 9.81, 0.0)
    _second_order(motion, motion, motion, step, first, np.zeros(1, dtype=np.int64),
                  np.ones(4), np.ones(4, dtype=np.bool_), geometry, 0.0, *dynamics)
    _delayed_landings(np.zeros(1), zeros, zeros, zeros, 1.0, zeros, zeros, zeros, 1.0, 1.0,
                      geometry, 9.81, 0.0)


if __name__ == "__main__":
    compile_ahead()
