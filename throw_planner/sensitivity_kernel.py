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
from throw_planner.compiled import arm_arguments, balanced, inverse3, sincos, threads_for
from throw_planner.motion import ThrowMotion


@njit(cache=True, inline="always", error_model="numpy")
def _joint_space(x, out):
    """out = S^T x S: out[j, k] = sum over a >= j, b >= k of x[a, b]."""
    for j in range(2, -1, -1):
        for k in range(2, -1, -1):
            value = x[j, k]
            if j < 2:
                value += out[j + 1, k]
            if k < 2:
                value += out[j, k + 1]
            if j < 2 and k < 2:
                value -= out[j + 1, k + 1]
            out[j, k] = value


@njit(cache=True, inline="always", error_model="numpy")
def linearization(theta, theta_dot, theta_ddot, coupling, gravity_moment, viscous, gravity,
                  f1, f2, mass_inverse, work):
    """F1, F2 and M^-1 (eqs 21, 22) at one sample: F = -M^-1 d tau/d(theta, theta_dot).

    theta, theta_dot, theta_ddot are (3,); f1, f2, mass_inverse (3, 3) receive the
    result; work is (6, 3, 3) scratch.
    """
    alpha, alpha_dot, alpha_ddot = work[4, 0], work[4, 1], work[4, 2]
    alpha[0], alpha_dot[0], alpha_ddot[0] = theta[0], theta_dot[0], theta_ddot[0]
    for j in range(1, 3):
        alpha[j] = alpha[j - 1] + theta[j]
        alpha_dot[j] = alpha_dot[j - 1] + theta_dot[j]
        alpha_ddot[j] = alpha_ddot[j - 1] + theta_ddot[j]
    absolute_mass, d_alpha, d_alpha_dot, joint = work[0], work[1], work[2], work[3]
    cos, sin = work[5, 0], work[5, 1]
    for j in range(3):
        sin[j], cos[j] = sincos(alpha[j])
    for j in range(3):
        diagonal = -gravity * gravity_moment[j] * sin[j]
        for k in range(3):
            cos_diff = cos[j] * cos[k] + sin[j] * sin[k]  # cos(a_j - a_k)
            sin_diff = sin[j] * cos[k] - cos[j] * sin[k]  # sin(a_j - a_k)
            absolute_mass[j, k] = coupling[j, k] * cos_diff  # M_jk in absolute angles
            cross = coupling[j, k] * (sin_diff * alpha_ddot[k] - cos_diff * alpha_dot[k] ** 2)
            d_alpha[j, k] = cross
            diagonal -= cross
            d_alpha_dot[j, k] = 2.0 * coupling[j, k] * sin_diff * alpha_dot[k]
        d_alpha[j, j] += diagonal
    _joint_space(absolute_mass, joint)
    inverse3(joint, mass_inverse)
    _joint_space(d_alpha, absolute_mass)  # d tau / d theta
    _joint_space(d_alpha_dot, joint)  # d tau / d theta_dot, without the viscous term
    for j in range(3):
        joint[j, j] += viscous[j]
    for a in range(3):
        for b in range(3):
            f1[a, b] = 0.0
            f2[a, b] = 0.0
            for c in range(3):
                f1[a, b] -= mass_inverse[a, c] * absolute_mass[c, b]
                f2[a, b] -= mass_inverse[a, c] * joint[c, b]


@njit(cache=True, inline="always", error_model="numpy")
def _schur(h, f1_next, f2_next, schur, work):
    """S = (I - h F2_{i+1} - h^2 F1_{i+1})^-1 of the trapezoidal step (eq. 27)."""
    for a in range(3):
        for b in range(3):
            eye = 1.0 if a == b else 0.0
            work[a, b] = eye - h * f2_next[a, b] - h * h * f1_next[a, b]
    inverse3(work, schur)


@njit(cache=True, inline="always", error_model="numpy")
def _step(h, f1_now, f2_now, f1_next, f2_next, schur, coupled, damped, work):
    """S, U, W of the trapezoidal step (see `sensitivity._Transitions`, eqs 26-28)."""
    _schur(h, f1_next, f2_next, schur, work)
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
    """Per-candidate scratch of the sweeps: linearization work, F1, F2 and M^-1 of two
    samples, S, U, W, a 3x3 and three 3-vectors."""
    return (np.empty((6, 3, 3)), np.empty((2, 3, 3)), np.empty((2, 3, 3)), np.empty((2, 3, 3)),
            np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)),
            np.empty(3), np.empty(3), np.empty(3))


