"""The nonlinear plant: the arm under its plan's torques, then the ball in flight.

A batch of trials is integrated at once with classical RK4 (paper Sec. VI; compiled in
`throw_sim.kernel`):
feed-forward torques linearly interpolated between their samples, plus the arm's servo's
feedback on the plan's positions and velocities (`model.servo`: held between its
updates, saturated at the torque limits; none in the paper's open loop), applied by the
arm's actuators ((1 + k) tau + o), viscous friction from the arm model, Coulomb friction
-mu_c sign(theta_dot) per joint on the simulated state (eq. 50; the arm's own plus each
trial's), perturbed initial joint angles (eq. 59), release at t_r and a ballistic
flight until the ball descends through the landing height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.model.compiled import arm_arguments, run_kernel
from throw_planner.model.servo import feedback_torque, reference_state
from throw_planner.motion.ballistics import flight_time as descent_time
from throw_planner.motion.follow_through import FollowThrough
from throw_planner.motion.trajectory import ThrowMotion
from throw_planner.search.planner import ThrowPlan
from throw_sim.kernel import integrate


@dataclass(frozen=True)
class TorqueProgram:
    """Feed-forward torques tau_1..tau_N at equal steps; the release at sample
    release_index (default the last; later samples are the follow-through); the plan's
    joint positions and velocities at the samples, if known, for a servo to track."""

    torque: np.ndarray  # (N, 3)
    time_step: float
    start_theta: np.ndarray  # nominal theta(0), (3,)
    release_index: int | None = None
    reference: np.ndarray | None = None  # (N, 2, 3): theta, theta_dot per sample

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
        if self.reference is not None:
            reference = np.ascontiguousarray(self.reference, dtype=float)
            if reference.shape != (len(torque), 2, 3) or not np.all(np.isfinite(reference)):
                raise ValueError(f"reference must be ({len(torque)}, 2, 3) finite positions "
                                 f"and velocities, got shape {reference.shape}")
            object.__setattr__(self, "reference", reference)

    def in_joint_values(self, arm: ArmModel) -> TorqueProgram:
        """The program in the robot's own joint values (messages) from planar ones."""
        return self._mapped(arm, arm.joint_positions)

    def in_planar_angles(self, arm: ArmModel) -> TorqueProgram:
        """The program in planar angles (the plant's) from the robot's joint values."""
        return self._mapped(arm, arm.planar_angles)

    def _mapped(self, arm: ArmModel, positions) -> TorqueProgram:
        reference = None
        if self.reference is not None:
            reference = np.stack([positions(self.reference[:, 0].T).T,
                                  arm.joint_rates(self.reference[:, 1].T).T], axis=1)
        return replace(self, torque=arm.joint_rates(self.torque.T).T,
                       start_theta=positions(self.start_theta), reference=reference)

    @classmethod
    def from_motion(cls, motion: ThrowMotion, k: int = 0,
                    follow_through: FollowThrough | None = None) -> TorqueProgram:
        """The feed-forward torques of candidate k of a planned motion, and of its
        follow-through after the release if one is given."""
        samples = motion.candidate(k)
        torque = samples["torque"]
        reference = np.stack([samples["theta"], samples["theta_dot"]], axis=1)
        if follow_through is not None:
            torque = np.concatenate([torque, follow_through.torque.T])
            reference = np.concatenate([reference, np.stack(
                [follow_through.theta.T, follow_through.theta_dot.T], axis=1)])
        return cls(torque, float(motion.time_step[k]), samples["theta"][0],
                   len(samples["torque"]) - 1, reference)

    @classmethod
    def of_samples(cls, time_step: float, theta: np.ndarray, theta_dot: np.ndarray,
                   torque: np.ndarray) -> TorqueProgram:
        """The program of a sampled joint motion (3, N) each (an excitation): its torques,
        released at the last sample, the samples the reference."""
        return cls(np.asarray(torque).T, float(time_step), np.asarray(theta)[:, 0],
                   reference=np.stack([np.asarray(theta).T, np.asarray(theta_dot).T], axis=1))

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
                    release_delay: np.ndarray | float = 0.0,
                    torque_limits: np.ndarray | None = None) -> ThrowOutcome:
    """Integrate K throws from theta(0) = start + offset (K, 3) and fly the balls, each
    let go release_delay [s] after the program's release (negative: early); Coulomb
    friction mu_c per trial on every joint (a number or (K,)) or per trial and joint
    (K, 3). A closed-loop arm.servo tracks the program's reference, its commands
    saturated at torque_limits (3,) (0 or None: none), with at least one RK4 step per
    update (substeps raised to the servo's rate if it is faster)."""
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
    reference, gains, period = servo_arguments(arm, program, torque_limits)
    if period > 0:
        substeps = max(substeps, math.ceil(program.time_step / period - 1e-9))
    history = np.empty((len(program.torque) if record else 0, 2, 3, trials))
    final_theta, final_omega = run_kernel(  # one throw: on this thread, no wake-ups
        trials * len(program.torque), integrate, theta0, torque, program.time_step,
        substeps, np.ascontiguousarray(coulomb.T), np.clip(release_time, 0.0, program.end_time),
        *arm_arguments(arm), *arm_arguments(arm.released)[:2],
        program.torque, reference, gains, period, history)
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


