"""Compiled RK4 of the arm for batches of trials (numba).

The plant integrates thousands of short trials; per-trial numpy calls would cost
more than the arithmetic. This kernel evaluates the same equations as
`ArmModel.forward_dynamics` (absolute-angle coupling P, gravity moments w, viscous
b) in scalar form, one trial per loop iteration; the tests check both agree.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always", error_model="numpy")
def acceleration(theta, omega, torque, coulomb, coupling, gravity_moment, viscous, gravity,
                 out):
    """theta_ddot = M^-1 (tau - mu_c sign(theta_dot) - C - K - b theta_dot) into out (3,)."""
    a1 = theta[0]
    a2 = a1 + theta[1]
    a3 = a2 + theta[2]
    w1 = omega[0]
    w2 = w1 + omega[1]
    w3 = w2 + omega[2]
    c1, s1, c2, s2, c3, s3 = np.cos(a1), np.sin(a1), np.cos(a2), np.sin(a2), np.cos(a3), np.sin(a3)
    c12, c13, c23 = c1 * c2 + s1 * s2, c1 * c3 + s1 * s3, c2 * c3 + s2 * s3  # cos(a_j - a_k)
    s12, s13, s23 = s1 * c2 - c1 * s2, s1 * c3 - c1 * s3, s2 * c3 - c2 * s3  # sin(a_j - a_k)
    p = coupling
    # inertia in absolute angles, symmetric
    m11, m22, m33 = p[0, 0], p[1, 1], p[2, 2]
    m12, m13, m23 = p[0, 1] * c12, p[0, 2] * c13, p[1, 2] * c23
    # generalized bias force in absolute angles: centrifugal + gravity
    e1 = p[0, 1] * s12 * w2 * w2 + p[0, 2] * s13 * w3 * w3 + gravity * gravity_moment[0] * c1
    e2 = -p[0, 1] * s12 * w1 * w1 + p[1, 2] * s23 * w3 * w3 + gravity * gravity_moment[1] * c2
    e3 = -p[0, 2] * s13 * w1 * w1 - p[1, 2] * s23 * w2 * w2 + gravity * gravity_moment[2] * c3
    # joint space: M_theta = S^T M S, bias = S^T E + b theta_dot
    r3 = (m13, m23, m33)
    r23 = (m12 + m13, m22 + m23, m23 + m33)
    r123 = (m11 + m12 + m13, m12 + m22 + m23, m13 + m23 + m33)
    k33 = r3[2]
    k23 = r23[2]
    k22 = r23[1] + r23[2]
    k13 = r123[2]
    k12 = r123[1] + r123[2]
    k11 = r123[0] + r123[1] + r123[2]
    rhs = np.empty(3)
    bias = (e1 + e2 + e3, e2 + e3, e3)
    for j in range(3):
        rhs[j] = torque[j] - coulomb * np.sign(omega[j]) - bias[j] - viscous[j] * omega[j]
    # symmetric 3x3 solve by the adjugate
    d11 = k22 * k33 - k23 * k23
    d12 = k13 * k23 - k12 * k33
    d13 = k12 * k23 - k13 * k22
    d22 = k11 * k33 - k13 * k13
    d23 = k12 * k13 - k11 * k23
    d33 = k11 * k22 - k12 * k12
    det = k11 * d11 + k12 * d12 + k13 * d13
    out[0] = (d11 * rhs[0] + d12 * rhs[1] + d13 * rhs[2]) / det
    out[1] = (d12 * rhs[0] + d22 * rhs[1] + d23 * rhs[2]) / det
    out[2] = (d13 * rhs[0] + d23 * rhs[1] + d33 * rhs[2]) / det


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_step(theta, omega, h, tau0, tau_half, tau1, mu, coupling, gravity_moment, viscous,
              gravity, scratch):
    """One classical RK4 step of length h in place; scratch is (8, 3)."""
    k1v, k2v, k3v, k4v = scratch[0], scratch[1], scratch[2], scratch[3]
    k2x, k3x, k4x, stage_theta = scratch[4], scratch[5], scratch[6], scratch[7]
    acceleration(theta, omega, tau0, mu, coupling, gravity_moment, viscous, gravity, k1v)
    for j in range(3):
        stage_theta[j] = theta[j] + 0.5 * h * omega[j]
        k2x[j] = omega[j] + 0.5 * h * k1v[j]
    acceleration(stage_theta, k2x, tau_half, mu, coupling, gravity_moment, viscous, gravity,
                 k2v)
    for j in range(3):
        stage_theta[j] = theta[j] + 0.5 * h * k2x[j]
        k3x[j] = omega[j] + 0.5 * h * k2v[j]
    acceleration(stage_theta, k3x, tau_half, mu, coupling, gravity_moment, viscous, gravity,
                 k3v)
    for j in range(3):
        stage_theta[j] = theta[j] + h * k3x[j]
        k4x[j] = omega[j] + h * k3v[j]
    acceleration(stage_theta, k4x, tau1, mu, coupling, gravity_moment, viscous, gravity, k4v)
    for j in range(3):
        theta[j] += h / 6.0 * (omega[j] + 2 * k2x[j] + 2 * k3x[j] + k4x[j])
        omega[j] += h / 6.0 * (k1v[j] + 2 * k2v[j] + 2 * k3v[j] + k4v[j])


@njit(cache=True, inline="always", error_model="numpy")
def _integrate_interval(theta, omega, torque_now, torque_next, fraction, substeps, time_step,
                        mu, coupling, gravity_moment, viscous, gravity, taus, scratch):
    """RK4 over the first `fraction` of one sample interval, torques linear in time."""
    h = fraction * time_step / substeps
    tau0, tau_half, tau1 = taus[0], taus[1], taus[2]
    for sub in range(substeps):
        for j in range(3):
            slope = (torque_next[j] - torque_now[j]) * fraction / substeps
            tau0[j] = torque_now[j] + slope * sub
            tau_half[j] = tau0[j] + 0.5 * slope
            tau1[j] = tau0[j] + slope
        _rk4_step(theta, omega, h, tau0, tau_half, tau1, mu, coupling, gravity_moment,
                  viscous, gravity, scratch)


@njit(cache=True, parallel=True, error_model="numpy")
def integrate(theta0, torque, time_step, substeps, coulomb, release_time, coupling,
              gravity_moment, viscous, gravity, history):
    """Classical RK4 of every trial from rest at theta0 (K, 3) under torques (N, 3).

    Torques are linearly interpolated between samples; `substeps` RK4 steps per sample
    interval. Returns theta and theta_dot at each trial's release_time (K,) [s], within
    the program (a time between samples is reached by a shorter last interval), each
    (K, 3); when history has shape (N, 2, 3, K) it receives every sample's state (else
    pass (0, 2, 3, K)), and the trials run to the program's end.
    """
    trials = theta0.shape[0]
    samples = torque.shape[0]
    release_theta = np.empty((trials, 3))
    release_omega = np.empty((trials, 3))
    record = history.shape[0] == samples
    for k in prange(trials):
        theta = theta0[k].copy()
        omega = np.zeros(3)
        scratch, taus = np.empty((8, 3)), np.empty((3, 3))
        captured_theta, captured_omega = np.empty(3), np.empty(3)
        mu = coulomb[k]
        position = release_time[k] / time_step  # in samples
        base = min(int(np.floor(position + 1e-9)), samples - 1)
        fraction = max(0.0, min(position - base, 1.0)) if base < samples - 1 else 0.0
        if fraction < 1e-9:
            fraction = 0.0
        for i in range(samples):
            if record:
                for j in range(3):
                    history[i, 0, j, k] = theta[j]
                    history[i, 1, j, k] = omega[j]
            if i == base:
                for j in range(3):
                    captured_theta[j], captured_omega[j] = theta[j], omega[j]
                if fraction > 0.0:
                    _integrate_interval(captured_theta, captured_omega, torque[i], torque[i + 1],
                                        fraction, substeps, time_step, mu, coupling,
                                        gravity_moment, viscous, gravity, taus, scratch)
                if not record:
                    break
            if i == samples - 1:
                break
            _integrate_interval(theta, omega, torque[i], torque[i + 1], 1.0, substeps,
                                time_step, mu, coupling, gravity_moment, viscous, gravity,
                                taus, scratch)
        release_theta[k] = captured_theta
        release_omega[k] = captured_omega
    return release_theta, release_omega


def compile_ahead() -> None:
    """Compile the kernel for the plant's argument types, or load it from numba's cache."""
    zeros = np.zeros(3)
    integrate(np.zeros((1, 3)), np.zeros((3, 3)), 1e-3, 1, np.zeros(1), np.full(1, 2e-3),
              np.eye(3), zeros, zeros, 9.81, np.empty((0, 2, 3, 1)))


if __name__ == "__main__":
    compile_ahead()
