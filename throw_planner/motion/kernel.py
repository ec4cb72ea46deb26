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

from throw_planner.model.arm import ArmModel
from throw_planner.model.compiled import (
    angle_differences,
    arm_arguments,
    balanced,
    inverse9,
    rotated_couplings,
    run_kernel,
    sincos,
)
from throw_planner.motion.quintic import quintic_rest_to_state

_quintic = njit(cache=True, inline="always", error_model="numpy")(quintic_rest_to_state)


@njit(cache=True, inline="always", error_model="numpy")
def _solve(inverse: tuple, x: float, y: float, z: float) -> tuple:
    """inverse (row-major 9-tuple) times (x, y, z)."""
    return (inverse[0] * x + inverse[1] * y + inverse[2] * z,
            inverse[3] * x + inverse[4] * y + inverse[5] * z,
            inverse[6] * x + inverse[7] * y + inverse[8] * z)


@njit(cache=True, inline="always", error_model="numpy")
def _joint_torques(s1, c1, s2, c2, s3, c3, v1, v2, v3, u1, u2, u3, coupling, gravity_moment,
                   viscous, gravity) -> tuple:
    """tau = S^T E + b theta_dot (ArmModel.inverse_dynamics, eq. 17) from the absolute
    angles' sines and cosines and the joint rates v and accelerations u, with
    E_j = sum_k [A_jk a''_k + B_jk a'_k^2] + g (w_j cos a_j - u_j sin a_j) (A, B:
    `compiled.rotated_couplings`; B_kj = -B_jk)."""
    w1, w2 = v1, v1 + v2  # absolute rates a'_j and accelerations a''_j
    w3 = w2 + v3
    e1, e2 = u1, u1 + u2
    e3 = e2 + u3
    c12, c13, c23, s12, s13, s23 = angle_differences(s1, c1, s2, c2, s3, c3)
    a12, a13, a23, b12, b13, b23 = rotated_couplings(
        coupling, c12, c13, c23, s12, s13, s23)
    w, u = gravity_moment[0], gravity_moment[1]
    force3 = (gravity * (w[2] * c3 - u[2] * s3) + a13 * e1 - b13 * w1 * w1
              + a23 * e2 - b23 * w2 * w2 + coupling[0, 2, 2] * e3)
    force2 = (gravity * (w[1] * c2 - u[1] * s2) + a12 * e1 - b12 * w1 * w1
              + coupling[0, 1, 1] * e2 + a23 * e3 + b23 * w3 * w3)
    force1 = (gravity * (w[0] * c1 - u[0] * s1) + coupling[0, 0, 0] * e1
              + a12 * e2 + b12 * w2 * w2 + a13 * e3 + b13 * w3 * w3)
    return (force3 + force2 + force1 + viscous[0] * v1, force3 + force2 + viscous[1] * v2,
            force3 + viscous[2] * v3)


@njit(cache=True, error_model="numpy")
def _inverse_dynamics(theta, theta_dot, theta_ddot, coupling, gravity_moment, viscous,
                      gravity):
    """tau (3, M) of joint states (3, M), `_joint_torques` sample by sample."""
    torque = np.empty(theta.shape)
    for i in range(theta.shape[1]):
        s1, c1 = sincos(theta[0, i])
        s2, c2 = sincos(theta[0, i] + theta[1, i])
        s3, c3 = sincos(theta[0, i] + theta[1, i] + theta[2, i])
        torque[0, i], torque[1, i], torque[2, i] = _joint_torques(
            s1, c1, s2, c2, s3, c3, theta_dot[0, i], theta_dot[1, i], theta_dot[2, i],
            theta_ddot[0, i], theta_ddot[1, i], theta_ddot[2, i], coupling, gravity_moment,
            viscous, gravity)
    return torque


def inverse_dynamics(arm: ArmModel, theta: np.ndarray, theta_dot: np.ndarray,
                     theta_ddot: np.ndarray) -> np.ndarray:
    """`ArmModel.inverse_dynamics` of joint states (3, M), compiled (equal to 1e-12)."""
    return _inverse_dynamics(*(np.ascontiguousarray(v, dtype=float)
                               for v in (theta, theta_dot, theta_ddot)), *arm_arguments(arm))


@njit(cache=True, inline="always")
def _lower(value: float, least: float) -> bool:
    """Whether value replaces least in a scan for the least, in np.argmin's order: the
    first NaN, else the first of equal values."""
    return least == least and not value >= least


