"""Translation between the core's dataclasses and the suite's ROS messages."""

from __future__ import annotations

import math
from array import array
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from throw_cell.calibration import (
    identification_summary,
    identified_parameters,
    parameter_file_text,
)
from throw_cell.serialized import with_points
from throw_interfaces.action import Identify
from throw_interfaces.msg import ModelPerturbation, UncertaintySource
from throw_interfaces.msg import ThrowPlan as ThrowPlanMsg
from throw_planner.model.arm import JOINT_COUNT, ArmModel
from throw_planner.model.identification import Identification
from throw_planner.model.servo import JointServo
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.planner import ThrowPlan
from throw_sim.plant import TorqueProgram, flight_path
from throw_sim.prediction import landing_prediction

STEP_TOLERANCE = 1e-6  # [s]: time_from_start carries nanoseconds
SAMPLE_FIELDS = ("positions", "velocities", "accelerations", "efforts")  # ThrowPlan's flat
# arrays, in plan_samples' order
# ModelPerturbation's per-joint fields by the budget's source kinds (model_sensitivity)
PER_JOINT_FIELDS = {"link_mass": "link_mass_offset", "link_length": "link_length_offset",
                    "viscous_friction": "viscous_friction_offset",
                    "torque_gain": "torque_gain", "torque_offset": "torque_offset"}


def duration(seconds: float) -> Duration:
    sec, nanosec = _sec_nanosec(seconds)
    return Duration(sec=sec, nanosec=nanosec)


def stamp(seconds: float) -> Time:
    sec, nanosec = _sec_nanosec(seconds)
    return Time(sec=sec, nanosec=nanosec)


def set_stamp(time: Time, seconds: float) -> None:
    """Set a Time message in place (cheaper than a new one per sample)."""
    time.sec, time.nanosec = _sec_nanosec(seconds)


def _sec_nanosec(seconds: float) -> tuple[int, int]:
    return divmod(round(seconds * 1e9), 1_000_000_000)


STAMP_FIELDS = {"header.stamp.sec": ("int32", 1), "header.stamp.nanosec": ("uint32", 1)}
"""A header's stamp for `serialized.MessageBatch` (kind, length), as `stamp_fields` fills."""


def stamp_fields(seconds: np.ndarray) -> dict[str, np.ndarray]:
    """header.stamp.sec and .nanosec of many stamps, as `set_stamp` rounds them."""
    sec, nanosec = np.divmod(np.rint(np.asarray(seconds) * 1e9).astype(np.int64),
                             1_000_000_000)
    return {"header.stamp.sec": sec, "header.stamp.nanosec": nanosec}


def seconds(value: Duration | Time) -> float:
    return value.sec + value.nanosec * 1e-9


def plan_samples(plan: ThrowPlan, arm: ArmModel) -> tuple[np.ndarray, np.ndarray]:
    """A plan's sample times (N,) and values (N, 12: q, q_dot, q_ddot, torque in the
    robot's own joint values, `ArmModel.joint_positions`), its motion's and then its
    follow-through's (the arm brakes to rest at the last), every motion time step from 0."""
    samples = plan.evaluation.motion.candidate(0)
    braking = plan.follow_through
    release_time = float(samples["time"][-1])
    times = np.concatenate([samples["time"], release_time + braking.time_step * np.arange(
        1, braking.theta.shape[1] + 1)])
    planar = [np.vstack([samples[name], getattr(braking, name).T]).T
              for name in ("theta", "theta_dot", "theta_ddot", "torque")]
    values = np.hstack([arm.joint_positions(planar[0]).T,
                        *(arm.joint_rates(rates).T for rates in planar[1:])])
    return times, values


def joint_trajectory(plan: ThrowPlan, arm: ArmModel) -> JointTrajectory:
    """One point per sample of a plan (`plan_samples`); torques in effort."""
    return _trajectory(*plan_samples(plan, arm), list(arm.joint_names))


