"""`throw-cell up`: every node starts, Ctrl-C stops them all, a dead node stops the suite."""

import contextlib
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import CONFIG, DEADLINE, start_suite, stop_suite, wait_for_ready, wait_until

pytestmark = pytest.mark.dds

NODES = {"/planner_node", "/simulator_node", "/monte_carlo_node", "/recorder_node"}


def processes_with(marker: str) -> list[int]:
    """PIDs whose command line names the marker (our unique params file)."""
    found = subprocess.run(["pgrep", "-f", marker], capture_output=True, text=True)
    return [int(pid) for pid in found.stdout.split()]


@pytest.fixture
def unique_params(tmp_path) -> Path:
    path = tmp_path / "up_params.yaml"
    shutil.copy(CONFIG, path)
    return path


def node_names(harness) -> set[str]:
    return {f"{ns.rstrip('/')}/{name}" for name, ns in
            harness.node.get_node_names_and_namespaces()}


@contextlib.contextmanager
def suite_up(harness, params: Path, log: Path, names: set[str], simulators: int = 1,
             *options: str):
    """`throw-cell up` until every named node of this suite is ready and in the graph.

    The "ready" lines are this suite's own (a graph can still show nodes of a suite that
    a previous test stopped); whatever the test does, no process of it outlives it, so a
    failure here cannot leave a suite that answers in the next test's place.
    """
    process = start_suite(params, simulators, log, *options)
    try:
        wait_for_ready(log, (name[1:] for name in names), "every node ready")
        wait_until(lambda: node_names(harness) >= names, what="every node in the graph")
        yield process
    finally:
        if process.poll() is None:
            stop_suite(process)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)  # the nodes of a suite that hung
        for pid in processes_with(str(params)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_up_starts_every_node_and_ctrl_c_stops_them(harness, unique_params, tmp_path):
    log = tmp_path / "up.log"
    names = NODES | {"/simulator_node_2"}
    with suite_up(harness, unique_params, log, names, 2) as process:
        assert len(processes_with(str(unique_params))) == 6  # up and its five nodes
        assert stop_suite(process) == 0
        wait_until(lambda: not processes_with(str(unique_params)), what="no processes left")
    text = log.read_text()
    assert "[throw-cell up] stopping" in text
    assert "Traceback" not in text and "exception" not in text.lower(), text


def test_a_dying_node_stops_the_suite_with_an_error(harness, unique_params, tmp_path):
    with suite_up(harness, unique_params, tmp_path / "up.log", NODES) as process:
        planner = [pid for pid in processes_with(str(unique_params))
                   if "planner_node" in Path(f"/proc/{pid}/cmdline").read_text()]
        assert len(planner) == 1
        subprocess.run(["kill", "-KILL", str(planner[0])], check=True)
        assert process.wait(DEADLINE) == 1
        wait_until(lambda: not processes_with(str(unique_params)), what="no processes left")
    assert "planner_node exited with status -9" in (tmp_path / "up.log").read_text()


def node_process(params: Path, name: str) -> list[int]:
    return [pid for pid in processes_with(str(params))
            if f"__node:={name}\0" in Path(f"/proc/{pid}/cmdline").read_text()]


def test_respawn_starts_a_killed_node_again(harness, unique_params, tmp_path):
    log = tmp_path / "up.log"
    with suite_up(harness, unique_params, log, NODES, 1, "--respawn", "2.5") as process:
        [old] = node_process(unique_params, "simulator_node")
        subprocess.run(["kill", "-KILL", str(old)], check=True)
        wait_until(lambda: node_process(unique_params, "simulator_node") not in ([], [old]),
                   what="a new simulator_node process")
        wait_until(lambda: harness.node.count_publishers("/joint_states") == 1,
                   what="the new simulator publishing")
        assert process.poll() is None  # the suite stayed up
        assert stop_suite(process) == 0
        wait_until(lambda: not processes_with(str(unique_params)), what="no processes left")
    assert "simulator_node exited with status -9; respawning in 2.5 s" in log.read_text()


def test_up_refuses_a_bad_params_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    arm:\n      link_masses: [0.5, -0.5, 0.4]\n")
    result = subprocess.run([str(Path(sys.executable).parent / "throw-cell"), "up",
                             "--params-file", str(bad)], capture_output=True, text=True,
                            timeout=DEADLINE)
    assert result.returncode == 2
    assert "arm.link_masses must be positive" in result.stderr
    assert not processes_with(str(bad))