@njit(cache=True, parallel=True, error_model="numpy")
def _joint_motions(start_pose, end_pose, end_velocity, duration, intervals, planned, slots,
                   start_theta, lengths, elbow_up, coupling, gravity_moment, viscous, gravity,
                   position_limits, usable_velocity, floor_level, base_height):
    """The sample times (K, slots), theta, theta_dot, theta_ddot, torque (3, K, slots),
    the peak |torque| per joint (K, 3), the elbow clearance (K,), whether the inverse
    kinematics found every sample (K,), and the least margins of `limits.least_margins`
    to position_limits (3, 2), usable_velocity (3,) and floor_level above joint 1's axis
    at base_height: their values (3, K), joints and samples (3, K) each.

    Candidate k's samples are right-aligned: slot i holds s = (i - slots + N_k) / (N_k - 1),
    clipped to [0, 1], with N_k = intervals[k] + 1. A candidate not `planned` (K,) and one
    out of reach (a NaN angle) are held at the start angles, at rest, like
    `release_motion` does: one sample's dynamics and margins, copied (clearance NaN and not
    reached if not planned).
    """
    count = duration.shape[0]
    time = np.zeros((count, slots))  # 0 before a candidate's first sample
    theta = np.empty((3, count, slots))
    theta_dot = np.empty((3, count, slots))
    theta_ddot = np.empty((3, count, slots))
    torque = np.empty((3, count, slots))
    peak = np.empty((count, 3))
    clearance = np.empty(count)
    reached = np.empty(count, dtype=np.bool_)
    least = np.full((3, count), np.inf)  # position, -speed / limit, height above the floor
    least_joint, least_sample = np.zeros((3, count), np.int64), np.zeros((3, count), np.int64)
    l1, l2, l3 = lengths[0], lengths[1], lengths[2]
    for iteration in prange(count):
        k = balanced(iteration, count)
        poses, rates, accelerations = np.empty((3, slots)), np.empty((3, slots)), np.empty(
            (3, slots))
        # cos, sin of the absolute link angles a_j from the inverse kinematics' geometry
        cosines, sines = np.empty((3, slots)), np.empty((3, slots))
        previous, correction = np.empty(3), np.zeros(3)
        lowest = np.inf if planned[k] else np.nan
        finite = planned[k]
        # Slots before the first sample repeat it (s clipped to 0): computed once, copied.
        first = max(slots - intervals[k] - 1, 0)
        time_step = duration[k] / intervals[k]
        for i in range(first, slots):
            time[k, i] = (i - first) * time_step
        for i in range(first, slots if planned[k] else first):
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
        peak1, peak2, peak3 = 0.0, 0.0, 0.0
        for i in range(first, slots if finite else first + 1):  # held: one sample, copied
            if finite:  # a whole turn added by the unwrap changes neither
                c1, c2, c3 = cosines[0, i], cosines[1, i], cosines[2, i]
                s1, s2, s3 = sines[0, i], sines[1, i], sines[2, i]
                r1, r2, r3 = rates[0, i], rates[1, i], rates[2, i]  # the path's
                p1, p2, p3 = accelerations[0, i], accelerations[1, i], accelerations[2, i]
            else:  # the start pose, at rest
                s1, c1 = sincos(theta[0, k, i])
                s2, c2 = sincos(theta[0, k, i] + theta[1, k, i])
                s3, c3 = sincos(theta[0, k, i] + theta[1, k, i] + theta[2, k, i])
                r1, r2, r3, p1, p2, p3 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            # pose Jacobian [dF/dtheta; 1 1 1] (tip_jacobian): suffix sums over the links
            x3, y3 = -l3 * s3, l3 * c3
            x2, y2 = x3 - l2 * s2, y3 + l2 * c2
            x1, y1 = x2 - l1 * s1, y2 + l1 * c1
            inverse = inverse9((x1, x2, x3, y1, y2, y3, 1.0, 1.0, 1.0))
            v1, v2, v3 = _solve(inverse, r1, r2, r3)
            w1 = v1  # absolute rates a'_j
            w2 = w1 + v2
            w3 = w2 + v3
            # curvature d(J theta_dot)/dtheta theta_dot (tip_velocity_jacobian, eq. 36)
            cx3, cy3 = -l3 * c3 * w3, -l3 * s3 * w3
            cx2, cy2 = cx3 - l2 * c2 * w2, cy3 - l2 * s2 * w2
            cx1, cy1 = cx2 - l1 * c1 * w1, cy2 - l1 * s1 * w1
            u1, u2, u3 = _solve(inverse, p1 - (cx1 * v1 + cx2 * v2 + cx3 * v3),
                                p2 - (cy1 * v1 + cy2 * v2 + cy3 * v3), p3)
            tau1, tau2, tau3 = _joint_torques(s1, c1, s2, c2, s3, c3, v1, v2, v3, u1, u2, u3,
                                              coupling, gravity_moment, viscous, gravity)
            theta_dot[0, k, i], theta_dot[1, k, i], theta_dot[2, k, i] = v1, v2, v3
            theta_ddot[0, k, i], theta_ddot[1, k, i], theta_ddot[2, k, i] = u1, u2, u3
            torque[0, k, i], torque[1, k, i], torque[2, k, i] = tau1, tau2, tau3
            peak1, peak2, peak3 = max(peak1, abs(tau1)), max(peak2, abs(tau2)), max(
                peak3, abs(tau3))
            height = base_height + l1 * s1 - floor_level  # joint 2's axis, 3's, the tool
            heights = (height, height + l2 * s2, height + l2 * s2 + l3 * s3)
            joint_rates = (v1, v2, v3)
            for j in range(3):
                angle = theta[j, k, i]
                margins = (min(angle - position_limits[j, 0], position_limits[j, 1] - angle),
                           -abs(joint_rates[j]) / usable_velocity[j], heights[j])
                for m in range(3):
                    if _lower(margins[m], least[m, k]):
                        least[m, k], least_joint[m, k], least_sample[m, k] = margins[m], j, i
        peak[k, 0], peak[k, 1], peak[k, 2] = peak1, peak2, peak3
        copied = first if finite else slots  # the padding, or a held candidate's every slot
        for series in (theta, theta_dot, theta_ddot, torque):
            for j in range(3):
                for i in range(copied):
                    series[j, k, i] = series[j, k, first]
    return (time, theta, theta_dot, theta_ddot, torque, peak, clearance, reached, least,
            least_joint, least_sample)


