"""Many messages of one layout serialized at once, for the simulator's streams.

A throw publishes a JointState per sample. Filling a message and letting rclpy convert
and serialize it costs about as much as publishing it; here rclpy serializes one
template message, the byte offsets of the fields that change are found by writing
sentinel values into it, and each message of the batch is a copy of the template's
bytes with those fields written in (numpy, all messages at once). Publishing bytes
(`Publisher.publish` takes a serialized message) then skips the conversion. The layout
must not change within a batch: strings and sequence lengths come from the template.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np
from rclpy.serialization import serialize_message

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
