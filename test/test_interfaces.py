"""throw_interfaces is built, importable and serializes (no DDS needed)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectoryPoint

from throw_cell import messages
from throw_cell.messages import plan_message, seconds
from throw_interfaces.msg import ThrowPlan
from throw_interfaces.srv import PlanThrow
from throw_planner.search.planner import plan_throw


def test_plan_request_round_trips():
    request = PlanThrow.Request(landing_x=5.0, landing_velocity=[2.0, -12.0],
                                objective="coulomb", release_x_range=[0.1, 0.4])
    back = deserialize_message(serialize_message(request), PlanThrow.Request)
    assert back.landing_x == 5.0 and list(back.landing_velocity) == [2.0, -12.0]
    assert back.objective == "coulomb" and list(back.release_x_range) == [0.1, 0.4]
    assert len(back.landing_time) == 0 and len(back.release_x) == 0


def test_plan_message_carries_a_trajectory():
    plan = ThrowPlan(objective="initial_angle", initial_angle_index=36.2)
    plan.trajectory.joint_names = ["joint1", "joint2", "joint3"]
    plan.sweep_release_x = [0.1, 0.2]
    back = deserialize_message(serialize_message(plan), ThrowPlan)
    assert back.trajectory.joint_names == ["joint1", "joint2", "joint3"]
    assert list(back.sweep_release_x) == [0.1, 0.2]
    assert back.initial_angle_index == 36.2


def test_plan_message_points_are_the_plans_samples(arm, task, planner_config, uncertainty):
    plan = plan_throw(arm, task, planner_config, uncertainty)
    samples = plan.evaluation.motion.candidate(0)
    braking = plan.follow_through
    points = plan_message(plan, task, arm, Header()).trajectory.points
    for field, name in (("positions", "theta"), ("velocities", "theta_dot"),
                        ("accelerations", "theta_ddot"), ("effort", "torque")):
        values = np.array([getattr(point, field) for point in points])
        np.testing.assert_array_equal(values, np.vstack([samples[name],
                                                         getattr(braking, name).T]))
    times = np.array([seconds(point.time_from_start) for point in points])
    release = len(samples["time"]) - 1
    np.testing.assert_allclose(times[:release + 1], samples["time"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.diff(times[release:]), braking.time_step, rtol=0, atol=2e-9)
    assert all(0 <= point.time_from_start.nanosec < 1_000_000_000 for point in points)


def test_a_compact_plan_carries_the_same_program(arm, task, planner_config, uncertainty):
    """The flat arrays hold the points' values; the compact message (no points)
    serializes without points and gives the program its points give."""
    plan = plan_throw(arm, task, planner_config, uncertainty)
    header = Header(frame_id="world")
    msg = plan_message(plan, task, arm, header)
    points = msg.trajectory.points
    assert len(points) > 100
    for field, name in zip(("positions", "velocities", "accelerations", "effort"),
                           messages.SAMPLE_FIELDS, strict=True):
        np.testing.assert_array_equal(np.array(getattr(msg, name)).reshape(-1, 3),
                                      [getattr(point, field) for point in points])
    compact = plan_message(plan, task, arm, header, points=False)
    back = deserialize_message(serialize_message(compact), ThrowPlan)
    assert len(back.trajectory.points) == 0 and back.trajectory.header.frame_id == "world"
    assert back.trajectory.joint_names == list(arm.joint_names)
    for name in (*messages.SAMPLE_FIELDS, "sample_time", "budget_landing_std"):
        assert getattr(back, name) == getattr(msg, name)
    assert len(serialize_message(compact)) < len(serialize_message(msg)) / 1.5
    program = messages.plan_program(back)
    reference = messages.torque_program(msg.trajectory, msg.release.time)
    np.testing.assert_array_equal(program.torque, reference.torque)
    np.testing.assert_array_equal(program.start_theta, reference.start_theta)
    assert program.release_index == reference.release_index == len(
        plan.evaluation.motion.candidate(0)["time"]) - 1
    assert program.time_step == plan.evaluation.motion.time_step[0]
    # the points' stamps are rounded to nanoseconds
    assert program.time_step == pytest.approx(reference.time_step, rel=0, abs=1e-9 / len(points))


@pytest.mark.parametrize("changes, message", [
    ({"efforts": [0.0] * 8}, "3 or more samples"),
    ({"positions": [0.0] * 9}, "3 or more samples"),
    ({"sample_time": 0.0}, "sample_time must be positive"),
    ({"sample_time": float("nan")}, "sample_time must be positive"),
])
def test_a_plan_message_without_a_program_is_refused(changes, message):
    msg = ThrowPlan(sample_time=0.001, positions=[0.0] * 12, efforts=[1.0] * 12)
    for name, value in changes.items():
        setattr(msg, name, value)
    with pytest.raises(ValueError, match=message):
        messages.plan_program(msg)


@pytest.mark.parametrize("checked", [False, True])
def test_trajectory_points_are_what_the_generated_constructor_makes(monkeypatch, checked):
    """The plan's points skip the generated constructor's per-call work (or, with
    ROS_PYTHON_CHECK_FIELDS, use it); they equal its points, also once serialized, and
    take later changes through the setters."""
    monkeypatch.setattr(messages, "_CHECK_FIELDS", checked)
    row = [0.1 * k - 0.35 for k in range(12)]
    point = messages._point(row, 2, 999_999_999)
    reference = JointTrajectoryPoint(
        check_fields=checked, positions=row[0:3], velocities=row[3:6], accelerations=row[6:9],
        effort=row[9:12], time_from_start=Duration(check_fields=checked, sec=2,
                                                   nanosec=999_999_999))
    assert point == reference
    # what the C conversion reads from the slots (not the bytes: CDR's alignment padding
    # is not cleared, so it holds whatever the buffer held)
    assert deserialize_message(serialize_message(point), JointTrajectoryPoint) == reference
    assert point._check_fields == reference._check_fields == checked
    point.positions = [1.0, 2.0, 3.0]
    point.time_from_start.sec = 5
    back = deserialize_message(serialize_message(point), JointTrajectoryPoint)
    assert list(back.positions) == [1.0, 2.0, 3.0] and back.time_from_start.sec == 5


def same_message(a, b, path: str = "message") -> None:
    """Two messages equal field by field (arrays by value, NaN equal to NaN)."""
    if hasattr(a, "get_fields_and_field_types"):
        for name in a.get_fields_and_field_types():
            same_message(getattr(a, name), getattr(b, name), f"{path}.{name}")
    elif isinstance(a, list) and a and hasattr(a[0], "get_fields_and_field_types"):
        assert len(a) == len(b), f"{path}: {len(a)} against {len(b)} items"
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            same_message(x, y, f"{path}[{k}]")
    elif isinstance(a, str):
        assert a == b, path
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=path)


# frame ids of 1, 3 or 8 characters put the points at an offset of 0 modulo 8, of 4 to 6
# characters at 4 (the shifted first point)
@pytest.mark.parametrize("frame_id", ["b", "abc", "base_lin", "abcd", "world", "camera"])
def test_a_serialized_plan_is_the_plan_with_its_points(arm, task, planner_config, uncertainty,
                                                       frame_id):
    """The compact message's bytes with the points written in read back (rclpy's own
    deserializer) as the plan message with its points does; the message stays compact."""
    plan = plan_throw(arm, task, planner_config, uncertainty)
    header = Header(frame_id=frame_id)
    header.stamp.sec, header.stamp.nanosec = 12, 345
    full = plan_message(plan, task, arm, header)
    compact = plan_message(plan, task, arm, header, points=False)
    blob = messages.serialized_plan(compact, *messages.plan_samples(plan, arm))
    assert len(blob) == len(serialize_message(full))
    same_message(deserialize_message(blob, ThrowPlan),
                 deserialize_message(serialize_message(full), ThrowPlan))
    assert len(compact.trajectory.points) == 0


def test_a_serialized_plan_needs_a_point():
    with pytest.raises(ValueError, match="one point or more"):
        messages.serialized_plan(ThrowPlan(), np.empty(0), np.empty((0, 12)))
