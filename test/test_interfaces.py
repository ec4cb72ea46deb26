"""throw_interfaces is built, importable and serializes (no DDS needed)."""

from rclpy.serialization import deserialize_message, serialize_message

from throw_interfaces.msg import ThrowPlan
from throw_interfaces.srv import PlanThrow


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
