"""An excitation motion for identification: every joint swings both ways about the start.

A throw moves each joint one way: its Coulomb friction is then a constant that the
identification cannot tell from the joint's torque offset (`model.identification`). The
excitation makes each joint reverse, at speeds and accelerations that vary:

    theta_j(t) = theta_0j + a_j sin^2(pi s) sin(2 pi n_j s),   s = t / T,

from rest to rest at the task's start pose, with n = (2, 3, 4) swings (distinct
frequencies, so that inertia, gravity and friction do not move together). The
amplitudes a_j are halved until every sample keeps the joint limits, the floor and the
torque limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.motion.limits import constrained, limit_margins
from throw_planner.motion.trajectory import start_joint_angles

SWINGS = np.array([2.0, 3.0, 4.0])  # n_j: full swings of each joint over the motion
MIN_AMPLITUDE = 0.01  # [rad]: an excitation smaller than this excites nothing


@dataclass(frozen=True)
class Excitation:
    """The excitation's samples at equal steps, (3, N) each; the commanded torques."""

    time_step: float
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    torque: np.ndarray
    amplitude: np.ndarray  # a_j [rad]


def excitation_motion(arm: ArmModel, task: ThrowTask, duration: float, time_step: float,
                      amplitude: float, torque_limits: np.ndarray | None = None) -> Excitation:
    """The excitation of `duration` [s] about the task's start pose, amplitudes at most
    `amplitude` [rad]; ValueError if none of MIN_AMPLITUDE or more keeps the limits."""
    if not (duration > 0 and time_step > 0 and duration >= 10 * time_step):
        raise ValueError(f"an excitation needs a duration of 10 time steps or more, got "
                         f"{duration} s at {time_step} s")
    samples = round(duration / time_step) + 1
    s = np.linspace(0.0, 1.0, samples)
    start = start_joint_angles(arm, task)
    scale = np.full(3, float(amplitude))
    while scale.max() >= MIN_AMPLITUDE:
        excitation = _swings(arm, start, scale, s, (samples - 1) * time_step)
        problem = _problem(arm, task, excitation, torque_limits)
        if not problem:
            return excitation
        scale = scale / 2
    raise ValueError(f"no excitation of {MIN_AMPLITUDE} rad or more about the start pose "
                     f"keeps the limits: {problem}")


def _swings(arm: ArmModel, start: np.ndarray, amplitude: np.ndarray, s: np.ndarray,
            duration: float) -> Excitation:
    """theta_0 + a sin^2(pi s) sin(2 pi n s) and its derivatives in t, and the torques."""
    w = np.pi * s
    window, window_dot, window_ddot = (np.sin(w) ** 2, np.pi * np.sin(2 * w),
                                       2 * np.pi**2 * np.cos(2 * w))
    phase = 2 * np.pi * SWINGS[:, None] * s[None]
    wave, wave_dot, wave_ddot = (np.sin(phase), 2 * np.pi * SWINGS[:, None] * np.cos(phase),
                                 -(2 * np.pi * SWINGS[:, None]) ** 2 * np.sin(phase))
    a = amplitude[:, None]
    theta = start[:, None] + a * window * wave
    theta_dot = a * (window_dot * wave + window * wave_dot) / duration
    theta_ddot = a * (window_ddot * wave + 2 * window_dot * wave_dot
                      + window * wave_ddot) / duration**2
    torque = arm.inverse_dynamics(theta, theta_dot, theta_ddot)
    if arm.actuated:
        torque = arm.commanded_torque(torque, theta_dot)
    return Excitation(duration / (len(s) - 1), theta, theta_dot, theta_ddot, torque,
                      amplitude.copy())


def _problem(arm: ArmModel, task: ThrowTask, excitation: Excitation,
             torque_limits: np.ndarray | None) -> str:
    """The first limit the excitation breaks, '' if none."""
    if torque_limits is not None:
        limits = np.asarray(torque_limits, dtype=float)
        peak = np.max(np.abs(excitation.torque), axis=1)
        over = (limits > 0) & (peak > limits)
        if over.any():
            j = int(np.argmax(over))
            return (f"joint {j + 1} ({arm.joint_names[j]}) torque {peak[j]:.4g} Nm over its "
                    f"{limits[j]:.4g} Nm limit")
    if constrained(arm, task):
        time = excitation.time_step * np.arange(excitation.theta.shape[1])[None]
        margins = limit_margins(arm, task, excitation.theta[:, None],
                                excitation.theta_dot[:, None], time)
        if margins.reasons[0]:
            return margins.reasons[0]
    return ""