@njit(cache=True, parallel=True, error_model="numpy")
def _adjoint_sweep(theta, theta_dot, theta_ddot, patterns, time_step, first_slot, gradient,
                  candidates, coupling, gravity_moment, viscous, gravity):
    """d x_l / d theta(0) (K, 3) and the torque patterns' d x_l / d p (K, P) (eqs 47-54,
    the Coulomb pattern or any other) by one adjoint sweep of eq. 25, of the candidates
    listed (NaN for the others).

    Motion arrays are (3, K, Nmax) with candidate k's samples from first_slot[k];
    patterns are P of them like delta_i (P, 3, K, Nmax); gradient is d x_l / d q_N (K, 6).
    """
    count, slots = theta.shape[1], theta.shape[2]
    pattern_count = patterns.shape[0]
    initial = np.full((count, 3), np.nan)
    coulomb = np.full((count, pattern_count), np.nan)
    for iteration in prange(len(candidates)):
        k = candidates[balanced(iteration, len(candidates))]
        h = 0.5 * time_step[k]
        work, f1, f2, mass, schur, _, _, scratch, _, mixed, torque = _buffers()
        top = gradient[k, :3].copy()  # lambda_{i+1}, d x_l / d theta part
        bottom = gradient[k, 3:].copy()  # d x_l / d theta_dot part
        total = np.zeros(pattern_count)
        last = slots - 1
        linearization(theta[:, k, last], theta_dot[:, k, last], theta_ddot[:, k, last],
                      coupling, gravity_moment, viscous, gravity, f1[last % 2], f2[last % 2],
                      mass[last % 2], work)
        for i in range(last - 1, first_slot[k] - 1, -1):
            now, following = i % 2, (i + 1) % 2
            linearization(theta[:, k, i], theta_dot[:, k, i], theta_ddot[:, k, i], coupling,
                          gravity_moment, viscous, gravity, f1[now], f2[now], mass[now], work)
            _schur(h, f1[following], f2[following], schur, scratch)
            # lambda_{i+1} h [h s; s] (eqs 53, 54), then lambda_i = lambda_{i+1} A_i (eq. 26):
            # A_i = [[I + h^2 U, h (I + W)], [h U, W]]. With m = h top + bottom, every term
            # is m^T S times a matrix (U = S (F1_i + F1_{i+1}), W = S (I + h F2_i +
            # h^2 F1_{i+1}), s = S torque): v = S^T m once, no 3x3 products.
            for c in range(3):
                mixed[c] = 0.0
                for a in range(3):
                    mixed[c] += (h * top[a] + bottom[a]) * schur[a, c]  # v
            for p in range(pattern_count):
                _friction_torque(mass[now], patterns[p, :, k, i], mass[following],
                                 patterns[p, :, k, i + 1], torque)
                for c in range(3):
                    total[p] += h * mixed[c] * torque[c]
            for b in range(3):
                new_top, new_bottom = top[b], h * top[b]
                for c in range(3):
                    eye = 1.0 if c == b else 0.0
                    new_top += h * mixed[c] * (f1[now, c, b] + f1[following, c, b])
                    new_bottom += mixed[c] * (eye + h * f2[now, c, b]
                                              + h * h * f1[following, c, b])
                scratch[0, b], scratch[1, b] = new_top, new_bottom
            for b in range(3):
                top[b], bottom[b] = scratch[0, b], scratch[1, b]
        initial[k] = top
        coulomb[k] = total
    return initial, coulomb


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
        work, f1, f2, mass, schur, coupled, damped, scratch, response, mixed, _ = _buffers()
        first = first_slot[k]
        state = np.zeros((4, 6))
        for j in range(3):
            state[j, j] = 1.0
        linearization(theta[:, k, first], theta_dot[:, k, first], theta_ddot[:, k, first],
                      coupling, gravity_moment, viscous, gravity, f1[first % 2],
                      f2[first % 2], mass[first % 2], work)
        for i in range(slots):
            now = i % 2
            if i > first:
                previous = (i - 1) % 2
                linearization(theta[:, k, i], theta_dot[:, k, i], theta_ddot[:, k, i],
                              coupling, gravity_moment, viscous, gravity, f1[now], f2[now],
                              mass[now], work)
                _step(h, f1[previous], f2[previous], f1[now], f2[now], schur, coupled,
                      damped, scratch)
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
                  gradient: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d x_l / d theta(0) (K, 3) and d x_l / d p (K, P) of each feasible motion (NaN for
    the others: most of a free-flight grid) for P torque patterns (P, 3, K, Nmax) like
    delta_i, compiled."""
    candidates = np.flatnonzero(motion.feasible)
    with threads_for(len(candidates) * motion.slot_count):
        return _adjoint_sweep(*motion_arguments(motion, patterns),
                              np.ascontiguousarray(gradient), candidates, *arm_arguments(arm))


def forward_sweep(arm: ArmModel, motion: ThrowMotion,
                  delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-order responses of each motion (see `_forward_sweep`), compiled."""
    with threads_for(motion.theta[0].size):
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
    _adjoint_sweep(motion, motion, motion, motion[None], step, first, np.zeros((1, 6)),
                   np.zeros(1, dtype=np.int64), eye, zeros, zeros, 9.81)
    _forward_sweep(motion, motion, motion, motion, step, first, eye, zeros, zeros, 9.81)


if __name__ == "__main__":
    compile_ahead()
