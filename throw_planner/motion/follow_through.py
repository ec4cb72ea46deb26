"""Follow-through: after the release the arm brakes to rest (beyond the paper).

The paper's trajectory ends at the release with the arm at full speed. Here each joint
continues from its release state (theta_N, theta_dot_N, theta_ddot_N) along the quintic
in s = t / T_b that reaches rest with zero acceleration at s = 1, position, velocity and
acceleration continuous at the release (the end-effector's acceleration there is the
quintic's, 0 by eq. 12). With travel lambda = 1 it is the polynomial of lowest degree,

    theta_dot(s) = theta_dot_N (1 - 3 s^2 + 2 s^3) + theta_ddot_N T_b s (1 - s)^2,

and the arm stops where it stops, T_b (theta_dot_N / 2 + theta_ddot_N T_b / 12) on; a
smaller lambda stops it that fraction of the way, turning it back sooner (away from a
floor or a joint limit). T_b is the shortest braking time in a range whose torques stay
within the torque limits, at the longest travel in BRAKING_TRAVELS that keeps the joint
limits and the floor; without torque limits, within the throw's own peak torques, or if
none does, the one that exceeds them least (a release with large joint accelerations).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.motion import kernel as motion_kernel
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.motion.limits import constrained, limit_margins
from throw_planner.motion.quintic import quintic_rest_to_state
from throw_planner.motion.trajectory import ThrowMotion

BRAKING_TIME_RANGE = (0.1, 1.5)  # [s] searched for the shortest feasible T_b
BRAKING_TIMES = 29  # candidates, geometric in the range
BRAKING_TRAVELS = (1.0, 0.75, 0.5, 0.25, 0.0)  # lambda, tried in turn where limits bind


@dataclass(frozen=True)
class FollowThrough:
    """Samples after the release at the motion's time step, arrays (3, M); the last at rest."""

    duration: float  # T_b [s]
    time_step: float
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    torque: np.ndarray
    travel: float = 1.0  # lambda: the fraction of the lowest-degree braking's travel

    @property
    def peak_torque(self) -> np.ndarray:
        return np.max(np.abs(self.torque), axis=1)


class FollowThroughError(ValueError):
    """The arm cannot brake within the torque limits; the message says what it needs."""


