"""Helpers for tests over DDS: a client node spinning in the background, deadlines."""

from __future__ import annotations

import contextlib
import dataclasses
import faulthandler
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import rclpy
import yaml
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.subscription import Subscription

from throw_cell.bringup import start, stop, suite_commands
from throw_cell.node_support import LockedActionClient
from throw_cell.params import CellConfig, load_config
from throw_cell.plan_tables import config_key, table_file
from throw_interfaces.action import RunMonteCarlo
from throw_planner.search.plan_table import PlanTable, build_plan_table

DEADLINE = 20.0  # [s] for anything a test waits on
# [s] for a suite's start-up, not discovery: five processes loading rclpy, numpy and the
# kernels on two cores, the first of a run from a cold page cache
STARTUP_DEADLINE = 3 * DEADLINE
CONFIG = Path(__file__).resolve().parents[1] / "config" / "throw_cell.yaml"
SIMULATORS = ["simulator_node", "simulator_node_2"]  # of a suite started with two
# The planner's plan table (on by default) builds on a core for tens of seconds: off in
# the suites the tests start, but for the tests of the table itself.
NO_PLAN_TABLE = Path(__file__).resolve().parent / "no_plan_table.yaml"


# The paper's mode: its parabola, no torque limits (the shipped default is free flight)
PAPER_PLANNER = {"flight": "fixed", "torque_limits": [0.0, 0.0, 0.0]}


def paper_config() -> CellConfig:
    """The shipped parameters in the paper's mode."""
    config = load_config(CONFIG)
    return dataclasses.replace(config, planner=dataclasses.replace(
        config.planner, flight="fixed", torque_limits=(0.0, 0.0, 0.0)))


def suite_params(workdir: Path, paper: bool = True, **nodes: dict) -> Path:
    """The shipped parameter file with outputs in workdir, in the paper's mode unless
    told otherwise, and these node parameters."""
    document = yaml.safe_load(CONFIG.read_text())
    if paper:
        document["/**"]["ros__parameters"]["planner"].update(PAPER_PLANNER)
    document["monte_carlo_node"]["ros__parameters"]["output_dir"] = str(workdir / "mc")
    document["recorder_node"]["ros__parameters"]["output_dir"] = str(workdir / "bags")
    document["planner_node"]["ros__parameters"]["plan_table"] = False  # no build to wait on
    for node, parameters in nodes.items():
        document[node]["ros__parameters"].update(parameters)
    path = workdir / "params.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def start_table_planner(workdir: Path, landing_x_range: list[float], step: float, out
                        ) -> tuple[subprocess.Popen, CellConfig, PlanTable]:
    """A planner node in namespace /table with plan_table on (free flight, the shipped
    parameters but the table's range) and its table already in its cache folder."""
    document = yaml.safe_load(CONFIG.read_text())
    document["/**"]["ros__parameters"]["planner"]["table"] = {
        "landing_x_range": landing_x_range, "step": step}
    params = workdir / "params.yaml"
    params.write_text(yaml.safe_dump(document))
    config = load_config(params)
    table = build_plan_table(config.arm, config.task, config.planner, config.uncertainty,
                             config.table)
    table.save(table_file(workdir / "tables", config_key(config)))
    node = subprocess.Popen(
        [sys.executable, "-m", "throw_cell.planner_node", "--ros-args", "-r", "__ns:=/table",
         "--params-file", str(params), "-p", "plan_table:=true",
         "-p", f"table_cache_dir:={workdir / 'tables'}"], stdout=out,
        stderr=subprocess.STDOUT, start_new_session=True)
    return node, config, table


def action_client(harness: Harness, action_type, name: str) -> LockedActionClient:
    """An action client of the harness's node whose server answers."""
    client = LockedActionClient(harness.node, action_type, name)
    assert client.wait_for_server(DEADLINE), f"{name} did not come up"
    return client


def future_result(future, spinner: threading.Thread, timeout: float = DEADLINE):
    """The future's result, or a test failure at the deadline that says whether the
    answer came (future done) and whether the thread spinning its executor is alive,
    with every thread's stack on stderr (a harness gone deaf was seen once and not
    explained)."""
    event = threading.Event()
    future.add_done_callback(lambda _: event.set())
    if not event.wait(timeout):
        faulthandler.dump_traceback(all_threads=True)
        raise AssertionError(f"no answer within {timeout} s (future done: "
                             f"{future.done()}, spin thread alive: {spinner.is_alive()})")
    return future.result()


