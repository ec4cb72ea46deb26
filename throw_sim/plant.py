"""The nonlinear plant: the arm under open-loop torques, then the ball in flight.

A batch of trials is integrated at once with classical RK4 (paper Sec. VI; compiled in
`throw_sim.kernel`):
feed-forward torques linearly interpolated between their samples and applied by the
arm's actuators ((1 + k) tau + o), viscous friction from the arm model, Coulomb friction
-mu_c sign(theta_dot) per joint on the simulated state (eq. 50; the arm's own plus each
trial's), perturbed initial joint angles (eq. 59), release at t_r and a ballistic
flight until the ball descends through the landing height.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.model.compiled import arm_arguments, run_kernel
from throw_planner.motion.ballistics import flight_time as descent_time
from throw_planner.motion.follow_through import FollowThrough
from throw_planner.motion.trajectory import ThrowMotion
from throw_planner.search.planner import ThrowPlan
from throw_sim.kernel import integrate


@dataclass(frozen=True)
class TorqueProgram:
    """Feed-forward torques tau_1..tau_N at equal steps; the release at sample
    release_index (default the last; later samples are the follow-through)."""

    torque: np.ndarray  # (N, 3)
    time_step: float
    start_theta: np.ndarray  # nominal theta(0), (3,)
    release_index: int | None = None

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
        object.__setattr__(self, "torque", np.ascontiguousarray(torque))
        object.__setattr__(self, "start_theta", np.asarray(self.start_theta, dtype=float))
        last = len(torque) - 1
        index = last if self.release_index is None else self.release_index
        if not 1 <= index <= last:
            raise ValueError(f"release_index must be within the program's samples 1..{last}, "
                             f"got {index}")
        object.__setattr__(self, "release_index", int(index))

    def in_joint_values(self, arm: ArmModel) -> TorqueProgram:
        """The program in the robot's own joint values (messages) from planar ones."""
        return replace(self, torque=arm.joint_rates(self.torque.T).T,
                       start_theta=arm.joint_positions(self.start_theta))

    def in_planar_angles(self, arm: ArmModel) -> TorqueProgram:
        """The program in planar angles (the plant's) from the robot's joint values."""
        return replace(self, torque=arm.joint_rates(self.torque.T).T,
                       start_theta=arm.planar_angles(self.start_theta))

    @classmethod
    def from_motion(cls, motion: ThrowMotion, k: int = 0,
                    follow_through: FollowThrough | None = None) -> TorqueProgram:
        """The feed-forward torques of candidate k of a planned motion, and of its
        follow-through after the release if one is given."""
        samples = motion.candidate(k)
        torque = samples["torque"]
        if follow_through is not None:
            torque = np.concatenate([torque, follow_through.torque.T])
        return cls(torque, float(motion.time_step[k]), samples["theta"][0],
                   len(samples["torque"]) - 1)

    @classmethod
    def of_plan(cls, plan: ThrowPlan) -> TorqueProgram:
        """A plan's torques through its follow-through, released at the plan's release."""
        return cls.from_motion(plan.evaluation.motion, 0, plan.follow_through)

    @property
    def release_time(self) -> float:
        return self.time_step * self.release_index

    @property
    def end_time(self) -> float:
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

    def select(self, trials: np.ndarray | slice) -> ThrowOutcome:
        """The per-trial results of these trials (a mask, indices or a slice)."""
        return ThrowOutcome(*(getattr(self, name)[trials] for name in TRIAL_FIELDS))

    @classmethod
    def concatenate(cls, outcomes: list[ThrowOutcome]) -> ThrowOutcome:
        """The per-trial results of several batches, in order."""
        return cls(*(np.concatenate([getattr(o, name) for o in outcomes])
                     for name in TRIAL_FIELDS))


TRIAL_FIELDS = ("release_position", "release_velocity", "landing_x", "flight_time", "failed")
"""ThrowOutcome's arrays over trials."""


def simulate_throws(arm: ArmModel, program: TorqueProgram, initial_offset: np.ndarray,
                    coulomb_friction: np.ndarray | float = 0.0, substeps: int = 1,
                    record: bool = False, landing_height: float = 0.0,
                    release_delay: np.ndarray | float = 0.0) -> ThrowOutcome:
    """Integrate K throws from theta(0) = start + offset (K, 3) and fly the balls, each
    let go release_delay [s] after the program's release (negative: early); Coulomb
    friction mu_c per trial on every joint (a number or (K,)) or per trial and joint
    (K, 3)."""
    if substeps < 1:
        raise ValueError(f"substeps must be at least 1, got {substeps}")
    offset = np.atleast_2d(np.asarray(initial_offset, dtype=float))
    trials = offset.shape[0]
    coulomb = joint_coulomb(coulomb_friction, trials)
    release_time = program.release_time + np.array(
        np.broadcast_to(np.asarray(release_delay, dtype=float), (trials,)))
    tolerance = 1e-9 * program.time_step
    if not np.all(np.isfinite(release_time)) or np.any(
            (release_time < -tolerance) | (release_time > program.end_time + tolerance)):
        raise ValueError(f"release_delay must keep the release within the program "
                         f"[{-program.release_time:g}, "
                         f"{program.end_time - program.release_time:g}] s")
    theta0 = program.start_theta[None, :] + offset
    torque, coulomb = actuated(arm, program.torque, coulomb)
    history = np.empty((len(program.torque) if record else 0, 2, 3, trials))
    final_theta, final_omega = run_kernel(  # one throw: on this thread, no wake-ups
        trials * len(program.torque), integrate, theta0, torque, program.time_step,
        substeps, np.ascontiguousarray(coulomb.T), np.clip(release_time, 0.0, program.end_time),
        *arm_arguments(arm), *arm_arguments(replace(arm, payload_mass=0.0))[:2], history)
    theta, theta_dot = final_theta.T, final_omega.T
    with np.errstate(all="ignore"):
        position = arm.tip_position(theta)
        velocity = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_dot)
        flight_time, landing = ballistic_landing(position, velocity, arm.gravity,
                                                 landing_height)
    failed = ~np.isfinite(landing) | (position[1] < 0) | ~np.all(np.isfinite(theta_dot), axis=0)
    landing = np.where(failed, np.nan, landing)
    return ThrowOutcome(position.T, velocity.T, landing, np.where(failed, np.nan, flight_time),
                        failed, history if record else None)


