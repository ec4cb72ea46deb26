"""The nonlinear plant: the arm under open-loop torques, then the ball in flight.

A batch of trials is integrated at once with classical RK4 (paper Sec. VI):
feed-forward torques linearly interpolated between their samples, viscous friction
from the arm model, Coulomb friction -mu_c sign(theta_dot) on the simulated state
(eq. 50), perturbed initial joint angles (eq. 59), release at t_r and a ballistic
flight to y = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throw_planner.arm import ArmModel
from throw_planner.motion import ThrowMotion


@dataclass(frozen=True)
class TorqueProgram:
    """Feed-forward torques tau_1..tau_N at equal steps, release at the last sample."""

    torque: np.ndarray  # (N, 3)
    time_step: float
    start_theta: np.ndarray  # nominal theta(0), (3,)

    def __post_init__(self) -> None:
        torque = np.asarray(self.torque, dtype=float)
        if torque.ndim != 2 or torque.shape[1] != 3 or torque.shape[0] < 2:
            raise ValueError(f"torque must be (N >= 2, 3), got shape {torque.shape}")
        if not np.all(np.isfinite(torque)):
            raise ValueError("torque must be finite")
        if not np.isfinite(self.time_step) or self.time_step <= 0:
            raise ValueError(f"time_step must be positive, got {self.time_step}")
        if np.shape(self.start_theta) != (3,) or not np.all(np.isfinite(self.start_theta)):
            raise ValueError("start_theta must be 3 finite joint angles")
        object.__setattr__(self, "torque", torque)
        object.__setattr__(self, "start_theta", np.asarray(self.start_theta, dtype=float))

    @classmethod
    def from_motion(cls, motion: ThrowMotion, k: int = 0) -> TorqueProgram:
        """The feed-forward torques of candidate k of a planned motion."""
        samples = motion.candidate(k)
        return cls(samples["torque"], float(motion.time_step[k]), samples["theta"][0])

    @property
    def release_time(self) -> float:
        return self.time_step * (len(self.torque) - 1)


@dataclass(frozen=True)
class ThrowOutcome:
    """Per-trial results of a batch of throws, arrays over trials (K,)."""

    release_position: np.ndarray  # (K, 2)
    release_velocity: np.ndarray  # (K, 2)
    landing_x: np.ndarray  # NaN for failed trials
    flight_time: np.ndarray
    failed: np.ndarray  # bool: diverged, or released below the ground
    joint_trajectory: np.ndarray | None = None  # (N, 2, 3, K): theta, theta_dot per sample


def arm_acceleration(arm: ArmModel, theta: np.ndarray, theta_dot: np.ndarray,
                     torque: np.ndarray, coulomb: np.ndarray) -> np.ndarray:
    """theta_ddot of the plant with Coulomb friction -mu_c sign(theta_dot) (eqs 18, 50)."""
    return arm.forward_dynamics(theta, theta_dot, torque - coulomb * np.sign(theta_dot))


def simulate_throws(arm: ArmModel, program: TorqueProgram, initial_offset: np.ndarray,
                    coulomb_friction: np.ndarray | float = 0.0, substeps: int = 1,
                    record: bool = False) -> ThrowOutcome:
    """Integrate K throws from theta(0) = start + offset (K, 3) and fly the balls."""
    if substeps < 1:
        raise ValueError(f"substeps must be at least 1, got {substeps}")
    offset = np.atleast_2d(np.asarray(initial_offset, dtype=float))
    trials = offset.shape[0]
    coulomb = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (trials,))
    if np.any(coulomb < 0) or not np.all(np.isfinite(coulomb)):
        raise ValueError("coulomb_friction must be finite and non-negative")
    theta = program.start_theta[:, None] + offset.T
    theta_dot = np.zeros_like(theta)
    h = program.time_step / substeps
    torque = program.torque.T[:, :, None]  # (3, N, 1)
    history = [] if record else None
    with np.errstate(all="ignore"):
        for i in range(len(program.torque) - 1):
            if record:
                history.append((theta.copy(), theta_dot.copy()))
            start, slope = torque[:, i], (torque[:, i + 1] - torque[:, i]) / substeps
            for j in range(substeps):
                tau0, tau_half, tau1 = (start + slope * (j + f) for f in (0.0, 0.5, 1.0))
                k1v = arm_acceleration(arm, theta, theta_dot, tau0, coulomb)
                k1x = theta_dot
                k2x = theta_dot + 0.5 * h * k1v
                k2v = arm_acceleration(arm, theta + 0.5 * h * k1x, k2x, tau_half, coulomb)
                k3x = theta_dot + 0.5 * h * k2v
                k3v = arm_acceleration(arm, theta + 0.5 * h * k2x, k3x, tau_half, coulomb)
                k4x = theta_dot + h * k3v
                k4v = arm_acceleration(arm, theta + h * k3x, k4x, tau1, coulomb)
                theta = theta + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
                theta_dot = theta_dot + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if record:
            history.append((theta.copy(), theta_dot.copy()))
        position = arm.tip_position(theta)
        velocity = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_dot)
        flight_time, landing = ballistic_landing(position, velocity, arm.gravity)
    failed = ~np.isfinite(landing) | (position[1] < 0) | ~np.all(np.isfinite(theta_dot), axis=0)
    landing = np.where(failed, np.nan, landing)
    trajectory = np.array([np.stack(state) for state in history]) if record else None
    return ThrowOutcome(position.T, velocity.T, landing, np.where(failed, np.nan, flight_time),
                        failed, trajectory)


def ballistic_landing(position: np.ndarray, velocity: np.ndarray,
                      gravity: float) -> tuple[np.ndarray, np.ndarray]:
    """Flight time and landing x of a ball from (x, y), (vx, vy) to y = 0."""
    vy = velocity[1]
    flight_time = (vy + np.sqrt(vy * vy + 2.0 * gravity * position[1])) / gravity
    return flight_time, position[0] + velocity[0] * flight_time


def flight_path(release_position: np.ndarray, release_velocity: np.ndarray, gravity: float,
                times: np.ndarray) -> np.ndarray:
    """Ball positions (len(times), 2) at times after release."""
    times = np.asarray(times, dtype=float)[:, None]
    return (np.asarray(release_position)[None] + np.asarray(release_velocity)[None] * times
            + np.array([0.0, -0.5 * gravity]) * times**2)
