"""MessageBatch: serialized copies of a template, checked by rclpy's own deserializer."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from throw_cell.messages import STAMP_FIELDS, stamp_fields
from throw_cell.serialized import MessageBatch


def joint_template(names=("joint1", "joint2", "joint3"), frame_id="base_link") -> JointState:
    state = JointState(name=list(names), position=[0.0] * 3, velocity=[0.0] * 3,
                       effort=[0.0] * 3)
    state.header.frame_id = frame_id
    return state


@pytest.mark.parametrize(("names", "frame_id"), [
    (("joint1", "joint2", "joint3"), "base_link"),
    (("shoulder", "elbow", "w"), "a_much_longer_frame_name"),  # other alignments
    (("a", "bb", "ccc"), ""),
])
def test_every_message_deserializes_to_its_values(names, frame_id):
    rng = np.random.default_rng(1)
    count = 300
    times = np.cumsum(rng.uniform(0.0, 0.01, count)) + 12345.6789
    values = {**stamp_fields(times), "position": rng.normal(size=(count, 3)),
              "velocity": rng.normal(size=(count, 3)) * 1e3,
              "effort": rng.normal(size=(count, 3)) * 1e-3}
    batch = MessageBatch(joint_template(names, frame_id), {
        **STAMP_FIELDS, "position": ("float64", 3), "velocity": ("float64", 3),
        "effort": ("float64", 3)})
    messages = batch.serialize(values)
    assert len(messages) == count
    for k in (0, 1, count // 2, count - 1):
        state = deserialize_message(messages[k], JointState)
        assert (state.header.frame_id, list(state.name)) == (frame_id, list(names))
        seconds = state.header.stamp.sec + state.header.stamp.nanosec * 1e-9
        assert seconds == pytest.approx(times[k], abs=1e-9)
        assert 0 <= state.header.stamp.nanosec < 1_000_000_000
        for name in ("position", "velocity", "effort"):
            assert list(getattr(state, name)) == values[name][k].tolist()


def test_scalar_fields_of_a_point():
    ball = PointStamped()
    ball.header.frame_id = "base_link"
    batch = MessageBatch(ball, {**STAMP_FIELDS, "point.x": ("float64", 1),
                                "point.y": ("float64", 1)})
    x, y = np.linspace(0.0, 5.0, 7), np.linspace(1.0, -1.0, 7)
    messages = batch.serialize({**stamp_fields(np.arange(7) * 0.02), "point.x": x,
                                "point.y": y})
    points = [deserialize_message(m, PointStamped) for m in messages]
    assert [p.point.x for p in points] == x.tolist()
    assert [p.point.y for p in points] == y.tolist()
    assert all(p.point.z == 0.0 for p in points)
    assert [p.header.stamp.nanosec for p in points] == [20_000_000 * k for k in range(7)]


def test_a_field_longer_than_the_templates_is_refused():
    with pytest.raises(ValueError, match="position has 3 values in the template, not 4"):
        MessageBatch(joint_template(), {"position": ("float64", 4)})
