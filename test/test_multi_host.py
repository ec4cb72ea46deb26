"""A campaign over three hosts: network namespaces joined by a bridge, discovery across
them as a ROS user configures it (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, the shipped Fast
DDS profile over UDP). The Monte-Carlo node and the recorder run on host a, a simulator
on each of hosts b and c. Addresses exist only inside the namespaces the test makes;
nothing leaves them. Needs root (ip netns); skipped where namespaces cannot be made."""

from __future__ import annotations

import csv
import os
import re
import threading
from collections import Counter
from pathlib import Path

import pytest
import yaml
from netns_hosts import Hosts, campaign, logs, namespaces, remove_stale, visible
from ros_harness import DEADLINE, bag_records, suite_params

from throw_cell.bringup import suite_commands

pytestmark = pytest.mark.dds

HOSTS = {"a": ("monte_carlo_node", "recorder_node"), "b": ("simulator_node",),
         "c": ("simulator_node_2",)}
TRIALS = 2000


@pytest.fixture(scope="module")
def hosts():
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    remove_stale()
    made = Hosts()
    try:
        made.make()
    except RuntimeError as error:
        made.remove()
        pytest.skip(f"cannot make network namespaces here: {error}")
    try:
        yield made
    finally:
        made.remove()
    assert not [name for name in namespaces() if name.startswith(made.tag)]


@pytest.fixture(scope="module")
def cell(hosts, tmp_path_factory):
    """The nodes on their hosts, as `throw-cell up --simulators 2` would name them."""
    workdir = tmp_path_factory.mktemp("multi_host")
    params = suite_params(workdir)
    nodes = {node.name: node.command for node in suite_commands(params, simulators=2)}
    for host, names in HOSTS.items():
        for name in names:
            hosts.start(host, nodes[name], workdir / f"{name}.log")
    assert visible(hosts, DEADLINE, "simulator_node", "simulator_node_2"), logs(workdir)
    return workdir


def thrown_by(result: dict) -> Counter:
    with open(Path(result["output_dir"]) / "trials.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert [int(row["trial"]) for row in rows] == list(range(len(rows)))  # each trial once
    return Counter(row["thrown_by"] for row in rows)


def test_a_campaign_survives_a_host_cut_off_and_the_host_rejoins(hosts, cell):
    cut = threading.Event()

    def cut_host_c(line: str) -> None:
        progress = re.search(r"(\d+)/\d+ trials", line)
        if not cut.is_set() and progress and int(progress.group(1)) >= TRIALS // 5:
            hosts.link("c", up=False)  # a fifth of the way through
            cut.set()

    result = campaign(hosts, TRIALS, on_progress=cut_host_c)
    assert cut.is_set()
    assert result["complete"] and result["trials_done"] == TRIALS, result["message"]
    assert "simulator_node_2 lost" in result["message"]
    assert result["bag_complete"], result["bag_message"]
    counted = thrown_by(result)
    assert set(counted) == {"simulator_node", "simulator_node_2"}, counted
    assert sum(counted.values()) == TRIALS
    bag = Path(result["bag_path"])
    landings = Counter(message.trial_id for _, message in bag_records(bag, "/landing"))
    assert set(landings) == set(range(TRIALS))  # nothing lost; a cut-off trial maybe twice
    assert bag_records(bag, "/joint_states") and bag_records(bag, "/simulator_node_2/joint_states")

    hosts.link("c", up=True)
    assert visible(hosts, 60.0, "simulator_node_2"), logs(cell)
    again = campaign(hosts, 200)
    assert again["complete"] and again["trials_done"] == 200, again["message"]
    assert set(thrown_by(again)) == {"simulator_node", "simulator_node_2"}
    summary = yaml.safe_load((Path(again["bag_path"]) / "metadata.yaml").read_text())
    topics = {t["topic_metadata"]["name"]: t["message_count"] for t in
              summary["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert topics["/simulator_node_2/joint_states"] > 0 and topics["/landing"] >= 200
