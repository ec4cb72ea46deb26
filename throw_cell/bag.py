"""rosbag2 bags without rosbag2: the suite's types for rosbags, and bag recovery."""

from __future__ import annotations

import re
import shutil
import struct
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

INTERFACES = "throw_interfaces"

# rosbags' Jazzy store types client_gid as char[16]; ROS's type description (and so
# the RIHS01 hash that rclpy reports) says uint8[16]. The CDR bytes are the same.
SERVICE_EVENT_INFO = """uint8 REQUEST_SENT = 0
uint8 REQUEST_RECEIVED = 1
uint8 RESPONSE_SENT = 2
uint8 RESPONSE_RECEIVED = 3
uint8 event_type
builtin_interfaces/Time stamp
uint8[16] client_gid
int64 sequence_number
"""


def interface_share(prefix: Path | None = None) -> Path:
    """share/throw_interfaces of the install prefix (the venv here)."""
    return Path(prefix or sys.prefix) / "share" / INTERFACES


def interface_definitions(share: Path | None = None) -> dict[str, str]:
    """{type name: .msg text} for every msg, service part and service event of the suite."""
    share = share or interface_share()
    definitions = {}
    for path in sorted((share / "msg").glob("*.msg")):
        definitions[f"{INTERFACES}/msg/{path.stem}"] = path.read_text()
    for path in sorted((share / "srv").glob("*.srv")):
        request, response = path.read_text().split("\n---", 1)
        name = f"{INTERFACES}/srv/{path.stem}"
        definitions[f"{name}_Request"] = request
        definitions[f"{name}_Response"] = response
        # What Jazzy's service introspection publishes on <service>/_service_event.
        definitions[f"{name}_Event"] = (f"service_msgs/ServiceEventInfo info\n"
                                        f"{name}_Request[<=1] request\n"
                                        f"{name}_Response[<=1] response\n")
    return definitions


def cell_typestore(share: Path | None = None) -> Typestore:
    """ROS 2 Jazzy's standard types plus the suite's own."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    del typestore.fielddefs["service_msgs/msg/ServiceEventInfo"]
    types = get_types_from_msg(SERVICE_EVENT_INFO, "service_msgs/msg/ServiceEventInfo")
    for name, text in interface_definitions(share).items():
        types.update(get_types_from_msg(text, name))
    # Service parts under their own names (for hashes and decoding), and again as
    # pkg/msg/ aliases, from which rosbags can write a message definition text.
    typestore.register(_rename_services(types, keep_srv=True))
    typestore.register(_rename_services(types, keep_srv=False))
    return typestore


def connection_definition(typestore: Typestore, msgtype: str) -> dict[str, str]:
    """msgdef and rihs01 for Writer.add_connection where rosbags cannot derive them.

    rosbags writes definitions only for pkg/msg/ names; a service event's definition
    is written from its pkg/msg/ alias, its hash from its real name.
    """
    if "/srv/" not in msgtype:
        return {}
    alias = msgtype.replace("/srv/", "/msg/")
    return {"msgdef": typestore.generate_msgdef(alias, ros_version=2)[0],
            "rihs01": typestore.hash_rihs01(msgtype)}


def _rename_services(value, keep_srv: bool):
    """rosbags' .msg parser files 'pkg/srv/X' as 'pkg/srv/msg/X': make it 'pkg/srv/X'
    (keep_srv) or 'pkg/msg/X'. A bare type name in a service part is the package's msg/.
    """
    if isinstance(value, str):
        return re.sub(r"/srv/msg/(\w+?)(_Request|_Response|_Event)?$",
                      lambda m: f"/srv/{m[1]}{m[2]}" if m[2] and keep_srv
                      else f"/msg/{m[1]}{m[2] or ''}", value)
    if isinstance(value, dict):
        return {_rename_services(k, keep_srv): _rename_services(v, keep_srv)
                for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_rename_services(item, keep_srv) for item in value)
    return value


@dataclass
class RecoveredBag:
    """What `recover` made of a bag whose recorder died before closing it."""

    path: Path
    counts: dict[str, int]
    damaged_file: Path  # the original MCAP file, kept


def recorded_messages(mcap_path: Path) -> Iterator[tuple[Schema, Channel, Message]]:
    """The messages of an MCAP file, in file order, up to its first incomplete record.

    A file whose writer was killed has no summary or footer and may end inside a
    record; everything before that is still there and is read here sequentially.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(mcap_path, "rb") as stream:
        records = StreamReader(stream, skip_magic=False).records
        while True:
            try:
                record = next(records)
            except (StopIteration, McapError, struct.error, EOFError):
                return
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                yield schemas[channel.schema_id], channel, record


def recover(bag: Path, typestore: Typestore | None = None) -> RecoveredBag:
    """Make a complete rosbag2 bag (metadata.yaml, indexed MCAP) of an unclosed one.

    What `ros2 bag reindex` does for a bag whose recorder was killed: the messages
    written so far are copied into a new MCAP file with its summary, metadata.yaml
    is written, and the damaged file stays next to it as `<name>.mcap.damaged`.
    """
    bag = Path(bag)
    if (bag / "metadata.yaml").exists():
        raise ValueError(f"{bag} has a metadata.yaml: it was closed, nothing to recover")
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise ValueError(f"{bag} must hold one .mcap file, found {len(files)}")
    typestore = typestore or cell_typestore()
    work = bag.parent / f".{bag.name}.recovering"
    shutil.rmtree(work, ignore_errors=True)
    writer = Writer(work / bag.name, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections: dict[int, Connection] = {}
    counts: dict[str, int] = {}
    for schema, channel, message in recorded_messages(files[0]):
        if channel.id not in connections:
            qos = channel.metadata.get("offered_qos_profiles", "")
            connections[channel.id] = writer.add_connection(
                channel.topic, schema.name, msgdef=schema.data.decode(),
                rihs01=typestore.hash_rihs01(schema.name),
                offered_qos_profiles=parse_qos(qos) if qos else ())
            counts[channel.topic] = 0
        writer.write(connections[channel.id], message.log_time, message.data)
        counts[channel.topic] += 1
    writer.close()
    damaged = files[0].with_name(files[0].name + ".damaged")
    files[0].rename(damaged)
    for made in (work / bag.name).iterdir():
        made.rename(bag / made.name)
    shutil.rmtree(work)
    return RecoveredBag(bag, counts, damaged)