def use_fast_dds_profile(path: Path) -> None:
    """This process's participants use the nodes' Fast DDS profile, and the node processes
    the tests start choose their own (node_support.run; the recorder's lease is shorter).
    Fast DDS reads FASTRTPS_DEFAULT_PROFILES_FILE once, at a process's first
    participant: one made here, after which the variable goes."""
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        Node("fast_dds_profile", context=context).destroy_node()
    finally:
        rclpy.shutdown(context=context)
        del os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]


class Harness:
    """An rclpy context with one node spun by a background executor.

    The executor is single-threaded and entities are destroyed on its thread
    (`destroy`): rclpy's executor builds its wait set from the node's entities
    without a lock, and one destroyed from another thread meanwhile kills the spin
    thread ("cannot use Destroyable because destruction was requested"), after which
    no test of the module hears anything.
    """

    def __init__(self, name: str = "test_client") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def destroy(self, *entities) -> None:
        """Destroy subscriptions, clients, ... of the node, on the executor's thread."""
        done = threading.Event()

        def destroy_all() -> None:
            for entity in entities:
                if isinstance(entity, Subscription):
                    self.node.destroy_subscription(entity)
                else:
                    self.node.destroy_client(entity)
            done.set()

        self.executor.create_task(destroy_all)
        assert done.wait(DEADLINE), "the executor did not destroy the entities"

    def result(self, future, timeout: float = DEADLINE):
        """The future's result (future_result, with the harness's spin thread)."""
        return future_result(future, self.thread, timeout)

    def call(self, client, request, timeout: float = DEADLINE):
        assert client.wait_for_service(timeout), f"{client.srv_name} not available"
        return self.result(client.call_async(request), timeout)

    def run_action(self, client, goal, timeout: float = DEADLINE, feedback=None):
        """(status, result) of an action goal."""
        assert client.wait_for_server(timeout), "action server not available"
        handle = self.result(client.send_goal_async(goal, feedback_callback=feedback), timeout)
        assert handle.accepted
        response = self.result(handle.get_result_async(), timeout)
        return response.status, response.result


def plan_torques(plan) -> np.ndarray:
    """A core plan's torques as its ThrowPlan message and a simulator carry them: the
    motion's samples, then the follow-through's (one joint state each)."""
    return np.vstack([plan.evaluation.motion.candidate(0)["torque"], plan.follow_through.torque.T])


def campaign_goal(mode: str, record: bool = False, trials: int = 20) -> RunMonteCarlo.Goal:
    return RunMonteCarlo.Goal(release_x=[0.264], trials=trials, initial_angle_std=0.005,
                              coulomb_friction=[0.0, 1.0], seed=11, mode=mode, record=record)


def set_parameter(harness, node_name: str, name: str, value: ParameterValue):
    client = harness.node.create_client(SetParameters, f"/{node_name}/set_parameters")
    response = harness.call(client, SetParameters.Request(
        parameters=[Parameter(name=name, value=value)]))
    harness.destroy(client)
    return response.results[0]


def string_array(values: list[str]) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=values)


def boolean(value: bool) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)


def double_array(values: list[float]) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values)