def actuated(arm: ArmModel, command: np.ndarray,
             coulomb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The torques (N, 3) the arm's actuators apply for commanded ones, (1 + k) tau + o,
    and each trial's Coulomb friction (K, 3) with the arm's own added."""
    if not arm.actuated:
        return command, coulomb
    return (np.ascontiguousarray(command * (1.0 + np.asarray(arm.torque_gain))
                                 + np.asarray(arm.torque_offset)),
            coulomb + np.asarray(arm.coulomb_friction))


def joint_coulomb(coulomb_friction: np.ndarray | float, trials: int) -> np.ndarray:
    """Each trial's mu_c per joint (K, 3) from a number, (K,) or (K, 3); checked."""
    coulomb = np.asarray(coulomb_friction, dtype=float)
    if coulomb.ndim < 2:
        coulomb = np.broadcast_to(coulomb, (trials,))[:, None]
    try:
        coulomb = np.array(np.broadcast_to(coulomb, (trials, 3)))
    except ValueError:
        raise ValueError(f"coulomb_friction must be a number, one per trial or (trials, 3), "
                         f"got shape {coulomb.shape} for {trials} trials") from None
    if np.any(coulomb < 0) or not np.all(np.isfinite(coulomb)):
        raise ValueError("coulomb_friction must be finite and non-negative")
    return coulomb


def arm_acceleration(arm: ArmModel, theta: np.ndarray, theta_dot: np.ndarray,
                     torque: np.ndarray, coulomb: np.ndarray | float) -> np.ndarray:
    """theta_ddot with Coulomb friction -mu_c sign(theta_dot) (eqs 18, 50), in numpy;
    coulomb broadcasts against theta_dot (3, K)."""
    return arm.forward_dynamics(theta, theta_dot, torque - coulomb * np.sign(theta_dot))


def integrate_numpy(arm: ArmModel, program: TorqueProgram, initial_offset: np.ndarray,
                    coulomb_friction: np.ndarray, substeps: int = 1) -> tuple[np.ndarray, ...]:
    """The kernel's RK4 in plain vectorized numpy, as a reference: (theta, theta_dot) (3, K)
    at the program's end, the arm without its payload after the release sample."""
    theta = program.start_theta[:, None] + np.atleast_2d(initial_offset).T
    omega = np.zeros_like(theta)
    applied, coulomb = actuated(arm, program.torque, joint_coulomb(coulomb_friction,
                                                                    theta.shape[1]))
    coulomb = coulomb.T
    h = program.time_step / substeps
    released = replace(arm, payload_mass=0.0)
    for i in range(len(program.torque) - 1):
        carrier = arm if i < program.release_index else released
        slope = (applied[i + 1] - applied[i]) / substeps
        for sub in range(substeps):
            tau0 = applied[i] + slope * sub
            tau_half, tau1 = (tau0 + 0.5 * slope)[:, None], (tau0 + slope)[:, None]
            k1v = arm_acceleration(carrier, theta, omega, tau0[:, None], coulomb)
            k2x = omega + 0.5 * h * k1v
            k2v = arm_acceleration(carrier, theta + 0.5 * h * omega, k2x, tau_half, coulomb)
            k3x = omega + 0.5 * h * k2v
            k3v = arm_acceleration(carrier, theta + 0.5 * h * k2x, k3x, tau_half, coulomb)
            k4x = omega + h * k3v
            k4v = arm_acceleration(carrier, theta + h * k3x, k4x, tau1, coulomb)
            theta = theta + h / 6 * (omega + 2 * k2x + 2 * k3x + k4x)
            omega = omega + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return theta, omega


def ballistic_landing(position: np.ndarray, velocity: np.ndarray, gravity: float,
                      height: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Flight time and landing x of a ball from (x, y), (vx, vy) down through y = height."""
    time = descent_time(position, velocity, gravity, height)
    return time, position[0] + velocity[0] * time


def flight_path(release_position: np.ndarray, release_velocity: np.ndarray, gravity: float,
                times: np.ndarray) -> np.ndarray:
    """Ball positions (len(times), 2) at times after release."""
    times = np.asarray(times, dtype=float)[:, None]
    return (np.asarray(release_position)[None] + np.asarray(release_velocity)[None] * times
            + np.array([0.0, -0.5 * gravity]) * times**2)