def servo_arguments(arm: ArmModel, program: TorqueProgram,
                    torque_limits: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, float]:
    """The kernel's servo arguments: the reference (N, 2, 3), the gains (4, 3) [kp; kd;
    limit; 1 + k] and the update period (0: open loop); ValueError if a closed loop has no
    reference to track."""
    servo = arm.servo
    if servo.open_loop:
        return np.zeros((len(program.torque), 2, 3)), np.zeros((4, 3)), 0.0
    if program.reference is None:
        raise ValueError("a closed-loop servo (controller.type pd) needs the plan's joint "
                         "positions and velocities at every sample; the throw has torques only")
    limits = np.zeros(3) if torque_limits is None else np.asarray(torque_limits, dtype=float)
    limits = np.where(limits > 0, limits, np.inf)
    gains = np.stack([servo.kp, servo.kd, limits, 1.0 + np.asarray(arm.torque_gain)])
    return program.reference, gains, servo.period


def commanded_torque(arm: ArmModel, program: TorqueProgram, history: np.ndarray,
                     torque_limits: np.ndarray | None = None) -> np.ndarray:
    """What the servo commands at each sample of one recorded trial (history (N, 2, 3, 1)):
    the plan's torque plus its feedback on the state there (the held command when the
    servo updates at the samples), (N, 3); the plan's torques in open loop."""
    reference, gains, period = servo_arguments(arm, program, torque_limits)
    if period == 0:
        return program.torque
    plan = program.torque
    feedback = feedback_torque(plan, reference[:, 0] - history[:, 0, :, 0],
                               reference[:, 1] - history[:, 1, :, 0], *gains[:3], 1.0)
    return plan + feedback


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
                    coulomb_friction: np.ndarray, substeps: int = 1,
                    torque_limits: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """The kernel's RK4 in plain vectorized numpy, as a reference: (theta, theta_dot) (3, K)
    at the program's end, the arm without its payload after the release sample, its servo
    updated at the first step start on or after each multiple of its period."""
    theta = program.start_theta[:, None] + np.atleast_2d(initial_offset).T
    omega = np.zeros_like(theta)
    applied, coulomb = actuated(arm, program.torque, joint_coulomb(coulomb_friction,
                                                                    theta.shape[1]))
    coulomb = coulomb.T
    reference, gains, period = servo_arguments(arm, program, torque_limits)
    if period > 0:
        substeps = max(substeps, math.ceil(program.time_step / period - 1e-9))
    feedback, last_check = np.zeros_like(theta), -period
    h = program.time_step / substeps
    released = arm.released
    for i in range(len(program.torque) - 1):
        carrier = arm if i < program.release_index else released
        slope = (applied[i + 1] - applied[i]) / substeps
        for sub in range(substeps):
            s = sub / substeps
            now, tolerance = (i + s) * program.time_step, 1e-9 * program.time_step
            if period > 0 and (np.floor((now + tolerance) / period)
                               > np.floor((last_check + tolerance) / period)):
                position, velocity = (value[:, None] for value in reference_state(
                    *reference[i], *reference[i + 1], program.time_step, s))
                plan = (program.torque[i] + s * (program.torque[i + 1] - program.torque[i]))
                feedback = feedback_torque(plan[:, None], position - theta, velocity - omega,
                                           *(g[:, None] for g in gains))
            last_check = now
            tau0 = applied[i] + slope * sub
            tau_half = (tau0 + 0.5 * slope)[:, None] + feedback
            tau1 = (tau0 + slope)[:, None] + feedback
            tau0 = tau0[:, None] + feedback
            k1v = arm_acceleration(carrier, theta, omega, tau0, coulomb)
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
