"""Hosts as network namespaces joined by a bridge in a namespace of its own, for the
multi-host test and benchmark: addresses exist only inside the namespaces made here,
and nothing leaves them. Needs root (ip netns)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

PREFIX = "tcell"  # every namespace this test makes starts so, then its process id
SUBNET = "10.231.7"
HOSTS = ("a", "b", "c")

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



def remove_stale() -> None:
    """Namespaces left by a run that was killed before its clean-up (its process gone)."""
    remove_namespaces([name for name in namespaces() if name.startswith(PREFIX) and not
                       Path(f"/proc/{name[len(PREFIX):].rstrip('abcsw')}").exists()])


def visible(hosts: Hosts, timeout: float, *simulators: str) -> bool:
    """Host a sees the Monte-Carlo node's and these simulators' action servers."""
    probe = subprocess.run(hosts.command("a", [sys.executable, "-c", VISIBLE, str(timeout),
                                               *simulators]),
                           capture_output=True, text=True, env=host_environment(),
                           timeout=timeout + 30)
    return probe.returncode == 0


def logs(workdir: Path) -> str:
    """The last lines of each node's log."""
    return "\n".join(f"--- {log.name}\n" + "\n".join(log.read_text().splitlines()[-15:])
                     for log in sorted(workdir.glob("*.log")))


def campaign(hosts: Hosts, trials: int, record: bool = True, on_progress=None) -> dict:
    """A campaign through the simulators from host a's CLI; its JSON result.
    on_progress(line) hears each progress line (one per 10% of the trials)."""
    command = hosts.command("a", [sys.executable, "-m", "throw_cell.cli", "call",
                                  "montecarlo", "--mode", "simulator", "--trials", str(trials),
                                  "--json", "--timeout", "30", *(["--record"] if record else [])])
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
    if process.returncode != 0:
        raise RuntimeError("".join(stderr))
    return json.loads(out)
