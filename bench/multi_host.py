"""Campaign throughput with the simulators on one host and on two (network namespaces on
this machine, SUBNET discovery; run as root). Both hosts share this machine's cores, so
the figure shows what spreading costs, not a scale-up. `make bench` runs it.

usage: .venv/bin/python bench/multi_host.py [--trials N]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from throw_cell.bringup import suite_commands
from throw_cell.ros_domain import claim_domain

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
os.environ["ROS_DOMAIN_ID"] = str(claim_domain(1, 200))  # before ros_harness loads rclpy

from netns_hosts import Hosts, campaign, logs, remove_stale, visible  # noqa: E402
from ros_harness import suite_params  # noqa: E402

LAYOUTS = {"1 host": {"a": ("monte_carlo_node", "recorder_node"),
                      "b": ("simulator_node", "simulator_node_2")},
           "2 hosts": {"a": ("monte_carlo_node", "recorder_node"), "b": ("simulator_node",),
                       "c": ("simulator_node_2",)}}


def throughput(layout: dict, trials: int, workdir: Path) -> tuple[float, float]:
    """(trials/s unrecorded, trials/s recorded) of campaigns through two simulators."""
    hosts = Hosts()
    try:
        hosts.make()
        nodes = {node.name: node.command
                 for node in suite_commands(suite_params(workdir), simulators=2)}
        for host, names in layout.items():
            for name in names:
                hosts.start(host, nodes[name], workdir / f"{name}.log")
        if not visible(hosts, 60.0, "simulator_node", "simulator_node_2"):
            raise RuntimeError("the hosts do not see each other:\n" + logs(workdir))
        campaign(hosts, 200, record=False)  # the node's clients, discovery, caches
        rates = []
        for record in (False, True):
            began = time.monotonic()
            result = campaign(hosts, trials, record=record)
            elapsed = time.monotonic() - began
            if not result["complete"]:
                raise RuntimeError(result["message"])
            rates.append(trials / elapsed)
        return rates[0], rates[1]
    finally:
        hosts.remove()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=2000)
    args = parser.parse_args()
    if os.geteuid() != 0:
        print("multi-host campaigns: skipped (network namespaces need root)")
        return 0
    remove_stale()
    print(f"campaigns of {args.trials} trials through 2 simulators, from host a's CLI "
          "(its start-up included), SUBNET discovery over network namespaces:")
    with tempfile.TemporaryDirectory() as folder:
        for label, layout in LAYOUTS.items():
            workdir = Path(folder) / label.replace(" ", "_")
            workdir.mkdir()
            plain, recorded = throughput(layout, args.trials, workdir)
            print(f"    simulators on {label}: {plain:5.0f} trials/s, recorded {recorded:5.0f}"
                  " trials/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