def joint_motions(arm: ArmModel, start_pose: np.ndarray, end_pose: np.ndarray,
                  end_velocity: np.ndarray, duration: np.ndarray, intervals: np.ndarray,
                  planned: np.ndarray, slots: int, start_theta: np.ndarray,
                  margins: tuple[np.ndarray, np.ndarray, float]) -> tuple[np.ndarray, ...]:
    """The joint motions of `release_motion` and their least margins to `margins`
    (`limits.margin_arguments`) as `limits.least_margins` gives them (see
    `_joint_motions`), compiled; the kernel places joint 1's axis at the origin (the
    dynamics do not depend on where it is)."""
    base = np.array([*arm.base_position, 0.0])
    position_limits, usable_velocity, floor_level = margins
    *motions, least, joint, sample = run_kernel(
        len(duration) * slots, _joint_motions,
        *(np.ascontiguousarray(v, dtype=float)
          for v in (start_pose - base, end_pose - base[:, None], end_velocity, duration)),
        np.ascontiguousarray(intervals, dtype=np.int64),
        np.ascontiguousarray(planned, dtype=np.bool_), int(slots),
        np.ascontiguousarray(start_theta, dtype=float), arm.lengths, bool(arm.elbow_up),
        *arm_arguments(arm), np.ascontiguousarray(position_limits, dtype=float),
        np.ascontiguousarray(usable_velocity, dtype=float), float(floor_level),
        float(arm.base_position[1]))
    return (*motions, [(least[m], joint[m], sample[m]) for m in range(3)])


def compile_ahead() -> None:
    """Compile the motions for the planner's argument types, or load them from the cache."""
    arm = ArmModel()
    joint_motions(arm, np.array([0.0, 0.5, 0.0]), np.array([[0.3], [0.9], [0.2]]),
                  np.ones((3, 1)), np.ones(1), np.full(1, 2), np.ones(1, dtype=np.bool_), 3,
                  np.zeros(3),
                  (np.zeros((3, 2)), np.ones(3), 0.0))
    inverse_dynamics(arm, np.zeros((3, 1)), np.zeros((3, 1)), np.zeros((3, 1)))


if __name__ == "__main__":
    compile_ahead()