def _trajectory(times: np.ndarray, values: np.ndarray,
                joint_names: list[str]) -> JointTrajectory:
    # one conversion to Python floats for every point (per point, four would cost a third
    # of building the message), and the stamps rounded as `duration` rounds them
    rows = values.tolist()
    sec, nanosec = _point_stamps(times)
    trajectory = JointTrajectory(joint_names=list(joint_names))
    trajectory.points = [_point(row, s, n)
                         for row, s, n in zip(rows, sec.tolist(), nanosec.tolist(), strict=True)]
    return trajectory


def _point_stamps(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sec and nanosec of each time, rounded as `duration` rounds them."""
    return np.divmod(np.rint(times * 1e9).astype(np.int64), 1_000_000_000)


_CHECK_FIELDS = JointTrajectoryPoint()._check_fields  # ROS_PYTHON_CHECK_FIELDS, as read


def _point(row: list[float], sec: int, nanosec: int) -> JointTrajectoryPoint:
    """JointTrajectoryPoint(positions=row[0:3], velocities=row[3:6], accelerations=row[6:9],
    effort=row[9:12], time_from_start=Duration(sec, nanosec)) in a third of the time: the
    slots set as the generated constructor and setters set them, without their per-call
    work (a plan has up to ~800 points; test_interfaces holds both equal). With field
    checks on (ROS_PYTHON_CHECK_FIELDS=1), the constructor itself."""
    if _CHECK_FIELDS:
        return JointTrajectoryPoint(
            check_fields=True, positions=row[0:3], velocities=row[3:6],
            accelerations=row[6:9], effort=row[9:12],
            time_from_start=Duration(check_fields=True, sec=sec, nanosec=nanosec))
    point = JointTrajectoryPoint.__new__(JointTrajectoryPoint)
    point._check_fields = False
    point._positions = array("d", row[0:3])
    point._velocities = array("d", row[3:6])
    point._accelerations = array("d", row[6:9])
    point._effort = array("d", row[9:12])
    stamp = Duration.__new__(Duration)
    stamp._check_fields, stamp._sec, stamp._nanosec = False, sec, nanosec
    point._time_from_start = stamp
    return point


def torque_program(trajectory: JointTrajectory, release_time: float = 0.0) -> TorqueProgram:
    """The simulator's input from a trajectory message, released at the point of
    release_time (0: the last point); ValueError says what is wrong."""
    points = trajectory.points
    if len(trajectory.joint_names) not in (0, 3):
        raise ValueError(f"trajectory has {len(trajectory.joint_names)} joint names, "
                         "the arm has 3 joints")
    if len(points) < 3:
        raise ValueError(f"trajectory needs at least 3 points, got {len(points)}")
    for k, point in enumerate(points):
        if len(point.effort) != 3:
            raise ValueError(f"trajectory point {k} has {len(point.effort)} efforts, "
                             "expected 3 torques")
    if len(points[0].positions) != 3:
        raise ValueError("trajectory point 0 needs the 3 start joint positions")
    torque = np.array([point.effort for point in points], dtype=float)
    times = np.array([seconds(point.time_from_start) for point in points])
    steps = np.diff(times)
    if times[0] != 0.0 or np.any(steps <= 0):
        raise ValueError("trajectory times must start at 0 and increase")
    time_step = (times[-1] - times[0]) / (len(times) - 1)
    if np.max(np.abs(steps - time_step)) > STEP_TOLERANCE:
        raise ValueError("trajectory points must be at equal time steps")
    reference = None
    if all(len(point.positions) == 3 and len(point.velocities) == 3 for point in points):
        reference = np.stack([[point.positions for point in points],
                              [point.velocities for point in points]], axis=1)
    return _program(torque, float(time_step), np.array(points[0].positions, dtype=float),
                    release_time, "trajectory point", "trajectory start positions", reference)


def goal_program(goal) -> TorqueProgram:
    """The simulator's input from an ExecuteThrow goal: its trajectory, or with an empty
    one its compact torques; ValueError says what is wrong."""
    if goal.trajectory.points:
        return torque_program(goal.trajectory, goal.release_time)
    return compact_program(goal, "a goal without trajectory")


def compact_program(goal, kind: str = "a goal") -> TorqueProgram:
    """The program of a goal's compact fields (`compact_torques`: an ExecuteThrow goal
    without trajectory, an ExecuteTrials goal); ValueError says what is wrong (of
    `kind`)."""
    efforts = np.asarray(goal.efforts, dtype=float)
    if not _whole_samples(efforts):
        raise ValueError(f"{kind} needs efforts for 3 or more samples of 3 joints, got "
                         f"{len(efforts)} values")
    return _flat_program(efforts, goal.time_step, "time_step", goal.start_positions,
                         "start_positions", goal.release_time,
                         flat_reference(goal.positions, goal.velocities, len(efforts)))


def compact_torques(program: TorqueProgram) -> dict:
    """ExecuteThrow (without a trajectory) and ExecuteTrials goal fields of a program (its
    reference, if it has one, in positions and velocities)."""
    fields = {"efforts": array("d", program.torque.tobytes()), "time_step": program.time_step,
              "start_positions": program.start_theta.tolist(),
              "release_time": program.release_time}
    if program.reference is not None:
        fields["positions"] = array("d", np.ascontiguousarray(program.reference[:, 0]).tobytes())
        fields["velocities"] = array("d", np.ascontiguousarray(program.reference[:, 1]).tobytes())
    return fields


def flat_reference(positions, velocities, values: int) -> np.ndarray | None:
    """The reference (N, 2, 3) of flat positions and velocities as long as the flat efforts
    (`values` of them), None if both are empty; ValueError if not as long."""
    if not len(positions) and not len(velocities):
        return None
    if len(positions) != values or len(velocities) != values:
        raise ValueError(f"positions and velocities must be as long as efforts ({values}) or "
                         f"empty, got {len(positions)} and {len(velocities)}")
    return np.stack([np.asarray(positions, dtype=float).reshape(-1, 3),
                     np.asarray(velocities, dtype=float).reshape(-1, 3)], axis=1)


def servo_override(arm: ArmModel, kp, kd) -> ArmModel:
    """The arm with a goal's servo gains (3 each; both empty: the arm's own; zeros: open
    loop); ValueError says what is wrong."""
    if not len(kp) and not len(kd):
        return arm
    if len(kp) != 3 or len(kd) != 3:
        raise ValueError(f"controller_kp and controller_kd must have 3 gains each or be "
                         f"empty, got {len(kp)} and {len(kd)}")
    return replace(arm, servo=JointServo(tuple(kp), tuple(kd), arm.servo.rate,
                                         arm.servo.torque_reserve))


def _program(torque: np.ndarray, time_step: float, start: np.ndarray, release_time: float,
             sample: str, start_name: str, reference: np.ndarray | None = None) -> TorqueProgram:
    if not np.all(np.isfinite(torque)):
        bad = int(np.argwhere(~np.isfinite(torque))[0, 0])
        raise ValueError(f"{sample} {bad} has a non-finite torque")
    if not np.all(np.isfinite(start)):
        raise ValueError(f"{start_name} must be finite")
    if not math.isfinite(release_time) or release_time < 0:
        raise ValueError(f"release_time must be 0 (last point) or positive, got {release_time}")
    last = len(torque) - 1
    release_index = last
    if release_time:
        release_index = round(release_time / time_step)
        if (abs(release_index * time_step - release_time) > STEP_TOLERANCE
                or not 1 <= release_index <= last):
            raise ValueError(f"release_time {release_time} s is not the time of a point after "
                             f"the first (0 to {last * time_step:.6g} s every {time_step:.6g} s)")
    if reference is not None and not np.all(np.isfinite(reference)):
        raise ValueError("the positions and velocities must be finite")
    return TorqueProgram(torque, float(time_step), start, release_index, reference)


def model_perturbation(values: Mapping[str, float]) -> ModelPerturbation:
    """A trial's model errors (by the budget's source names; missing: 0) as a message."""
    message = ModelPerturbation(payload_mass_offset=float(values.get("payload_mass", 0.0)),
                                release_delay=float(values.get("release_delay", 0.0)))
    for kind, name in PER_JOINT_FIELDS.items():
        setattr(message, name, [float(values.get(f"{kind}_{j + 1}", 0.0))
                                for j in range(JOINT_COUNT)])
    return message


def perturbation_values(message: ModelPerturbation) -> dict[str, float]:
    """The model errors of a message by the budget's source names."""
    values = {f"{kind}_{j + 1}": float(getattr(message, name)[j])
              for kind, name in PER_JOINT_FIELDS.items() for j in range(JOINT_COUNT)}
    values["payload_mass"] = message.payload_mass_offset
    values["release_delay"] = message.release_delay
    return values


