"""throw_cell.bag.recover on MCAP files cut off as a killed recorder leaves them."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from throw_cell.bag import cell_typestore, recorded_messages, recover

TOPIC, MSGTYPE = "/landing", "throw_interfaces/msg/Landing"


def landing_bytes(typestore, trial_id: int) -> bytes:
    message = typestore.types[MSGTYPE](
        header=typestore.types["std_msgs/msg/Header"](
            stamp=typestore.types["builtin_interfaces/msg/Time"](sec=trial_id, nanosec=0),
            frame_id="base_link"),
        trial_id=trial_id, success=True, message="", landing_x=5.0 + 1e-3 * trial_id,
        flight_time=2.3, landing_height=0.0,
        release_position=typestore.types["geometry_msgs/msg/Point"](x=0.264, y=1.0, z=0.0),
        release_velocity=typestore.types["geometry_msgs/msg/Vector3"](x=2.0, y=11.0, z=0.0),
        initial_offset=np.zeros(3), coulomb_friction=0.0,
        model=typestore.types["throw_interfaces/msg/ModelPerturbation"](
            **{name: np.zeros(3) for name in ("link_mass_offset", "link_length_offset",
                                                "viscous_friction_offset", "torque_gain",
                                                "torque_offset")},
            payload_mass_offset=0.0, release_delay=0.0), planned_release_time=0.3)
    return bytes(typestore.serialize_cdr(message, MSGTYPE))


@pytest.fixture
def killed_bag(tmp_path):
    """A bag of 100 flushed landings and 5 unflushed ones, as SIGKILL leaves it on disk."""
    typestore = cell_typestore()
    live = tmp_path / "live" / "bag"
    writer = Writer(live, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connection = writer.add_connection(TOPIC, MSGTYPE, typestore=typestore)
    for k in range(100):
        writer.write(connection, 1_000 + k, landing_bytes(typestore, k))
        if k % 30 == 29 or k == 99:  # what the recorder's flush_period timer does
            writer.storage.close_chunk()
            writer.storage.bio.flush()
    for k in range(100, 105):  # still in memory when the process dies
        writer.write(connection, 1_000 + k, landing_bytes(typestore, k))
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(live / "bag.mcap", bag / "bag.mcap")  # the file as the disk has it
    writer.close()
    return bag


def trial_ids(bag) -> list[int]:
    typestore = cell_typestore()
    with Reader(bag) as reader:
        return [typestore.deserialize_cdr(raw, MSGTYPE).trial_id
                for _, _, raw in reader.messages()]


def test_flushed_messages_read_back_from_a_file_without_summary(killed_bag):
    messages = list(recorded_messages(killed_bag / "bag.mcap"))
    assert [m.log_time for _, _, m in messages] == [1_000 + k for k in range(100)]
    assert {channel.topic for _, channel, _ in messages} == {TOPIC}


# Chunks hold 30, 30, 30 and 10 landings; each is followed by its message index.
# Cutting 7 bytes loses part of the last index only, 600 bytes cut into the last chunk,
# which is then lost whole.
@pytest.mark.parametrize(("cut", "kept"), [(0, 100), (7, 100), (600, 90)])
def test_recover_makes_a_complete_bag(killed_bag, cut, kept):
    mcap = killed_bag / "bag.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) - cut])  # a write cut off by the kill
    with pytest.raises(FileNotFoundError, match="metadata"):  # what rosbags says
        Reader(killed_bag)
    recovered = recover(killed_bag)
    assert recovered.counts == {TOPIC: kept}
    assert trial_ids(killed_bag) == list(range(kept))
    assert recovered.damaged_file.read_bytes() == data[:len(data) - cut]


def test_a_closed_bag_is_left_alone(tmp_path):
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    writer.close()
    with pytest.raises(ValueError, match="nothing to recover"):
        recover(tmp_path / "bag")


def test_throw_cell_recover(killed_bag, capsys):
    from throw_cell.cli import main

    assert main(["recover", str(killed_bag), "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["messages"] == answer[f"topic {TOPIC}"] == 100
    assert main(["recover", str(killed_bag)]) == 2  # now closed: a clear refusal
    assert "nothing to recover" in capsys.readouterr().err
