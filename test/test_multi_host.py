"""A campaign over three hosts: network namespaces joined by a bridge, discovery across
them as a ROS user configures it (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, the shipped Fast
DDS profile over UDP). The Monte-Carlo node and the recorder run on host a, a simulator
on each of hosts b and c. Addresses exist only inside the namespaces the test makes;
nothing leaves them. Needs root (ip netns); skipped where namespaces cannot be made."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import pytest
import yaml
from ros_harness import DEADLINE, bag_records, suite_params

from throw_cell.bringup import suite_commands

pytestmark = pytest.mark.dds

PREFIX = "tcell"  # every namespace this test makes starts so, then its process id
SUBNET = "10.231.7"
HOSTS = {"a": ("monte_carlo_node", "recorder_node"), "b": ("simulator_node",),
         "c": ("simulator_node_2",)}
TRIALS = 2000

VISIBLE = """
import sys, time
import rclpy
from rclpy.action import ActionClient
from throw_interfaces.action import ExecuteTrials, RunMonteCarlo
rclpy.init()
node = rclpy.create_node("multi_host_probe")
servers = [ActionClient(node, RunMonteCarlo, "run_monte_carlo")] + [
    ActionClient(node, ExecuteTrials, f"/{name}/execute_trials") for name in sys.argv[2:]]
deadline = time.monotonic() + float(sys.argv[1])
ok = all(s.wait_for_server(timeout_sec=max(0.0, deadline - time.monotonic())) for s in servers)
print("visible" if ok else "not visible", flush=True)
sys.exit(0 if ok else 1)
"""


def ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def namespaces() -> list[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in listed.splitlines() if line.strip()]


def remove_namespaces(names: list[str]) -> None:
    for name in names:
        pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True,
                              text=True).stdout.split()
        for pid in pids:
            subprocess.run(["kill", "-9", pid], capture_output=True)
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


class Hosts:
    """Three host namespaces and a switch namespace holding the bridge between them."""

    def __init__(self) -> None:
        self.tag = f"{PREFIX}{os.getpid()}"
        self.switch = f"{self.tag}sw"
        self.names = {host: f"{self.tag}{host}" for host in HOSTS}
        self.processes: list[subprocess.Popen] = []

    def make(self) -> None:
        ip("netns", "add", self.switch)
        ip("-n", self.switch, "link", "set", "lo", "up")
        ip("-n", self.switch, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0")
        ip("-n", self.switch, "link", "set", "br0", "up")
        for number, (host, name) in enumerate(self.names.items(), 1):
            ip("netns", "add", name)
            ip("-n", self.switch, "link", "add", f"v{host}", "type", "veth", "peer", "name",
               "eth0", "netns", name)
            ip("-n", self.switch, "link", "set", f"v{host}", "master", "br0", "up")
            ip("-n", name, "addr", "add", f"{SUBNET}.{number}/24", "dev", "eth0")
            ip("-n", name, "link", "set", "eth0", "up")
            ip("-n", name, "link", "set", "lo", "up")
            ip("-n", name, "route", "add", "224.0.0.0/4", "dev", "eth0")  # discovery

    def link(self, host: str, up: bool) -> None:
        ip("-n", self.switch, "link", "set", f"v{host}", "up" if up else "down")

    def command(self, host: str, command: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.names[host], *command]

    def start(self, host: str, command: list[str], log: Path) -> subprocess.Popen:
        process = subprocess.Popen(self.command(host, command), stdout=log.open("w"),
                                   stderr=subprocess.STDOUT, env=host_environment())
        self.processes.append(process)
        return process

    def remove(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                process.terminate()
        for process in self.processes:
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                process.kill()
        remove_namespaces([self.switch, *self.names.values()])


def host_environment() -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # each node takes the shipped profile
    return env


@pytest.fixture(scope="module")
def hosts():
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    stale = [name for name in namespaces() if name.startswith(PREFIX)
             and not Path(f"/proc/{name[len(PREFIX):].rstrip('abcsw')}").exists()]
    remove_namespaces(stale)  # left by a run that was killed before its clean-up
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


def visible(hosts: Hosts, timeout: float, *simulators: str) -> bool:
    """Host a sees the Monte-Carlo node's and these simulators' action servers."""
    probe = subprocess.run(hosts.command("a", [sys.executable, "-c", VISIBLE, str(timeout),
                                               *simulators]),
                           capture_output=True, text=True, env=host_environment(),
                           timeout=timeout + 30)
    return probe.returncode == 0


def logs(workdir: Path) -> str:
    return "\n".join(f"--- {log.name}\n" + "\n".join(log.read_text().splitlines()[-15:])
                     for log in sorted(workdir.glob("*.log")))


def campaign(hosts: Hosts, trials: int, on_progress=None) -> dict:
    """A recorded campaign through both simulators from host a's CLI; its JSON result.
    on_progress(line) hears each progress line (one per 10% of the trials)."""
    command = hosts.command("a", [sys.executable, "-m", "throw_cell.cli", "call",
                                  "montecarlo", "--mode", "simulator", "--record",
                                  "--trials", str(trials), "--json", "--timeout", "30"])
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=host_environment())
    stderr: list[str] = []

    def read_progress() -> None:
        for line in process.stderr:
            stderr.append(line)
            if on_progress is not None:
                on_progress(line)

    reader = threading.Thread(target=read_progress, daemon=True)
    reader.start()
    try:
        out = process.stdout.read()
        process.wait(240)
    finally:
        if process.poll() is None:
            process.kill()
    reader.join(10)
    assert process.returncode == 0, "".join(stderr)
    return json.loads(out)


def thrown_by(result: dict) -> Counter:
    with open(Path(result["output_dir"]) / "trials.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert [int(row["trial"]) for row in rows] == list(range(len(rows)))  # each trial once
    return Counter(row["thrown_by"] for row in rows)


def test_a_campaign_survives_a_host_cut_off_and_the_host_rejoins(hosts, cell):
    cut = threading.Event()

    def cut_host_c(line: str) -> None:
        if not cut.is_set() and f"{TRIALS // 5}/{TRIALS} trials" in line:
            hosts.link("c", up=False)  # a fifth of the way through
            cut.set()

    result = campaign(hosts, TRIALS, cut_host_c)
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