def identify_result(identification: Identification, bags: list[Path]) -> Identify.Result:
    """The identify action's result: every identified quantity with its interval, and
    the arm.* and uncertainty.* parameters for the planner."""
    from rclpy.parameter import Parameter

    summary = identification_summary(identification)
    rows = summary["parameters"]
    return Identify.Result(
        success=True, message=f"identified from {identification.throws} throws",
        throws=identification.throws, samples=identification.samples,
        names=[row["name"] for row in rows], values=[row["value"] for row in rows],
        stds=[row["std"] for row in rows],
        interval_low=[row["interval_95"][0] for row in rows],
        interval_high=[row["interval_95"][1] for row in rows],
        one_way=list(identification.one_way),
        residual_rms=identification.residual_rms.tolist(),
        parameters=[Parameter(name, value=value).to_parameter_msg() for name, value in
                    identified_parameters(identification).items()],
        parameter_file=parameter_file_text(identification, bags))


def optional(values) -> float | None:
    """The value of an optional field (a sequence of at most one), or None if it is empty."""
    return values[0] if len(values) else None


def fill_fields(message, values: dict, names: tuple[str, ...]) -> None:
    """Set the message's fields of these names from a summary of the same keys."""
    for name in names:
        setattr(message, name, values[name])


def _release(plan: ThrowPlan) -> tuple[np.ndarray, np.ndarray]:
    release = plan.evaluation.motion.release
    return release.position[:, 0], release.velocity[:, 0]


