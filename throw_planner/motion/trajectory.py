"""Throwing motion: quintic end-effector paths to the release state (eqs 11-16).

Candidates are evaluated together. Each candidate k has its own grid of N_k samples
(time step adjusted so that t_r is the last sample); the grids are *right-aligned*
in arrays of Nmax slots so that every candidate releases at slot Nmax - 1. Slots
before a candidate's first sample repeat its resting start state.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from throw_planner.model.arm import ArmModel, matmul3, solve3
from throw_planner.motion import kernel as motion_kernel
from throw_planner.motion.ballistics import ReleaseState, ThrowTask, release_state
from throw_planner.motion.limits import (
    VELOCITY_RESERVE,
    constrained,
    limit_margins,
    margin_arguments,
    start_pose_reason,
)
from throw_planner.motion.quintic import quintic_rest_to_state

MIN_INTERVALS = 2
REASONS = ("", "release below the ground", "release time not positive", "motion out of reach",
           "motion within |sin theta_2| < {margin} of a singular configuration",
           "", "")  # why a candidate is infeasible, by code; the last two with numbers
BELOW_GROUND, NOT_POSITIVE, OUT_OF_REACH, NEAR_SINGULAR, OVER_TORQUE, OVER_LIMIT = range(1, 7)


@dataclass(frozen=True)
class ThrowMotion:
    """Nominal joint trajectories and feed-forward torques, arrays (3, K, Nmax)."""

    release_x: np.ndarray  # (K,)
    release: ReleaseState  # (K,)
    sample_count: np.ndarray  # N_k, (K,) int
    time_step: np.ndarray  # Delta T adjusted so that t_r is a sample, (K,)
    time: np.ndarray  # (K, Nmax); slots before the first sample hold 0
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    torque: np.ndarray
    peak_torque: np.ndarray  # max |tau| per joint over the motion, (K, 3)
    feasible: np.ndarray  # (K,) bool
    reason: tuple[str, ...]  # why a candidate is infeasible ('' when feasible)
    elbow_clearance: np.ndarray  # (K,) min of sin^2(theta_2) over the path; < 0: out of reach
    limit_margins: np.ndarray  # (K, 3) `limits.LimitMargins.as_constraints`; >= 0: kept

    @property
    def slot_count(self) -> int:
        return self.time.shape[1]

    @property
    def first_slot(self) -> np.ndarray:
        """Index of each candidate's first sample (K,)."""
        return self.slot_count - self.sample_count

    @property
    def valid(self) -> np.ndarray:
        """(K, Nmax) mask of slots that hold a sample."""
        return np.arange(self.slot_count)[None, :] >= self.first_slot[:, None]

    def take(self, k: int) -> ThrowMotion:
        """Candidate k alone on its own grid (K = 1, Nmax = N_k)."""
        pick, slots = slice(k, k + 1), slice(int(self.first_slot[k]), None)
        joints = {name: getattr(self, name)[:, pick, slots]
                  for name in ("theta", "theta_dot", "theta_ddot", "torque")}
        return ThrowMotion(self.release_x[pick], self.release.take(k), self.sample_count[pick],
                           self.time_step[pick], self.time[pick, slots], **joints,
                           peak_torque=self.peak_torque[pick], feasible=self.feasible[pick],
                           reason=(self.reason[k],), elbow_clearance=self.elbow_clearance[pick],
                           limit_margins=self.limit_margins[pick])

    def candidate(self, k: int) -> dict[str, np.ndarray]:
        """One candidate's samples: time (N,), theta/theta_dot/theta_ddot/torque (N, 3)."""
        s = slice(int(self.first_slot[k]), None)
        out = {"time": self.time[k, s]}
        for name in ("theta", "theta_dot", "theta_ddot", "torque"):
            out[name] = getattr(self, name)[:, k, s].T
        return out


def start_joint_angles(arm: ArmModel, task: ThrowTask) -> np.ndarray:
    """theta(0) for the task's start pose (3,); raises if the pose is out of reach."""
    return _start_joint_angles(arm, tuple(task.start_position), task.start_orientation).copy()


