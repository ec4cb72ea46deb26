"""The arm's joint limits and the cell's floor along a motion (beyond the paper).

Every sample of a throw and of its follow-through must keep each joint within its
position limits and under its velocity limit (`ArmModel.position_limits`,
`velocity_limits`: the URDF's), and every joint axis and the tool frame above the floor
plus its clearance (`ThrowTask.floor_height`, `floor_clearance`). The margins are
continuous in the motion, so that the free flight's refine takes them as constraints;
a violated one is named with its numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.motion.ballistics import ThrowTask

POINT_NAMES = ("joint 2's axis", "joint 3's axis", "the tool frame")
# The throw keeps this fraction of each velocity limit free: the follow-through carries
# the release's joint accelerations on, and its first samples run faster than the release.
VELOCITY_RESERVE = 0.02


@dataclass(frozen=True)
class LimitMargins:
    """Each motion's least margin to a limit, >= 0 where it keeps them, (K,) each."""

    position: np.ndarray  # [rad] inside the position limits
    velocity: np.ndarray  # 1 - |theta_dot| / limit
    floor: np.ndarray  # [m] above the floor plus its clearance
    reasons: tuple[str, ...]  # the first violated limit with its numbers, '' if none

    def as_constraints(self) -> np.ndarray:
        """(K, 3), >= 0 where feasible."""
        return np.column_stack([self.position, self.velocity, self.floor])


def active_limits(arm: ArmModel, task: ThrowTask) -> np.ndarray:
    """Which of the margins (position, velocity, floor) the arm and the cell have, (3,)."""
    return np.array([bool(np.isfinite(np.array(arm.position_limits)).any()),
                     bool(np.isfinite(arm.velocity_limits).any()), task.floor_height is not None])


def constrained(arm: ArmModel, task: ThrowTask) -> bool:
    """Whether the arm has a finite limit or the cell a floor."""
    return bool(active_limits(arm, task).any())


def margin_arguments(arm: ArmModel, task: ThrowTask,
                     velocity_reserve: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """What the margins are measured against: the planar position limits (3, 2), the
    usable velocity limits (3,) (velocity_reserve of each kept free) and the lowest height
    allowed, the floor plus its clearance (-inf without a floor)."""
    usable = (1.0 - velocity_reserve) * np.asarray(arm.velocity_limits, dtype=float)
    level = (-np.inf if task.floor_height is None
             else float(task.floor_height + task.floor_clearance))
    return arm.planar_position_limits, usable, level


def least_margins(arm: ArmModel, task: ThrowTask, theta: np.ndarray, theta_dot: np.ndarray,
                  velocity_reserve: float = 0.0) -> list[tuple[np.ndarray, ...]]:
    """Per motion of theta, theta_dot (3, K, N), the least position margin, the least
    -|theta_dot| / usable limit and the least height above the floor plus clearance of
    joint 2's and 3's axes and the tool frame: each (value, joint, sample), (K,) each,
    the first sample and joint where two are equal (what `motion.kernel` computes)."""
    limits, usable, level = margin_arguments(arm, task, velocity_reserve)
    inside = np.minimum(theta - limits[:, 0, None, None], limits[:, 1, None, None] - theta)
    speeds = np.abs(theta_dot) / usable[:, None, None]
    if task.floor_height is None:
        above = np.full((3, *theta.shape[1:]), np.inf)
    else:
        above = arm.joint_heights(theta) - level
    return [_least(inside), _least(-speeds), _least(above)]


def limit_margins(arm: ArmModel, task: ThrowTask, theta: np.ndarray, theta_dot: np.ndarray,
                  time: np.ndarray, velocity_reserve: float = 0.0,
                  least: list[tuple[np.ndarray, ...]] | None = None,
                  named: np.ndarray | None = None) -> LimitMargins:
    """The margins of motions theta, theta_dot (3, K, N) sampled at time (K, N), with
    velocity_reserve of each velocity limit kept free; `least` (`least_margins`) if they
    are computed already; the reasons of the motions `named` (K,) only (default: all)."""
    count = theta.shape[1]
    margins = (least if least is not None
               else least_margins(arm, task, theta, theta_dot, velocity_reserve))
    position, velocity, floor = (m[0] for m in margins)
    velocity = 1.0 + velocity
    reasons = [""] * count
    violated = (position < 0) | (velocity < 0) | (floor < 0)
    for k in np.flatnonzero(violated if named is None else violated & named).tolist():
        reasons[k] = _reason(arm, task, k, theta, theta_dot, time, margins, velocity[k],
                             velocity_reserve)
    return LimitMargins(position, velocity, floor, tuple(reasons))


def start_pose_reason(arm: ArmModel, task: ThrowTask, theta: np.ndarray,
                      singularity_margin: float) -> str:
    """Why the start pose theta (3,) cannot begin a throw ('' if it can)."""
    state = theta[:, None, None]
    margins = limit_margins(arm, task, state, np.zeros_like(state), np.zeros((1, 1)))
    base_clear = task.floor_height is None or arm.base_position[1] >= task.floor_height
    where = (f"task.start_position {list(task.start_position)} with orientation "
             f"{task.start_orientation}")
    if margins.reasons[0]:
        return f"{where}: {margins.reasons[0].replace(' at t = 0.000 s', '')}"
    if not base_clear:
        return (f"{where}: joint 1's axis at {arm.base_position[1]:.3f} m is below the floor "
                f"at {task.floor_height:g} m")
    elbow = abs(float(np.sin(theta[1])))
    if elbow < singularity_margin:
        return (f"{where}: the start pose has |sin theta_2| = {elbow:.3g}, within "
                f"planner.free.singularity_margin {singularity_margin:g} of a singular "
                "configuration")
    return ""


def _least(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least value over joints and samples per motion (K,), and its joint and sample."""
    flat = np.moveaxis(values, 0, -1).reshape(values.shape[1], -1)  # (K, N * 3)
    at = np.argmin(flat, axis=1)
    return flat[np.arange(len(at)), at], at % values.shape[0], at // values.shape[0]


def _reason(arm: ArmModel, task: ThrowTask, k: int, theta: np.ndarray, theta_dot: np.ndarray,
            time: np.ndarray, margins: list, velocity: float, reserve: float) -> str:
    (position, pj, pi), (_, vj, vi), (floor, fj, fi) = ((m[0][k], int(m[1][k]), int(m[2][k]))
                                                         for m in margins)
    if position < 0:
        value = float(arm.joint_positions(theta[:, k, pi])[pj])
        low, high = arm.position_limits[pj]
        return (f"joint {pj + 1} ({arm.joint_names[pj]}) position outside its "
                f"[{low:.4g}, {high:.4g}] rad limits: {value:.4g} rad at t = {time[k, pi]:.3f} s")
    if velocity < 0:
        kept = f" less the follow-through's {reserve:.0%}" if reserve else ""
        return (f"joint {vj + 1} ({arm.joint_names[vj]}) velocity over its "
                f"{arm.velocity_limits[vj]:.3g} rad/s limit{kept}: "
                f"{abs(theta_dot[vj, k, vi]):.3g} rad/s at t = {time[k, vi]:.3f} s")
    height = floor + task.floor_height + task.floor_clearance
    return (f"{POINT_NAMES[fj]} below the floor {task.floor_height:g} m plus clearance "
            f"{task.floor_clearance:g} m: {height:.3f} m at t = {time[k, fi]:.3f} s")


def reason_kind(reason: str) -> str:
    """A reason without its numbers (the part before ': '), to count reasons by kind."""
    return reason.split(": ")[0]