def plan_message(plan: ThrowPlan, task: ThrowTask, arm: ArmModel, header: Header,
                 points: bool = True, drive_limits: np.ndarray | None = None) -> ThrowPlanMsg:
    """The ThrowPlan message of a planned throw (its prediction with the drives' limits);
    without its trajectory points (compact: its samples in the flat arrays alone) unless
    `points`."""
    summary = plan.summary()
    position, velocity = _release(plan)
    msg = ThrowPlanMsg(header=header, objective=plan.objective, flight=summary["flight"],
                       landing_x=summary["landing_x"], landing_height=summary["landing_height"],
                       landing_velocity=summary["landing_velocity"],
                       landing_time=summary["landing_time"], flight_time=summary["flight_time"],
                       source=plan.source)
    times, values = plan_samples(plan, arm)
    joint_names = list(arm.joint_names)
    msg.trajectory = (_trajectory(times, values, joint_names) if points
                      else JointTrajectory(joint_names=list(joint_names)))
    msg.trajectory.header = header
    msg.sample_time = float(plan.evaluation.motion.time_step[0])
    for k, name in enumerate(SAMPLE_FIELDS):
        setattr(msg, name, array("d", values[:, 3 * k:3 * k + 3].tobytes()))
    msg.braking_time = plan.follow_through.duration
    msg.braking_peak_torque = plan.follow_through.peak_torque.tolist()
    msg.release.position = Point(x=float(position[0]), y=float(position[1]))
    msg.release.velocity = Vector3(x=float(velocity[0]), y=float(velocity[1]))
    msg.release.time = summary["release_time"]
    msg.release.orientation = summary["release_orientation"]
    fill_fields(msg, summary, (
        "start_joint_angles", "initial_angle_sensitivity", "initial_angle_index",
        "coulomb_sensitivity", "coulomb_index", "predicted_landing_std",
        "second_order_landing_std", "second_order_landing_shift", "initial_angle_std",
        "coulomb_friction", "peak_torque", "budget_landing_std", "budget_landing_shift",
        "budget_rms_error"))
    msg.uncertainty_budget = [UncertaintySource(**row) for row in summary["uncertainty_budget"]]
    if plan.sweep is not None:
        sweep = plan.sweep
        msg.sweep_release_x = sweep.motion.release_x.tolist()
        msg.sweep_feasible = sweep.feasible.tolist()
        msg.sweep_initial_angle_index = sweep.initial_angle_index.tolist()
        msg.sweep_coulomb_sensitivity = sweep.coulomb_sensitivity.tolist()
    prediction = landing_prediction(arm, plan, plan.uncertainty.initial_angle_std,
                                    plan.uncertainty.friction_range, drive_limits)
    msg.landing_prediction_std, msg.landing_prediction_shift = prediction.std, prediction.shift
    if not arm.servo.open_loop:
        msg.controller_kp, msg.controller_kd = list(arm.servo.kp), list(arm.servo.kd)
        msg.controller_rate = arm.servo.rate
    msg.planning_time = duration(plan.planning_time)
    return msg