def braking_path(theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
                 duration: float, s: np.ndarray,
                 travel: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at s = t / T_b in [0, 1] from a release state (3,),
    stopping `travel` of the way the lowest-degree braking would (see the module)."""
    v, a, t = theta_dot[:, None], theta_ddot[:, None], duration
    # theta + T v s + (a T^2 / 2) s^2 + c3 s^3 + c4 s^4 + c5 s^5 with rest at s = 1
    reach = travel * t * (0.5 * v + a * t / 12.0) - t * v - 0.5 * a * t * t
    rest_rate, rest_acceleration = -t * v - a * t * t, -a * t * t
    c3 = 10.0 * reach - 4.0 * rest_rate + 0.5 * rest_acceleration
    c4 = -15.0 * reach + 7.0 * rest_rate - rest_acceleration
    c5 = 6.0 * reach - 3.0 * rest_rate + 0.5 * rest_acceleration
    position = theta[:, None] + t * v * s + 0.5 * a * t * t * s**2 + c3 * s**3 + c4 * s**4 + (
        c5 * s**5)
    velocity = (t * v + a * t * t * s + 3.0 * c3 * s**2 + 4.0 * c4 * s**3 + 5.0 * c5 * s**4) / t
    acceleration = (a * t * t + 6.0 * c3 * s + 12.0 * c4 * s**2 + 20.0 * c5 * s**3) / (t * t)
    return position, velocity, acceleration


@lru_cache(maxsize=16)  # np.geomspace costs 0.1 ms, and every plan asks
def braking_times(shortest: float, longest: float) -> tuple[float, ...]:
    """The candidate braking durations T_b, shortest first."""
    return tuple(np.geomspace(shortest, longest, BRAKING_TIMES).tolist())


def follow_through(arm: ArmModel, motion: ThrowMotion, torque_limits=None,
                   time_range: tuple[float, float] = BRAKING_TIME_RANGE,
                   task: ThrowTask | None = None) -> FollowThrough:
    """The shortest braking of candidate 0 of a motion (K = 1) within the torque limits and,
    given the task, the arm's joint limits and the cell's floor (`limits`). The payload
    leaves with the ball: the arm brakes without it."""
    limits = np.asarray(torque_limits if torque_limits is not None else (0.0,) * 3, dtype=float)
    peak = motion.peak_torque[0]
    bound = np.where(limits > 0, limits, peak)  # without a limit: the throw's own peak
    step = float(motion.time_step[0])
    release = (motion.theta[:, 0, -1], motion.theta_dot[:, 0, -1], motion.theta_ddot[:, 0, -1])
    unloaded = arm.released
    checked = task is not None and constrained(arm, task)
    gentlest, needed, violated = None, np.inf, ""
    for duration in braking_times(*time_range):
        for travel in BRAKING_TRAVELS if checked else (1.0,):
            braking = _braking(unloaded, release, duration, step, travel)
            if checked:
                times = float(motion.release.time[0]) + step * np.arange(
                    1, braking.theta.shape[1] + 1)
                why = limit_margins(arm, task, braking.theta[:, None],
                                    braking.theta_dot[:, None], times[None]).reasons[0]
                if why:
                    violated = violated or why
                    continue
            ratio = float(np.max(braking.peak_torque / bound))
            if ratio <= 1 + 1e-9:
                return braking
            if ratio < needed:
                gentlest, needed = braking, ratio
            break  # a longer travel within the limits needs the least torque
    if gentlest is None:
        raise FollowThroughError(f"the arm cannot brake to rest within its limits in "
                                 f"{time_range[1]:g} s (planner.braking_time_range): "
                                 f"braking, {violated}")
    if not np.any(limits > 0):  # no limit to keep: the braking nearest the throw's torques
        return gentlest
    needed = gentlest.peak_torque
    raise FollowThroughError(
        f"the arm cannot brake to rest within {time_range[1]:g} s: it would need "
        f"{np.round(needed, 1).tolist()} Nm against {np.round(bound, 1).tolist()} Nm "
        "(planner.torque_limits)")


def _braking(arm: ArmModel, release: tuple[np.ndarray, ...], duration: float,
             step: float, travel: float) -> FollowThrough:
    samples = max(2, int(np.ceil(duration / step - 1e-9)))
    duration = samples * step  # a whole number of the throw's time steps
    s = np.arange(1, samples + 1) / samples
    theta, theta_dot, theta_ddot = braking_path(*release, duration, s, travel)
    torque = motion_kernel.inverse_dynamics(arm, theta, theta_dot, theta_ddot)
    if arm.actuated:
        torque = arm.commanded_torque(torque, theta_dot)
    return FollowThrough(duration, step, theta, theta_dot, theta_ddot, torque, travel)


def nominal_release_state(arm: ArmModel, motion: ThrowMotion, braking: FollowThrough,
                          delays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The end-effector's planned position and velocity (2, D) at t_r + delay: on the
    throw's quintic (eq. 11) before the release, on the braking path after it."""
    delays = np.asarray(delays, dtype=float)
    release = motion.release
    duration = float(release.time[0])
    if np.any(delays < -duration) or np.any(delays > braking.duration):
        raise ValueError(f"release delays must be within [{-duration:g}, {braking.duration:g}] s")
    start = arm.pose(motion.theta[:, 0, int(motion.first_slot[0])])
    end = np.array([*release.position[:, 0], release.orientation[0]])
    end_velocity = np.array([*release.velocity[:, 0], 0.0])
    early = np.minimum(delays, 0.0)
    pose, pose_rate, _ = quintic_rest_to_state(start[:, None], end[:, None],
                                               end_velocity[:, None], duration,
                                               (duration + early)[None] / duration)
    theta, theta_dot, _ = braking_path(motion.theta[:, 0, -1], motion.theta_dot[:, 0, -1],
                                       motion.theta_ddot[:, 0, -1], braking.duration,
                                       np.maximum(delays, 0.0) / braking.duration,
                                       braking.travel)
    late_position = arm.tip_position(theta)
    late_velocity = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_dot)
    after = delays > 0
    return (np.where(after, late_position, pose[:2]),
            np.where(after, late_velocity, pose_rate[:2]))
