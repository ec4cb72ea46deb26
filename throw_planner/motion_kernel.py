"""Compiled joint motions of `motion.release_motion` (numba).

Per candidate and sample: the quintic end-effector path (eqs 11, 12: the function of
`quintic`, compiled as it is), the inverse kinematics on the arm's elbow branch,
unwrapped along the path like `np.unwrap`, the joint velocities and accelerations
through the pose Jacobian (eqs 14-16) and the feed-forward torques of the inverse
dynamics (eq. 17), in the scalar form of `ArmModel`'s batched functions. The cos and
sin of the link angles come from the inverse kinematics' own triangle (rotations and
square roots instead of six more transcendentals a sample), and the slots before a
candidate's first sample are copies of it. The tests hold both paths equal to 1e-10.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from throw_planner.arm import ArmModel
from throw_planner.compiled import arm_arguments, balanced, inverse3, sincos, threads_for
from throw_planner.quintic import quintic_rest_to_state

_quintic = njit(cache=True, inline="always", error_model="numpy")(quintic_rest_to_state)


@njit(cache=True, parallel=True, error_model="numpy")
def _joint_motions(start_pose, end_pose, end_velocity, duration, intervals, slots, start_theta,
                   lengths, elbow_up, coupling, gravity_moment, viscous, gravity):
    """theta, theta_dot, theta_ddot, torque (3, K, slots), the elbow clearance (K,) and
    whether the inverse kinematics found every sample (K,).

    Candidate k's samples are right-aligned: slot i holds s = (i - slots + N_k) / (N_k - 1),
    clipped to [0, 1], with N_k = intervals[k] + 1. NaN angles (out of reach) are
    replaced by the start angles, like `release_motion` does.
    """
    count = duration.shape[0]
    theta = np.empty((3, count, slots))
    theta_dot = np.empty((3, count, slots))
    theta_ddot = np.empty((3, count, slots))
    torque = np.empty((3, count, slots))
    clearance = np.empty(count)
    reached = np.empty(count, dtype=np.bool_)
    l1, l2, l3 = lengths[0], lengths[1], lengths[2]
    for iteration in prange(count):
        k = balanced(iteration, count)
        poses, rates, accelerations = np.empty((3, slots)), np.empty((3, slots)), np.empty(
            (3, slots))
        acceleration = np.empty(3)
        jacobian, velocity_jacobian, inverse = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
        cos, sin = np.empty(3), np.empty(3)
        # cos, sin of the absolute link angles a_j from the inverse kinematics' geometry
        cosines, sines = np.empty((3, slots)), np.empty((3, slots))
        alpha_dot, alpha_ddot = np.empty(3), np.empty(3)
        previous, correction = np.empty(3), np.zeros(3)
        lowest = np.inf
        finite = True
        # Slots before the first sample repeat it (s clipped to 0): computed once, copied.
        first = max(slots - intervals[k] - 1, 0)
        for i in range(first, slots):
            s = min(max((i - first) / intervals[k], 0.0), 1.0)
            for j in range(3):
                poses[j, i], rates[j, i], accelerations[j, i] = _quintic(
                    start_pose[j], end_pose[j, k], end_velocity[j, k], duration[k], s)
            pose = poses[:, i]
            # inverse kinematics (ArmModel.inverse_kinematics, _wrist)
            alpha3 = pose[2] + 0.5 * np.pi
            sin3, cos3 = sincos(alpha3)
            wrist_x = pose[0] - l3 * cos3
            wrist_y = pose[1] - l3 * sin3
            cos_elbow = (wrist_x**2 + wrist_y**2 - l1**2 - l2**2) / (2.0 * l1 * l2)
            lowest = min(lowest, 1.0 - cos_elbow**2)
            elbow = np.arccos(cos_elbow) if abs(cos_elbow) <= 1.0 else np.nan
            sin_elbow = np.sqrt(max(1.0 - cos_elbow**2, 0.0))  # sin(elbow), elbow up
            if not elbow_up:
                elbow, sin_elbow = -elbow, -sin_elbow
            # shoulder = phi - psi, phi the wrist's direction, psi the elbow's offset: its
            # cosine and sine are the dot and cross products of the two over their lengths
            reach_x, reach_y = l1 + l2 * cos_elbow, l2 * sin_elbow
            dot = wrist_x * reach_x + wrist_y * reach_y
            cross = wrist_y * reach_x - wrist_x * reach_y
            shoulder = np.arctan2(cross, dot)
            angles = (shoulder, elbow, alpha3 - shoulder - elbow)
            lengths_inverse = 1.0 / np.sqrt((wrist_x**2 + wrist_y**2)
                                            * (reach_x**2 + reach_y**2))
            cos1, sin1 = dot * lengths_inverse, cross * lengths_inverse
            cosines[0, i], sines[0, i] = cos1, sin1
            cosines[1, i] = cos1 * cos_elbow - sin1 * sin_elbow
            sines[1, i] = sin1 * cos_elbow + cos1 * sin_elbow
            cosines[2, i], sines[2, i] = cos3, sin3
            for j in range(3):  # np.unwrap along the path
                if i > first:
                    step = angles[j] - previous[j]
                    if abs(step) >= np.pi:
                        wrapped = (step + np.pi) % (2.0 * np.pi) - np.pi
                        if wrapped == -np.pi and step > 0:
                            wrapped = np.pi
                        correction[j] += wrapped - step
                previous[j] = angles[j]
                theta[j, k, i] = angles[j] + correction[j]
                finite = finite and np.isfinite(theta[j, k, i])
        clearance[k] = lowest
        reached[k] = finite
        for j in range(3):
            turns = np.rint((start_theta[j] - theta[j, k, first]) / (2.0 * np.pi)) * 2.0 * np.pi
            for i in range(first, slots):
                theta[j, k, i] = theta[j, k, i] + turns if finite else start_theta[j]
        for i in range(first, slots):
            for j in range(3):
                acceleration[j] = accelerations[j, i]
            total, total_rate = 0.0, 0.0
            for j in range(3):
                if finite:  # a whole turn added by the unwrap changes neither
                    cos[j], sin[j] = cosines[j, i], sines[j, i]
                else:  # the start pose
                    total += theta[j, k, i]
                    sin[j], cos[j] = sincos(total)
            # pose Jacobian [dF/dtheta; 1 1 1] (tip_jacobian): suffix sums over the links
            x_sum, y_sum = 0.0, 0.0
            for j in range(2, -1, -1):
                x_sum -= lengths[j] * sin[j]
                y_sum += lengths[j] * cos[j]
                jacobian[0, j], jacobian[1, j], jacobian[2, j] = x_sum, y_sum, 1.0
            inverse3(jacobian, inverse)
            for j in range(3):
                theta_dot[j, k, i] = (inverse[j, 0] * rates[0, i] + inverse[j, 1] * rates[1, i]
                                      + inverse[j, 2] * rates[2, i])
                total_rate += theta_dot[j, k, i]
                alpha_dot[j] = total_rate
            # curvature d(J theta_dot)/dtheta theta_dot (tip_velocity_jacobian, eq. 36)
            x_sum, y_sum = 0.0, 0.0
            for j in range(2, -1, -1):
                x_sum -= lengths[j] * cos[j] * alpha_dot[j]
                y_sum -= lengths[j] * sin[j] * alpha_dot[j]
                velocity_jacobian[0, j], velocity_jacobian[1, j] = x_sum, y_sum
            for a in range(2):
                curvature = 0.0
                for j in range(3):
                    curvature += velocity_jacobian[a, j] * theta_dot[j, k, i]
                acceleration[a] -= curvature
            total = 0.0
            for j in range(3):
                theta_ddot[j, k, i] = (inverse[j, 0] * acceleration[0]
                                       + inverse[j, 1] * acceleration[1]
                                       + inverse[j, 2] * acceleration[2])
                total += theta_ddot[j, k, i]
                alpha_ddot[j] = total
            # inverse dynamics (ArmModel.inverse_dynamics): S^T E + b theta_dot, with
            # E_j = sum_k P_jk [cos(a_j - a_k) a''_k + sin(a_j - a_k) a'_k^2] + g w_j cos a_j
            suffix = 0.0
            for j in range(2, -1, -1):
                force = gravity * gravity_moment[j] * cos[j]
                for m in range(3):
                    cos_diff = cos[j] * cos[m] + sin[j] * sin[m]  # cos(a_j - a_m)
                    sin_diff = sin[j] * cos[m] - cos[j] * sin[m]
                    force += coupling[j, m] * (cos_diff * alpha_ddot[m]
                                               + sin_diff * alpha_dot[m] ** 2)
                suffix += force
                torque[j, k, i] = suffix + viscous[j] * theta_dot[j, k, i]
        for series in (theta, theta_dot, theta_ddot, torque):
            for j in range(3):
                for i in range(first):
                    series[j, k, i] = series[j, k, first]
    return theta, theta_dot, theta_ddot, torque, clearance, reached


def joint_motions(arm: ArmModel, start_pose: np.ndarray, end_pose: np.ndarray,
                  end_velocity: np.ndarray, duration: np.ndarray, intervals: np.ndarray,
                  slots: int, start_theta: np.ndarray) -> tuple[np.ndarray, ...]:
    """The joint motions of `release_motion` (see `_joint_motions`), compiled."""
    with threads_for(len(duration) * slots):
        return _joint_motions(
            *(np.ascontiguousarray(v, dtype=float)
              for v in (start_pose, end_pose, end_velocity, duration)),
            np.ascontiguousarray(intervals, dtype=np.int64), int(slots),
            np.ascontiguousarray(start_theta, dtype=float), arm.lengths, bool(arm.elbow_up),
            *arm_arguments(arm))


def compile_ahead() -> None:
    """Compile the motions for the planner's argument types, or load them from the cache."""
    arm = ArmModel()
    joint_motions(arm, np.array([0.0, 0.5, 0.0]), np.array([[0.3], [0.9], [0.2]]),
                  np.ones((3, 1)), np.ones(1), np.full(1, 2), 3, np.zeros(3))


if __name__ == "__main__":
    compile_ahead()