def wait_until(condition: Callable[[], bool], timeout: float = DEADLINE,
               what: str = "condition") -> None:
    """Poll a condition (e.g. matched endpoints) until it holds or the deadline passes."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def wait_for_ready(log: Path, names: Iterable[str], what: str = "the suite ready") -> None:
    """Until every named node has logged its "ready" line in a suite's log (this suite's
    own: a graph can still show the nodes of a suite a previous test stopped)."""
    names = list(names)
    wait_until(lambda: all(f"[{name}]: ready" in log.read_text() for name in names),
               timeout=STARTUP_DEADLINE, what=what)


def start_suite(params_file: Path, simulators: int = 1, log: Path | None = None,
                *options: str):
    """`throw-cell up` (with more options) in a subprocess, its planner without a plan
    table (NO_PLAN_TABLE, the last parameter file); stop it with stop_suite."""
    out = open(log, "w") if log else subprocess.DEVNULL  # noqa: SIM115 (closed in stop_suite)
    process = subprocess.Popen([str(Path(sys.executable).parent / "throw-cell"), "up",
                                "--params-file", str(params_file), "--simulators",
                                str(simulators), *options, "--params-file",
                                str(NO_PLAN_TABLE)], stdout=out,
                               stderr=subprocess.STDOUT, start_new_session=True)
    process.log_stream = out
    return process


def stop_suite(process: subprocess.Popen, timeout: float = DEADLINE) -> int:
    """Ctrl-C the suite and its exit status; one that does not stop in time is killed
    with all its nodes (its own process group), so that none answers in a later test."""
    process.send_signal(2)  # SIGINT, as Ctrl-C
    try:
        return process.wait(timeout)
    finally:
        if process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        if process.log_stream is not subprocess.DEVNULL:
            process.log_stream.close()


def describe_suite(process: subprocess.Popen, harness: Harness) -> str:
    """For a failed test's report: the nodes the test client sees, and each node process
    of a `throw-cell up` suite with its Python stacks (py-spy), or that it has exited."""
    seen = sorted(f"{namespace.rstrip('/')}/{name}" for name, namespace in
                  harness.node.get_node_names_and_namespaces())
    parts = [f"the test client sees: {', '.join(seen)}"]
    if process.poll() is not None:
        return "\n".join([*parts, f"throw-cell up exited with status {process.returncode}"])
    for pid in child_processes(process.pid):
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue  # ended meanwhile
        node = next((arg.decode().split(":=")[1] for arg in command
                     if arg.startswith(b"__node:=")), str(pid))
        parts += [f"{node} (pid {pid}) is running; its threads:", python_stacks(pid)]
    return "\n".join(parts)


def child_processes(pid: int) -> list[int]:
    """The processes whose parent is pid."""
    children = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue  # a process that ended meanwhile
            if parent == pid:
                children.append(int(entry.name))
    return sorted(children)


def bag_records(bag: Path, topic: str) -> list[tuple[int, object]]:
    """(log time [ns], message) of one topic in a bag, read back with rosbags."""
    from rosbags.rosbag2 import Reader

    from throw_cell.bag import cell_typestore

    typestore = cell_typestore()
    with Reader(bag) as reader:
        return [(stamp, typestore.deserialize_cdr(raw, connection.msgtype))
                for connection, stamp, raw in reader.messages() if connection.topic == topic]


class Cell:
    """The suite's nodes as separate processes that a test can kill and restart.

    Unlike `throw-cell up`, which stops everything when one node dies, the others
    keep running here: that is what the fault tests need.
    """

    def __init__(self, params_file: Path, simulators: int, log: Path) -> None:
        self.log = open(log, "w")  # noqa: SIM115 (closed in stop)
        self.nodes = {node.name: node for node in suite_commands(params_file, simulators)}
        start(list(self.nodes.values()), self.log)

    def process(self, name: str) -> subprocess.Popen:
        return self.nodes[name].process

    def signal(self, name: str, signum: int, timeout: float = DEADLINE) -> int:
        """Send a signal to one node and wait for it to exit; its exit status."""
        process = self.process(name)
        process.send_signal(signum)
        return process.wait(timeout)

    def restart(self, name: str) -> None:
        assert self.process(name).poll() is not None, f"{name} is still running"
        start([self.nodes[name]], self.log)

    def stop(self) -> None:
        """Stop every node; the log says which had exited before, with what status, and
        holds the native stacks of any that did not stop on SIGINT (a hung node)."""
        for name, node in self.nodes.items():
            if node.process.poll() is not None:
                self.note(f"{name} had exited with status {node.process.returncode}")
        stop(list(self.nodes.values()), stuck=self.take_stacks)
        self.log.close()

    def take_stacks(self, node) -> None:
        self.note(f"{node.name} did not stop on SIGINT; its threads:")
        self.log.write(native_stacks(node.process.pid))

    def note(self, line: str) -> None:
        self.log.write(f"[cell] {line}\n")
        self.log.flush()

    def describe(self, failure: str = "", lines: int = 40) -> str:
        """For a failed test's report, most telling first (CI keeps a long report's head
        and tail only): this cell's notes, each node's state, the warnings and errors the
        nodes logged, an exited node's last lines; then the stacks of the running nodes
        the failure names (all, if it names none): Python (py-spy), then native, compact
        (a node hung inside Fast DDS)."""
        self.log.flush()
        output = Path(self.log.name).read_text(errors="replace").splitlines()
        parts = [line for line in output if line.startswith("[cell]")]
        running = {name: node.process.pid for name, node in self.nodes.items()
                   if node.process.poll() is None}
        for name, node in self.nodes.items():
            parts.append(f"{name} (pid {node.process.pid}) is running" if name in running
                         else f"{name} exited with status {node.process.returncode}")
        logged = [line for line in output if re.search(r"\]\[(WARN|ERROR|FATAL)\]", line)]
        parts += ["warnings and errors the nodes logged (the last ones):", *logged[-lines:]]
        for name in self.nodes.keys() - running.keys():
            parts.append(f"{name}'s last lines:")
            parts += [line for line in output if line.startswith(f"[{name}]")][-lines:]
        named = [name for name in running if re.search(rf"\b{name}\b", failure)]
        for name in named or running:
            parts += [f"{name}'s threads:", python_stacks(running[name]),
                      compact_stacks(native_stacks(running[name]))]
        return "\n".join(parts)

    def report_unseen(self, name: str, action: str, client_view: list[str]) -> None:
        """Log why a running node's action server is not seen by a test client: the
        nodes that client sees, what a fresh process sees, the node's Fast DDS shared
        memory mappings and its native stacks."""
        pid = self.process(name).pid
        self.note(f"{name} (pid {pid}) not seen; the test client sees nodes {client_view}; "
                  f"a fresh process sees: {fresh_view(action)}")
        with contextlib.suppress(OSError):
            maps = Path(f"/proc/{pid}/maps").read_text().splitlines()
            self.note(f"{name} maps {sorted({m.split()[-1] for m in maps if 'fastrtps' in m})}")
        self.log.write(native_stacks(pid))
        self.log.flush()


FRESH_VIEW = """
import sys, rclpy
from rclpy.action import ActionClient
from throw_interfaces.action import ExecuteThrow
rclpy.init()
node = rclpy.create_node("fresh_view")
ready = ActionClient(node, ExecuteThrow, sys.argv[1]).wait_for_server(timeout_sec=5.0)
print(f"server ready {ready}; nodes {sorted(node.get_node_names())}")
"""


def fresh_view(action: str) -> str:
    """Whether a new process finds an ExecuteThrow server, and the nodes it sees."""
    try:
        return subprocess.run([sys.executable, "-c", FRESH_VIEW, action], capture_output=True,
                              text=True, timeout=30).stdout.strip()
    except subprocess.TimeoutExpired:
        return "(no answer in 30 s)"


def python_stacks(pid: int) -> str:
    """Every thread's Python stack of a process (py-spy dump, which reads it from outside:
    a node hung in native code, even holding the GIL, still shows where)."""
    py_spy = Path(sys.executable).parent / "py-spy"
    try:
        return subprocess.run([str(py_spy), "dump", "--pid", str(pid)], capture_output=True,
                              text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"(no stacks: {error})"


INTERPRETER_FRAMES = re.compile(r"(nptl|sysdeps|Python|Objects|Include|Modules|python-build)/")
"""Where the frames of the C library and of CPython itself come from."""


def compact_stacks(stacks: str, frames: int = 12) -> str:
    """gdb's backtraces without addresses, arguments, gdb's chatter or the frames of the C
    library and CPython: each thread's innermost frames of Fast DDS, rcl and the rest."""
    kept, depth = [], 0
    for line in stacks.splitlines():
        if line.startswith("Thread "):
            kept.append(line)
            depth = 0
        elif depth < frames and (frame := re.match(
                r"#(\d+)\s+(?:0x[0-9a-f]+ in )?(\S+) \(.*?(?:\) (?:at|from) (\S+))?$", line)):
            if frame[3] and INTERPRETER_FRAMES.search(frame[3]):
                continue
            kept.append(f"  #{frame[1]} {frame[2]}" + (f" {frame[3]}" if frame[3] else ""))
            depth += 1
    return "\n".join(kept)


def native_stacks(pid: int) -> str:
    """Every thread's native stack of a process, by gdb if there is one."""
    try:
        stacks = subprocess.run(["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt"],
                                capture_output=True, text=True, timeout=60).stdout
        return "".join(line for line in stacks.splitlines(keepends=True)
                       if not line.startswith("[New LWP"))
    except (OSError, subprocess.TimeoutExpired) as error:
        return f"(no stacks: {error})\n"
