"""Many messages of one layout serialized at once, for the simulator's streams.

A throw publishes a JointState per sample. Filling a message and letting rclpy convert
and serialize it costs about as much as publishing it; here rclpy serializes one
template message, the byte offsets of the fields that change are found by writing
sentinel values into it, and each message of the batch is a copy of the template's
bytes with those fields written in (numpy, all messages at once). Publishing bytes
(`Publisher.publish` takes a serialized message) then skips the conversion. The layout
must not change within a batch: strings and sequence lengths come from the template.

The planner's latched plan is one message with a trajectory point per sample; its
points are written into the bytes of the message without them the same way
(`with_points`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectoryPoint

CDR_LITTLE_ENDIAN = 1  # second byte of the encapsulation header (CDR_LE, PL_CDR_LE = 3)
KINDS = {"int32": "i4", "uint32": "u4", "float64": "f8"}


class MessageBatch:
    """Serialized copies of a template message with some fields replaced.

    `fields` maps a dotted attribute path of the template ("header.stamp.sec",
    "position", "point.x") to its kind (int32, uint32, float64) and its length (1 for
    a scalar, n for a sequence of n values, as long as in the template)."""

    def __init__(self, template, fields: Mapping[str, tuple[str, int]]) -> None:
        blob = serialize_message(template)
        if blob[1] not in (CDR_LITTLE_ENDIAN, 3):
            raise ValueError(f"expected little-endian CDR, got encapsulation {blob[:4]!r}")
        self.template = np.frombuffer(blob, dtype=np.uint8)
        self.fields = {name: (np.dtype("<" + KINDS[kind]), length, _offset(
            template, name, KINDS[kind], length, blob)) for name, (kind, length) in fields.items()}

    def serialize(self, values: Mapping[str, np.ndarray]) -> list[bytes]:
        """One message per row of the values (each (n, length) or (n,))."""
        count = len(next(iter(values.values())))
        rows = np.tile(self.template, (count, 1))
        for name, data in values.items():
            dtype, length, offset = self.fields[name]
            column = np.ascontiguousarray(np.asarray(data).reshape(count, length), dtype=dtype)
            rows[:, offset:offset + dtype.itemsize * length] = column.view(np.uint8)
        return [row.tobytes() for row in rows]


def _offset(template, name: str, code: str, length: int, blob: bytes) -> int:
    """Where a field's bytes are: the one place a sentinel written into it shows up."""
    probe = copy.deepcopy(template)
    sentinel = _sentinel(code, length)
    *path, last = name.split(".")
    owner = probe
    for part in path:
        owner = getattr(owner, part)
    current = getattr(owner, last)
    if length == 1:
        setattr(owner, last, sentinel[0].item())
    else:
        if len(current) != length:
            raise ValueError(f"{name} has {len(current)} values in the template, not {length}")
        setattr(owner, last, sentinel.tolist())
    probed = serialize_message(probe)
    if len(probed) != len(blob):
        raise ValueError(f"writing {name} changed the message's layout")
    pattern = sentinel.astype("<" + code).tobytes()
    offset = probed.find(pattern)
    if offset < 0 or probed.find(pattern, offset + 1) >= 0:
        raise ValueError(f"cannot locate {name} in the serialized message")
    return offset


def _sentinel(code: str, length: int) -> np.ndarray:
    """Values whose bytes do not occur by chance in a message."""
    if code == "f8":
        return np.array([-1.2345678901234567e-299 * (k + 1) for k in range(length)])
    base = 0x5A3C_0000 if code == "i4" else 0xA53C_0000
    return np.array([base + 0x1B7 * (k + 1) for k in range(length)],
                    dtype=np.int64).astype("<" + code)


# A trajectory_msgs/JointTrajectoryPoint of 3 joints at an offset of its CDR payload that
# is a multiple of 8: positions, velocities, accelerations, effort (each its uint32 length
# and 4 bytes of padding before the doubles), then time_from_start (int32 sec, uint32
# nanosec). 136 bytes, so the next point is at such an offset too. At an offset of 4
# modulo 8 the doubles of positions follow their length at once (SHIFTED_POINT, 132).
POINT_FIELDS = ("positions", "velocities", "accelerations", "effort")
POINT_RECORD = np.dtype({
    "names": [n for name in POINT_FIELDS for n in (f"{name}_length", name)] + ["sec", "nanosec"],
    "formats": ["<u4", ("<f8", 3)] * 4 + ["<i4", "<u4"],
    "offsets": [0, 8, 32, 40, 64, 72, 96, 104, 128, 132], "itemsize": 136})
SHIFTED_POINT = np.dtype({
    "names": POINT_RECORD.names, "formats": ["<u4", ("<f8", 3)] * 4 + ["<i4", "<u4"],
    "offsets": [0, 4, 28, 36, 60, 68, 92, 100, 124, 128], "itemsize": 132})
ENCAPSULATION = 4  # [bytes] the header before a CDR payload, to which alignments refer


def with_points(message, field: str, values: np.ndarray, sec: np.ndarray,
                nanosec: np.ndarray) -> bytes:
    """The message serialized with its JointTrajectory `field` (3 joints) holding one
    point per row of values (one or more; 12 columns: positions, velocities,
    accelerations, effort), stamped sec, nanosec: what rclpy sends for it, without
    building a point (building the points and converting them costs more than twice as
    much). The message is not changed.

    rclpy serializes a copy with two points of sentinel values; the first one's doubles
    show where the points start, which decides their alignment (POINT_RECORD or
    SHIFTED_POINT first, then POINT_RECORDs, all ending at multiples of 8), so the rest of
    the message follows the last point as it follows the second there."""
    if len(values) == 0:  # the rest of the message would follow the count unaligned
        raise ValueError("with_points needs one point or more")
    template = copy.copy(message)
    trajectory = copy.copy(getattr(message, field))
    trajectory.points = [_sentinel_point(0), _sentinel_point(1)]
    setattr(template, field, trajectory)
    blob = serialize_message(template)
    positions = blob.find(_sentinel("f8", 3).astype("<f8").tobytes())
    # the count, then positions' length and (at an offset of 0 modulo 8) 4 bytes of padding
    shifted = int.from_bytes(blob[positions - 8:positions - 4], "little") == 2
    start = positions - (4 if shifted else 8)
    if positions < 0 or (start - ENCAPSULATION) % 8 != (4 if shifted else 0):
        raise ValueError(f"cannot locate the points of {field} in the serialized message")
    points = np.zeros(len(values), dtype=POINT_RECORD)
    for k, name in enumerate(POINT_FIELDS):
        points[f"{name}_length"] = 3
        points[name] = values[:, 3 * k:3 * k + 3]
    points["sec"], points["nanosec"] = sec, nanosec
    head = points[:1].astype(SHIFTED_POINT) if shifted else points[:1]
    end = start + head.dtype.itemsize + POINT_RECORD.itemsize  # of the two sentinel points
    return b"".join((blob[:start - 4], np.uint32(len(values)).astype("<u4").tobytes(),
                     head.tobytes(), points[1:].tobytes(), blob[end:]))


def _sentinel_point(k: int) -> JointTrajectoryPoint:
    values = _sentinel("f8", 12 * (k + 1))[12 * k:].tolist()
    return JointTrajectoryPoint(positions=values[0:3], velocities=values[3:6],
                                accelerations=values[6:9], effort=values[9:12])