def check_start_pose(arm: ArmModel, task: ThrowTask, singularity_margin: float = 0.0) -> None:
    """Raise ValueError naming the cause if the task's start pose cannot begin a throw:
    out of reach or of the joint limits, below the floor or near a singularity."""
    why = start_pose_reason(arm, task, start_joint_angles(arm, task), singularity_margin)
    if why:
        raise ValueError(why)


@lru_cache(maxsize=64)  # per arm and start pose: every evaluation of a search asks
def _start_joint_angles(arm: ArmModel, position: tuple[float, float],
                        orientation: float) -> np.ndarray:
    theta = arm.inverse_kinematics(np.array([*position, orientation]))
    if not np.all(np.isfinite(theta)):
        raise ValueError(f"task.start_position {list(position)} with orientation "
                         f"{orientation} is out of the arm's reach")
    # a joint outside its position limits takes the turn that lies within them, if one does
    limits = arm.planar_position_limits
    turns = np.ceil((limits[:, 0] - theta) / (2 * np.pi))
    shifted = theta + np.where(np.isfinite(turns), turns, 0.0) * 2 * np.pi
    outside = (theta < limits[:, 0]) | (theta > limits[:, 1])
    return np.where(outside & (shifted <= limits[:, 1]), shifted, theta)


def throw_motion(arm: ArmModel, task: ThrowTask, release_x: np.ndarray, sample_time: float,
                 torque_limits: np.ndarray | None = None) -> ThrowMotion:
    """Plan the motion to each candidate release x on the task's parabola (eqs 9-16)."""
    release = release_state(task, np.atleast_1d(np.asarray(release_x, dtype=float)),
                            arm.gravity)
    return release_motion(arm, task, release, sample_time, torque_limits)


def release_motion(arm: ArmModel, task: ThrowTask, release: ReleaseState, sample_time: float,
                   torque_limits: np.ndarray | None = None, intervals: np.ndarray | None = None,
                   singularity_margin: float = 0.0, compiled: bool = True) -> ThrowMotion:
    """Plan the motion from the task's start pose to each release state (eqs 11-16).

    `intervals` fixes each candidate's number of time steps (else t_r / sample_time,
    rounded), so that the grid changes continuously with t_r. A candidate is
    infeasible where |sin theta_2| falls below `singularity_margin` on the way. The
    compiled joint motions (`motion.kernel`) and the numpy ones (compiled=False, the
    reference) agree to 1e-10.
    """
    release_x = release.position[0]
    start_theta = start_joint_angles(arm, task)
    reason = np.zeros(release_x.shape, dtype=np.int8)  # index into REASONS, 0: feasible
    reason[release.position[1] < 0] = BELOW_GROUND
    reason[release.time <= 0] = NOT_POSITIVE
    duration = np.where(release.time > 0, release.time, 1.0)
    if intervals is None:
        intervals = np.rint(duration / sample_time).astype(int)
    intervals = np.maximum(intervals, MIN_INTERVALS) + np.zeros(release_x.shape, dtype=int)
    sample_count = intervals + 1
    counts = sample_count[reason == 0]  # ndarray methods: a third of np.max's call cost
    slots = int(counts.max()) if counts.size else MIN_INTERVALS + 1
    sample_count = np.minimum(sample_count, slots)
    intervals = sample_count - 1
    time_step = duration / intervals

    start_pose = np.array([*task.start_position, task.start_orientation])
    end_pose = np.concatenate([release.position, release.orientation[None]])
    end_velocity = np.concatenate([release.velocity, np.zeros((1, *release_x.shape))])
    least = None  # the least limit margins, as the kernel finds them on the way
    planned = reason == 0  # the others are held at the start pose, at rest
    if compiled:
        time, theta, theta_dot, theta_ddot, torque, peak, clearance, reached, least = (
            motion_kernel.joint_motions(
                arm, start_pose, end_pose, end_velocity, duration, intervals, planned, slots,
                start_theta, margin_arguments(arm, task, VELOCITY_RESERVE)))
    else:
        step_index = np.arange(slots)[None, :] - (slots - sample_count)[:, None]
        s = np.clip(step_index / intervals[:, None], 0.0, 1.0)
        theta, theta_dot, theta_ddot, torque, clearance, reached = _joint_motions(
            arm, start_pose, end_pose, end_velocity, duration, s, start_theta, planned)
        peak = np.max(np.abs(torque), axis=2).T
        time = np.maximum(step_index, 0) * time_step[:, None]
    if arm.actuated:  # the commands that make the joints' torques (a plan's efforts)
        torque = arm.commanded_torque(torque, theta_dot)
        peak = np.max(np.abs(torque), axis=2).T
    feasible = reason == 0
    for flaw, found in ((OUT_OF_REACH, ~reached | (clearance < 1e-12)),
                        (NEAR_SINGULAR, clearance < singularity_margin**2)):
        reason[feasible & found] = flaw
        feasible = reason == 0
    if torque_limits is not None:
        limits = np.asarray(torque_limits, dtype=float)
        reason[feasible & ((limits > 0) & (peak > limits)).any(axis=1)] = OVER_TORQUE
    texts = [REASONS[r].format(margin=singularity_margin) if r == NEAR_SINGULAR else REASONS[r]
             for r in reason.tolist()]
    for k in np.flatnonzero(reason == OVER_TORQUE).tolist():
        j = int(np.argmax(np.where(limits > 0, peak[k] / np.where(limits > 0, limits, 1), 0)))
        texts[k] = (f"joint {j + 1} ({arm.joint_names[j]}) torque over its {limits[j]:.4g} Nm "
                    f"limit: {peak[k, j]:.4g} Nm")
    margins = np.full((len(release_x), 3), np.inf)
    if constrained(arm, task):
        checked = limit_margins(arm, task, theta, theta_dot, time, VELOCITY_RESERVE, least,
                                named=reason == 0)
        margins = checked.as_constraints()
        for k in np.flatnonzero((reason == 0) & (margins < 0).any(axis=1)).tolist():
            reason[k], texts[k] = OVER_LIMIT, checked.reasons[k]
    return ThrowMotion(release_x, release, sample_count, time_step, time, theta, theta_dot,
                       theta_ddot, torque, peak, reason == 0, tuple(texts), clearance, margins)