def serialized_plan(msg: ThrowPlanMsg, times: np.ndarray, values: np.ndarray) -> bytes:
    """A compact plan message serialized with its trajectory points (`plan_samples`'s times
    and values), as `plan_message` builds them (`serialized.with_points`)."""
    return with_points(msg, "trajectory", values, *_point_stamps(times))


def plan_program(msg: ThrowPlanMsg) -> TorqueProgram:
    """The simulator's input from a plan message's flat arrays (a compact one's too),
    released at its release time; ValueError says what is wrong."""
    efforts = np.asarray(msg.efforts, dtype=float)
    if not _whole_samples(efforts) or len(msg.positions) != len(efforts):
        raise ValueError(f"a plan needs positions and efforts of 3 or more samples of 3 "
                         f"joints, got {len(msg.positions)} and {len(efforts)} values")
    return _flat_program(efforts, msg.sample_time, "sample_time", msg.positions[:3],
                         "positions", msg.release.time,
                         flat_reference(msg.positions, msg.velocities, len(efforts))
                         if len(msg.velocities) else None)


def _whole_samples(efforts: np.ndarray) -> bool:
    """Whether flat efforts are those of 3 or more samples of 3 joints."""
    return len(efforts) % 3 == 0 and len(efforts) >= 9


def _flat_program(efforts: np.ndarray, time_step: float, step_name: str, start,
                  start_name: str, release_time: float,
                  reference: np.ndarray | None = None) -> TorqueProgram:
    """A program of flat efforts (joint j of sample i at [3 i + j], `_whole_samples`) at
    equal time steps from the start positions; ValueError says what is wrong."""
    if not math.isfinite(time_step) or time_step <= 0:
        raise ValueError(f"{step_name} must be positive, got {time_step}")
    return _program(efforts.reshape(-1, 3), time_step, np.asarray(start, dtype=float),
                    release_time, "sample", start_name, reference)


def plan_markers(plan: ThrowPlan, task: ThrowTask, gravity: float,
                 header: Header) -> MarkerArray:
    """RViz markers: the parabola from release to landing, the release point, the target."""
    position, velocity = _release(plan)
    path = flight_path(position, velocity, gravity,
                       np.linspace(0.0, plan.flight.flight_time, 100))
    parabola = Marker(header=header, ns="throw_plan", id=0, type=Marker.LINE_STRIP,
                      action=Marker.ADD, color=ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0))
    parabola.scale.x = 0.02
    parabola.pose.orientation.w = 1.0
    parabola.points = [Point(x=float(x), y=float(y)) for x, y in path]
    release = Marker(header=header, ns="throw_plan", id=1, type=Marker.SPHERE,
                     action=Marker.ADD, color=ColorRGBA(r=0.1, g=0.3, b=0.9, a=1.0))
    release.pose.position = Point(x=float(position[0]), y=float(position[1]))
    release.pose.orientation.w = 1.0
    release.scale.x = release.scale.y = release.scale.z = 0.08
    target = Marker(header=header, ns="throw_plan", id=2, type=Marker.CYLINDER,
                    action=Marker.ADD, color=ColorRGBA(r=0.1, g=0.8, b=0.2, a=0.8))
    target.pose.position = Point(x=float(task.landing_x), y=float(task.landing_height))
    target.pose.orientation.x = math.sqrt(0.5)  # cylinder axis along y: a post at x_l
    target.pose.orientation.w = math.sqrt(0.5)
    target.scale.x = target.scale.y = 0.3
    target.scale.z = 0.02
    return MarkerArray(markers=[parabola, release, target])
