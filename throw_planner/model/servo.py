"""The joint servo a real arm runs around its plan (beyond the paper's open loop).

ros2_control's joint_trajectory_controller on an effort interface commands, per joint,

    tau = tau_plan + kp (q_d - q) + kd (q_dot_d - q_dot),

updated `rate` times a second and held in between (zero-order hold), saturated at the
torque limits by the drive. The planner plans within (1 - torque_reserve) of each limit,
so that the feedback has the rest. kp = kd = 0 is the paper's open loop.

Linearized along the plan (q = q_d nominally), the feedback is a joint stiffness
K = (1 + k) kp and damping D = (1 + k) kd in the actuators' units. The hold of period T
delays it by T / 2 on average: delta tau = -K (delta q - T/2 delta q_dot) - D (delta q_dot
- T/2 delta q_ddot) to first order in T, i.e. stiffness K, damping D - K T/2 and an
inertia smaller by D T/2 (`loop_gains`); the closed loop's F1, F2 and M^-1 (eqs 21, 22)
follow. (The last term is why a hold destabilizes a derivative gain near D T = 2 M.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from throw_planner.model.arm import ArmModel

CONTROLLER_TYPES = ("open_loop", "pd")


@dataclass(frozen=True)
class JointServo:
    """PD gains per planar joint (the robot's joint values' gains: a joint sign does not
    change them), the update rate and the planner's torque reserve."""

    kp: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [Nm/rad]
    kd: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [Nm s/rad]
    rate: float = 1000.0  # command updates per second [Hz]
    torque_reserve: float = 0.0  # fraction of each torque limit kept for the feedback

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            gains = tuple(float(v) for v in getattr(self, name))
            if len(gains) != 3 or any(not np.isfinite(v) or v < 0 for v in gains):
                raise ValueError(f"controller.{name} must be 3 non-negative gains, got "
                                 f"{list(getattr(self, name))}")
            object.__setattr__(self, name, gains)
        if not np.isfinite(self.rate) or self.rate <= 0:
            raise ValueError(f"controller.rate must be positive, got {self.rate}")
        if not 0.0 <= self.torque_reserve < 1.0:
            raise ValueError(f"controller.torque_reserve must be in [0, 1), got "
                             f"{self.torque_reserve}")

    @property
    def open_loop(self) -> bool:
        return not any(self.kp) and not any(self.kd)

    @property
    def period(self) -> float:
        """The hold between command updates [s]."""
        return 1.0 / self.rate

    def scaled(self, factor: float) -> JointServo:
        """The servo with both gains times factor (a gain sweep)."""
        return JointServo(tuple(factor * v for v in self.kp), tuple(factor * v for v in self.kd),
                          self.rate, self.torque_reserve)

    def planning_limits(self, torque_limits: np.ndarray) -> np.ndarray:
        """The torque limits a plan keeps: the reserve left for the feedback."""
        return np.asarray(torque_limits, dtype=float) * (1.0 - self.torque_reserve)


def with_gain_scale(arm: ArmModel, gain_scale: float | None) -> ArmModel:
    """The arm with its servo's gains times gain_scale (a gain sweep; 0: open loop; None:
    the arm as it is); ValueError says what is wrong."""
    if gain_scale is None:
        return arm
    if not np.isfinite(gain_scale) or gain_scale < 0:
        raise ValueError(f"gain_scale must be finite and non-negative, got {gain_scale}")
    if gain_scale > 0 and arm.servo.open_loop:
        raise ValueError("gain_scale scales the servo's gains: controller.type is open_loop")
    return replace(arm, servo=arm.servo.scaled(gain_scale))


def loop_gains(servo: JointServo, torque_gain) -> np.ndarray:
    """What the held feedback adds to the linearization per joint (3, 3): its stiffness on
    d tau / d theta, its damping on d tau / d theta_dot and the inertia it takes from the
    mass matrix's diagonal, K, D - K T/2, D T/2 (see the module; zeros in open loop)."""
    if servo.open_loop:
        return np.zeros((3, 3))
    gain = 1.0 + np.asarray(torque_gain, dtype=float)
    stiffness, damping = gain * np.asarray(servo.kp), gain * np.asarray(servo.kd)
    half_hold = 0.5 * servo.period
    return np.stack([stiffness, damping - half_hold * stiffness, half_hold * damping])


def reference_state(theta_now, theta_dot_now, theta_next, theta_dot_next, time_step, s):
    """The plan's joint position and velocity at the fraction s of a sample interval, by
    cubic Hermite interpolation of its samples (what a trajectory controller samples
    between points). Plain arithmetic: numpy arrays or scalars (the plant's kernel)."""
    s2, s3 = s * s, s * s * s
    position = ((2.0 * s3 - 3.0 * s2 + 1.0) * theta_now + (s3 - 2.0 * s2 + s) * time_step
                * theta_dot_now + (3.0 * s2 - 2.0 * s3) * theta_next
                + (s3 - s2) * time_step * theta_dot_next)
    velocity = ((6.0 * s2 - 6.0 * s) * (theta_now - theta_next) / time_step
                + (3.0 * s2 - 4.0 * s + 1.0) * theta_dot_now + (3.0 * s2 - 2.0 * s)
                * theta_dot_next)
    return position, velocity


def feedback_torque(plan_command, position_error, velocity_error, kp, kd, limit, gain):
    """What the feedback adds to the applied torque: (1 + k) (sat(tau_plan + kp e +
    kd e_dot) - tau_plan), sat at +-limit (commanded units). Plain arithmetic, as above."""
    command = np.minimum(np.maximum(plan_command + kp * position_error + kd * velocity_error,
                                    -limit), limit)
    return gain * (command - plan_command)
