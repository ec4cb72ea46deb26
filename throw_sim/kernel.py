"""Compiled RK4 of the arm for batches of trials (numba).

The plant integrates thousands of short trials; per-trial numpy calls would cost
more than the arithmetic. This kernel evaluates the same equations as
`ArmModel.forward_dynamics` (absolute-angle couplings P, Q, gravity moments w, u,
viscous b) in scalar form, LANES trials side by side: every trial of a block takes the same
steps under the same torques, so the loops over a block's lanes have no branches or
calls (`sincos` instead of libm) and compile to SIMD. The tests check the kernel
equals the numpy model.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from throw_planner.model.arm import ArmModel
from throw_planner.model.compiled import (
    angle_differences,
    arm_arguments,
    joint_space,
    rotated_couplings,
    sincos,
)
from throw_planner.model.servo import feedback_torque, reference_state

LANES = 64  # trials of one block: 4 AVX2 lanes x 16, the block's state in L1 cache


@njit(cache=True, inline="always", error_model="numpy")
def acceleration(theta, omega, torque, feedback, coulomb, coupling, gravity_moment, viscous,
                 gravity, out):
    """theta_ddot = M^-1 (tau + f - mu_c sign(theta_dot) - C - K - b theta_dot) into out.

    theta, omega, feedback and out are (3, L): one trial per column, all under torque (3,)
    plus each one's servo feedback f; coulomb (3, L) is each trial's mu_c per joint.
    """
    # inertia in absolute angles, symmetric: diagonal, and A_jk off it
    m11, m22, m33 = coupling[0, 0, 0], coupling[0, 1, 1], coupling[0, 2, 2]
    g1, g2, g3 = (gravity * gravity_moment[0, 0], gravity * gravity_moment[0, 1],
                  gravity * gravity_moment[0, 2])
    h1, h2, h3 = (gravity * gravity_moment[1, 0], gravity * gravity_moment[1, 1],
                  gravity * gravity_moment[1, 2])
    theta1, theta2, theta3 = theta[0], theta[1], theta[2]
    omega1, omega2, omega3 = omega[0], omega[1], omega[2]
    out1, out2, out3 = out[0], out[1], out[2]
    mu1, mu2, mu3 = coulomb[0], coulomb[1], coulomb[2]
    f1, f2, f3 = feedback[0], feedback[1], feedback[2]
    for k in range(theta.shape[1]):
        a1 = theta1[k]
        a2 = a1 + theta2[k]
        a3 = a2 + theta3[k]
        w1 = omega1[k]
        w2 = w1 + omega2[k]
        w3 = w2 + omega3[k]
        s1, c1 = sincos(a1)
        s2, c2 = sincos(a2)
        s3, c3 = sincos(a3)
        c12, c13, c23, s12, s13, s23 = angle_differences(s1, c1, s2, c2, s3, c3)
        m12, m13, m23, b12, b13, b23 = rotated_couplings(
            coupling, c12, c13, c23, s12, s13, s23)
        # generalized bias force in absolute angles: centrifugal + gravity
        e1 = b12 * w2 * w2 + b13 * w3 * w3 + g1 * c1 - h1 * s1
        e2 = -b12 * w1 * w1 + b23 * w3 * w3 + g2 * c2 - h2 * s2
        e3 = -b13 * w1 * w1 - b23 * w2 * w2 + g3 * c3 - h3 * s3
        # joint space: M_theta = S^T M S (symmetric), bias = S^T E + b theta_dot
        k11, k12, k13, _, k22, k23, _, _, k33 = joint_space(
            (m11, m12, m13, m12, m22, m23, m13, m23, m33))
        v1, v2, v3 = omega1[k], omega2[k], omega3[k]
        r1 = (torque[0] + f1[k] - mu1[k] * ((v1 > 0.0) - (v1 < 0.0)) - (e1 + e2 + e3)
              - viscous[0] * v1)
        r2 = torque[1] + f2[k] - mu2[k] * ((v2 > 0.0) - (v2 < 0.0)) - (e2 + e3) - viscous[1] * v2
        r3 = torque[2] + f3[k] - mu3[k] * ((v3 > 0.0) - (v3 < 0.0)) - e3 - viscous[2] * v3
        # symmetric 3x3 solve by the adjugate: its 6 cofactors (compiled.inverse9's 9
        # make the Monte-Carlo measurably slower)
        d11 = k22 * k33 - k23 * k23
        d12 = k13 * k23 - k12 * k33
        d13 = k12 * k23 - k13 * k22
        d22 = k11 * k33 - k13 * k13
        d23 = k12 * k13 - k11 * k23
        d33 = k11 * k22 - k12 * k12
        det = k11 * d11 + k12 * d12 + k13 * d13
        out1[k] = (d11 * r1 + d12 * r2 + d13 * r3) / det
        out2[k] = (d12 * r1 + d22 * r2 + d23 * r3) / det
        out3[k] = (d13 * r1 + d23 * r2 + d33 * r3) / det


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_step(theta, omega, h, taus, feedback, mu, coupling, gravity_moment, viscous, gravity,
              scratch):
    """One classical RK4 step of length h in place, every lane, under the torques taus
    (3, 3) at the step's start, middle and end, the feedback (3, L) held; scratch is
    (5, 3, L). The four stages are one loop: numba copies an inlined function's IR into
    every call site, and one `acceleration` instead of four halves the kernel's compile."""
    stage_theta, stage_omega, stage_acceleration = scratch[0], scratch[1], scratch[2]
    omega_sum, acceleration_sum = scratch[3], scratch[4]
    lanes = theta.shape[1]
    for j in range(3):
        for k in range(lanes):
            stage_theta[j, k], stage_omega[j, k] = theta[j, k], omega[j, k]
            omega_sum[j, k], acceleration_sum[j, k] = 0.0, 0.0
    for stage in range(4):
        acceleration(stage_theta, stage_omega, taus[(stage + 1) // 2], feedback, mu, coupling,
                     gravity_moment, viscous, gravity, stage_acceleration)
        if stage == 3:
            break
        weight = 1.0 if stage == 0 else 2.0
        step = h if stage == 2 else 0.5 * h
        for j in range(3):  # the slopes' weighted sums, and the next stage's state
            for k in range(lanes):
                omega_sum[j, k] += weight * stage_omega[j, k]
                acceleration_sum[j, k] += weight * stage_acceleration[j, k]
                stage_theta[j, k] = theta[j, k] + step * stage_omega[j, k]
                stage_omega[j, k] = omega[j, k] + step * stage_acceleration[j, k]
    for j in range(3):
        for k in range(lanes):
            theta[j, k] += h / 6.0 * (omega_sum[j, k] + stage_omega[j, k])
            omega[j, k] += h / 6.0 * (acceleration_sum[j, k] + stage_acceleration[j, k])


_reference_state = njit(cache=True, inline="always", error_model="numpy")(reference_state)
_feedback_torque = njit(cache=True, inline="always", error_model="numpy")(feedback_torque)


@njit(cache=True, inline="always", error_model="numpy")
def _servo_update(theta, omega, servo, i, s, time_step):
    """The servo's command update at the fraction s of sample interval i, for every lane
    with a tick of its clock since its last check: the feedback it holds from then on."""
    reference, command, gains, period, feedback, clock = servo
    now = (i + s) * time_step
    tolerance = 1e-9 * time_step
    position, velocity = np.empty(3), np.empty(3)
    for j in range(3):
        position[j], velocity[j] = _reference_state(
            reference[i, 0, j], reference[i, 1, j], reference[i + 1, 0, j],
            reference[i + 1, 1, j], time_step, s)
    for k in range(theta.shape[1]):
        if np.floor((now + tolerance) / period) > np.floor((clock[k] + tolerance) / period):
            for j in range(3):
                plan = command[i, j] + s * (command[i + 1, j] - command[i, j])
                feedback[j, k] = _feedback_torque(
                    plan, position[j] - theta[j, k], velocity[j] - omega[j, k], gains[0, j],
                    gains[1, j], gains[2, j], gains[3, j])
        clock[k] = now


@njit(cache=True, inline="always", error_model="numpy")
def _integrate_span(theta, omega, torque, i, start, end, time_step, substeps, servo, mu,
                    coupling, gravity_moment, viscous, gravity, taus, scratch):
    """RK4 over the fraction [start, end] of sample interval i in `substeps` steps, torques
    linear between samples i and i + 1; the servo (see `integrate`) updates at a step's
    start when its clock ticked."""
    h = (end - start) * time_step / substeps
    tau0, tau_half, tau1 = taus[0], taus[1], taus[2]
    for sub in range(substeps):
        s_now = start + (end - start) * sub / substeps
        s_next = start + (end - start) * (sub + 1) / substeps
        for j in range(3):
            slope = torque[i + 1, j] - torque[i, j]
            tau0[j] = torque[i, j] + slope * s_now
            tau1[j] = torque[i, j] + slope * s_next
            tau_half[j] = 0.5 * (tau0[j] + tau1[j])
        if servo[3] > 0.0:
            _servo_update(theta, omega, servo, i, s_now, time_step)
        _rk4_step(theta, omega, h, taus, servo[4], mu, coupling, gravity_moment, viscous,
                  gravity, scratch)


@njit(cache=True, error_model="numpy")
def _integrate_apart(theta, omega, torque, i, start, end, time_step, substeps, servo, mu,
                     coupling, gravity_moment, viscous, gravity, taus, scratch):
    """`_integrate_span` compiled once, not inlined, for the release's lanes and the
    recorded follow-through (inlined where every trial runs: the block before release)."""
    _integrate_span(theta, omega, torque, i, start, end, time_step, substeps, servo, mu,
                    coupling, gravity_moment, viscous, gravity, taus, scratch)


@njit(cache=True, inline="always", error_model="numpy")
def _release_sample(release_time, time_step, samples):
    """The sample a release falls after and the fraction of its interval it lies in."""
    position = release_time / time_step  # in samples
    base = min(int(np.floor(position + 1e-9)), samples - 1)
    fraction = max(0.0, min(position - base, 1.0)) if base < samples - 1 else 0.0
    return base, (0.0 if fraction < 1e-9 else fraction)


@njit(cache=True, parallel=True, error_model="numpy")
def integrate(theta0, torque, time_step, substeps, coulomb, release_time, coupling,
              gravity_moment, viscous, gravity, released_coupling, released_gravity_moment,
              command, reference, gains, period, history):
    """Classical RK4 of every trial from rest at theta0 (K, 3) under torques (N, 3),
    with Coulomb friction coulomb (3, K) per joint and trial.

    Torques are linearly interpolated between samples; `substeps` RK4 steps per sample
    interval. With period > 0 a servo adds to them, per trial, feedback updated at the
    first step start on or after each multiple of period [s] and held until the next
    (`servo.feedback_torque` of the plan's command (N, 3), its reference (N, 2, 3) of
    theta and theta_dot and gains (4, 3) of kp, kd, limit and actuator gain 1 + k).
    Returns theta and theta_dot at each trial's release_time (K,) [s], within
    the program (a time between samples is reached by a shorter last interval), each
    (K, 3); when history has shape (N, 2, 3, K) it receives every sample's state (else
    pass (0, 2, 3, K)), and the trials run to the program's end, after each one's release
    with the released arm's couplings and gravity moments (the payload gone with the ball).
    """
    trials = theta0.shape[0]
    samples = torque.shape[0]
    release_theta = np.empty((trials, 3))
    release_omega = np.empty((trials, 3))
    record = history.shape[0] == samples
    for block in prange((trials + LANES - 1) // LANES):
        first = block * LANES
        lanes = min(LANES, trials - first)
        theta, omega = np.empty((3, lanes)), np.zeros((3, lanes))
        # after a lane's release (recording only): its state on the released arm
        free_theta, free_omega = np.zeros((3, lanes)), np.zeros((3, lanes))
        mu = coulomb[:, first:first + lanes].copy()
        bases, fractions = np.empty(lanes, dtype=np.int64), np.empty(lanes)
        for k in range(lanes):
            for j in range(3):
                theta[j, k] = theta0[first + k, j]
            bases[k], fractions[k] = _release_sample(release_time[first + k], time_step,
                                                     samples)
        first_release, last_release = bases.min(), bases.max()
        last = samples - 1 if record else last_release
        scratch, taus = np.empty((5, 3, lanes)), np.empty((3, 3))
        # each track's servo: its held feedback (3, L) and the time of its last update
        # check (L,), before the first step a period before 0 (a tick at t = 0)
        servo = (reference, command, gains, period, np.zeros((3, lanes)),
                 np.full(lanes, -period))
        free_servo = (reference, command, gains, period, np.zeros((3, lanes)),
                      np.full(lanes, -period))
        # one lane's release within its interval, which the others do not share
        alone_theta, alone_omega = np.empty((3, 1)), np.empty((3, 1))
        alone_mu, alone_scratch = np.empty((3, 1)), np.empty((5, 3, 1))
        alone = (reference, command, gains, period, np.empty((3, 1)), np.empty(1))
        pending = np.empty((3, 3, lanes))  # theta, theta_dot, feedback after the interval
        pending_clock = np.empty(lanes)
        for i in range(last + 1):
            if record:
                for j in range(3):
                    for k in range(lanes):
                        released = i > bases[k]
                        history[i, 0, j, first + k] = free_theta[j, k] if released else theta[j, k]
                        history[i, 1, j, first + k] = free_omega[j, k] if released else omega[j, k]
            for k in range(lanes):
                if bases[k] != i:
                    continue
                for j in range(3):
                    alone_theta[j, 0], alone_omega[j, 0] = theta[j, k], omega[j, k]
                    alone_mu[j, 0], alone[4][j, 0] = mu[j, k], servo[4][j, k]
                alone[5][0] = servo[5][k]
                fraction = fractions[k]
                if fraction > 0.0:
                    _integrate_apart(alone_theta, alone_omega, torque, i, 0.0, fraction,
                                     time_step, substeps, alone, alone_mu, coupling,
                                     gravity_moment, viscous, gravity, taus, alone_scratch)
                for j in range(3):
                    release_theta[first + k, j] = alone_theta[j, 0]
                    release_omega[first + k, j] = alone_omega[j, 0]
                if record and i < last:  # the rest of the interval without the payload
                    _integrate_apart(alone_theta, alone_omega, torque, i, fraction, 1.0,
                                     time_step, substeps, alone, alone_mu, released_coupling,
                                     released_gravity_moment, viscous, gravity, taus,
                                     alone_scratch)
                    for j in range(3):
                        pending[0, j, k], pending[1, j, k] = alone_theta[j, 0], alone_omega[j, 0]
                        pending[2, j, k] = alone[4][j, 0]
                    pending_clock[k] = alone[5][0]
            if i == last:
                break
            if i <= last_release:
                _integrate_span(theta, omega, torque, i, 0.0, 1.0, time_step, substeps, servo,
                                mu, coupling, gravity_moment, viscous, gravity, taus, scratch)
            if record and i >= first_release:
                if i > first_release:
                    _integrate_apart(free_theta, free_omega, torque, i, 0.0, 1.0, time_step,
                                     substeps, free_servo, mu, released_coupling,
                                     released_gravity_moment, viscous, gravity, taus, scratch)
                for k in range(lanes):
                    if bases[k] == i:
                        for j in range(3):
                            free_theta[j, k], free_omega[j, k] = pending[0, j, k], pending[1, j, k]
                            free_servo[4][j, k] = pending[2, j, k]
                        free_servo[5][k] = pending_clock[k]
    return release_theta, release_omega


def compile_ahead() -> None:
    """Compile the kernel for the plant's argument types, or load it from numba's cache."""
    arm = arm_arguments(ArmModel())
    integrate(np.zeros((1, 3)), np.zeros((3, 3)), 1e-3, 1, np.zeros((3, 1)), np.full(1, 2e-3),
              *arm, *arm[:2], np.zeros((3, 3)), np.zeros((3, 2, 3)), np.zeros((4, 3)), 1e-3,
              np.empty((0, 2, 3, 1)))


if __name__ == "__main__":
    compile_ahead()