def _joint_motions(arm: ArmModel, start_pose: np.ndarray, end_pose: np.ndarray,
                   end_velocity: np.ndarray, duration: np.ndarray, s: np.ndarray,
                   start_theta: np.ndarray, planned: np.ndarray) -> tuple[np.ndarray, ...]:
    """Joint motions along the quintic paths at normalized times s (K, Nmax), in numpy:
    theta, theta_dot, theta_ddot, torque (3, K, Nmax), the elbow clearance (K,) and
    whether the inverse kinematics found every sample (K,) (eqs 11-17). A candidate not
    `planned` (K,) or out of reach is held at the start angles, at rest (its clearance
    NaN and not reached if not planned)."""
    pose, pose_dot, pose_ddot = quintic_rest_to_state(
        start_pose[:, None, None], end_pose[:, :, None], end_velocity[:, :, None],
        duration[None, :, None], s[None])
    theta = np.unwrap(arm.inverse_kinematics(pose), axis=-1)
    theta += np.rint((start_theta[:, None] - theta[:, :, 0]) / (2 * np.pi))[..., None] * 2 * np.pi
    clearance = np.where(planned, np.min(arm.elbow_clearance(pose), axis=-1), np.nan)
    reached = np.all(np.isfinite(theta), axis=(0, 2)) & planned
    held = ~reached[None, :, None]
    theta = np.where(held, start_theta[:, None, None], theta)
    pose_dot, pose_ddot = (np.where(held, 0.0, rates) for rates in (pose_dot, pose_ddot))
    jacobian = arm.pose_jacobian(theta)
    theta_dot = solve3(jacobian, pose_dot)
    curvature = np.concatenate([matmul3(arm.tip_velocity_jacobian(theta, theta_dot), theta_dot),
                                np.zeros((1, *theta.shape[1:]))])
    theta_ddot = solve3(jacobian, pose_ddot - curvature)
    torque = arm.inverse_dynamics(theta, theta_dot, theta_ddot)
    return theta, theta_dot, theta_ddot, torque, clearance, reached
