"""`throw-cell up`: the suite's nodes as separate processes, with prefixed logs.

What `ros2 launch` would do, for machines without launch: start every node with the
same parameter file, prefix each output line with the node's name, stop all of them
on Ctrl-C or SIGTERM, and exit non-zero as soon as one of them dies (or, with
--respawn, start a dead node again).
"""

from __future__ import annotations

import ctypes
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from throw_cell.params import read_params_sections
from throw_cell.stop_signals import StopSignals

STOP_TIMEOUT = 10.0  # [s] from SIGINT to SIGKILL
PR_SET_PDEATHSIG = 1
ARM_STREAMS = ("joint_states", "ball", "sim_markers")  # per-arm topics of each simulator
RECORDED_TOPICS = ["/joint_states", "/ball", "/landing", "/throw_plan",
                   "/monte_carlo_statistics", "/plan_throw/_service_event"]
"""The recorder's default topics (recorder_node.topics)."""


@dataclass
class NodeProcess:
    name: str
    command: list[str]
    process: subprocess.Popen | None = None
    reader: threading.Thread | None = field(default=None, repr=False)


def simulator_names(simulators: int) -> list[str]:
    """simulator_node, simulator_node_2, ... (each reads the params section of its name)."""
    return ["simulator_node"] + [f"simulator_node_{k}" for k in range(2, simulators + 1)]


def extra_arm_topics(simulators: int, topics: tuple[str, ...] = ARM_STREAMS[:2]) -> list[str]:
    """The recorded streams of simulator_node_2, ...: /simulator_node_2/joint_states, ..."""
    return [f"/{name}/{topic}" for name in simulator_names(simulators)[1:] for topic in topics]


def recorded_topics(params_files: Sequence[Path]) -> list[str]:
    """recorder_node.topics as the parameter files set it (the last file that does; in
    a file, its node section first)."""
    for params_file in reversed(params_files):
        sections = read_params_sections(params_file)
        for section in ("recorder_node", "/recorder_node", "/**"):
            if "topics" in sections.get(section, {}):
                return list(sections[section]["topics"])
    return list(RECORDED_TOPICS)


def suite_commands(params_files: Path | Sequence[Path],
                   simulators: int = 1) -> list[NodeProcess]:
    """The four nodes (and extra simulators) with their ROS arguments: every parameter
    file, in order (a later one's values win).

    Extra simulators are named simulator_node_2, ... and publish joint_states, ball and
    sim_markers under their own name (/simulator_node_2/joint_states), so that every
    arm's state stream has one simulated clock; all publish on the shared landing topic.
    The recorder records the extra arms' joint_states and ball besides the file's topics.
    """
    names = simulator_names(simulators)
    files = [params_files] if isinstance(params_files, Path) else list(params_files)
    file_args = [arg for path in files for arg in ("--params-file", str(path))]

    def node(module: str, name: str, *extra: str) -> NodeProcess:
        return NodeProcess(name, [sys.executable, "-m", module, "--ros-args", *file_args,
                                  "-r", f"__node:={name}", *extra])

    nodes = [node("throw_cell.planner_node", "planner_node")]
    nodes.append(node("throw_cell.simulator_node", names[0]))
    # Each further arm streams its state on its own topics; landings stay shared.
    nodes += [node("throw_cell.simulator_node", name,
                   *[arg for topic in ARM_STREAMS for arg in ("-r", f"{topic}:=/{name}/{topic}")])
              for name in names[1:]]
    # Node-qualified: a plain -p loses to the file's monte_carlo_node section.
    nodes.append(node("throw_cell.monte_carlo_node", "monte_carlo_node", "-p",
                      f"monte_carlo_node:simulators:={names!r}"))
    recorder = []
    if simulators > 1:
        topics = list(dict.fromkeys(recorded_topics(files) + extra_arm_topics(simulators)))
        recorder = ["-p", f"recorder_node:topics:={topics!r}"]
    nodes.append(node("throw_cell.recorder_node", "recorder_node", *recorder))
    return nodes


def _die_with_parent() -> None:
    """In the child: get SIGTERM if `throw-cell up` itself dies (no orphans)."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _forward(node: NodeProcess, out: TextIO) -> None:
    width = 18
    for line in node.process.stdout:
        out.write(f"[{node.name}]".ljust(width) + line)
        out.flush()


def start(nodes: list[NodeProcess], out: TextIO = sys.stdout) -> None:
    for node in nodes:
        node.process = subprocess.Popen(node.command, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True,
                                        start_new_session=True, preexec_fn=_die_with_parent)
        node.reader = threading.Thread(target=_forward, args=(node, out), daemon=True)
        node.reader.start()


def stop(nodes: list[NodeProcess], timeout: float = STOP_TIMEOUT,
         stuck: Callable[[NodeProcess], None] | None = None) -> None:
    """SIGINT to every node still running, then SIGKILL what is left at the deadline
    (after `stuck` is called with it, e.g. to take its stacks)."""
    running = [n for n in nodes if n.process and n.process.poll() is None]
    for node in running:
        node.process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for node in running:
        try:
            node.process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if stuck is not None:
                stuck(node)
            node.process.kill()
            node.process.wait()
    for node in nodes:
        if node.reader:
            node.reader.join(timeout=1.0)


def supervise(nodes: list[NodeProcess], out: TextIO = sys.stdout,
              respawn_delay: float | None = None) -> int:
    """Run until Ctrl-C / SIGTERM (status 0) or until a node dies (status 1).

    With a respawn_delay, a node that dies is started again that many seconds later
    (launch's respawn=True); the delay lets its old endpoints leave the ROS graph.
    """
    signals = StopSignals()
    status = 0
    try:
        start(nodes, out)
        respawn_at: dict[str, float] = {}
        while not signals.received:
            time.sleep(0.1)
            dead = [n for n in nodes if n.process.poll() is not None]
            if dead and respawn_delay is None:
                for node in dead:
                    out.write(f"[throw-cell up] {node.name} exited with status "
                              f"{node.process.returncode}; stopping the suite\n")
                status = 1
                break
            for node in dead:
                if node.name not in respawn_at:
                    out.write(f"[throw-cell up] {node.name} exited with status "
                              f"{node.process.returncode}; respawning in {respawn_delay} s\n")
                    respawn_at[node.name] = time.monotonic() + respawn_delay
                elif time.monotonic() >= respawn_at[node.name]:
                    del respawn_at[node.name]
                    start([node], out)
    finally:
        out.write("[throw-cell up] stopping\n")
        stop(nodes)
        signals.restore()
    return status
