"""What every throw_cell node shares: parameters with descriptors, validation, main().

The parameter schema (`throw_cell.params`) is declared here with ROS descriptors
(type, description, ranges, choices). A node that cannot start with its parameters
logs one line naming the parameter and exits with status 2.
"""

from __future__ import annotations

import difflib
import itertools
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.action import ActionClient, ActionServer
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.timer import Timer

from throw_cell.params import (
    PARAMETERS,
    CellConfig,
    ParameterSpec,
    build_config,
    check_value,
    default_params_file,
    read_params_sections,
)
from throw_cell.stop_signals import StopSignals
from throw_planner.model.compiled import keep_freed_memory, launch_from_one_thread

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Last value kept for late subscribers (plans, statistics, markers)."""
SERVICE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""For services and their clients: every request and every response is kept until taken.

The default keeps 10 and drops the oldest: at a server, the rest of a flood of requests;
at a client, its own answer, because every client's reader of a service gets the answers
to all of its clients and drops the others' only as it takes them (50 clients of one
server in one process lost 38% of their answers so, none with KEEP_ALL).
"""
ACTION_QOS = {"goal_service_qos_profile": SERVICE_QOS,
              "result_service_qos_profile": SERVICE_QOS,
              "cancel_service_qos_profile": SERVICE_QOS}
"""ActionServer and ActionClient keyword arguments: their three services with SERVICE_QOS."""

_TYPES = {
    "bool": ParameterType.PARAMETER_BOOL,
    "integer": ParameterType.PARAMETER_INTEGER,
    "double": ParameterType.PARAMETER_DOUBLE,
    "string": ParameterType.PARAMETER_STRING,
    "bool_array": ParameterType.PARAMETER_BOOL_ARRAY,
    "integer_array": ParameterType.PARAMETER_INTEGER_ARRAY,
    "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "string_array": ParameterType.PARAMETER_STRING_ARRAY,
}


RESULT_GRACE = 0.5  # [s] after a goal's end (its status), before its result is asked again
RESULT_REQUESTS = 3  # a goal's result requests before the client stops asking: the last
# goes out within about 2.25 s of the end, before the simulators' result_timeout (3 s)
ENDED = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_CANCELED, GoalStatus.STATUS_ABORTED)


@dataclass
class PendingResult:
    """A goal's result that a caller waits for, and the requests sent for it."""

    future: Future  # the caller's, completed by the first answer
    goal_handle: Any
    asked: float = 0.0  # when the last request went
    requests: int = 0


class CellNode(Node):
    """A Node whose publishers have no QoS event handlers unless given some.

    rclpy gives every publisher two by default (incompatible QoS and type, which log a
    warning), and each is a waitable that its executor adds to the wait set it rebuilds
    at every wake-up: a simulator's 12 nearly doubled the cost of a wake-up. A reader
    with incompatible QoS or type is still
    reported: by the reader's node, whose subscription warns the same way.
    """

    def create_publisher(self, *args, event_callbacks: PublisherEventCallbacks | None = None,
                         **kwargs):
        return super().create_publisher(*args, event_callbacks=event_callbacks or
                                        PublisherEventCallbacks(use_default_callbacks=False),
                                        **kwargs)


class LockedActionClient(ActionClient):
    """An ActionClient that may be called from threads other than the executor's, and
    that asks again for a result that does not come.

    rclpy's ActionClient registers a request's future only after sending the request;
    a response that an executor thread takes and executes in between is dropped
    ("Ignoring unexpected ... response") and the future never completes. Here sending
    and executing share a lock, as rclpy's service Client does for its requests. Its
    services use SERVICE_QOS unless told otherwise.

    A server's request reader drops what a client's writer sends before the reader
    has matched that writer (discovery is not symmetric: the client may already see the
    server); a result request sent just after a client started can be lost so, and the
    goal's result never comes. When a goal's status says it ended and its result has
    not come RESULT_GRACE later, the result is requested again (results are kept by the
    server for its result_timeout), while the server is in the graph and up to
    RESULT_REQUESTS requests in all; the first answer completes the future, however late
    it comes.

    `listen(False)` takes the client out of its node's wait set: every client of a
    server gets the status and feedback of every goal, its own or not, and an idle
    Monte-Carlo node spent more CPU on each throw another client sent than the
    simulator spent throwing it.
    Out of it, DDS keeps only the last of those (keep-last topics), and rmw drops the
    answers to other clients' requests without waking anyone, as before.
    """

    def __init__(self, node, *args, **kwargs) -> None:
        super().__init__(node, *args, **{**ACTION_QOS, **kwargs})
        self._listening = True  # rclpy's ActionClient adds itself to its node's waitables
        self._request_lock = threading.RLock()
        self._results: dict[bytes, PendingResult] = {}  # by goal uuid
        self._result_check = self._new_result_check()

    def send_goal_async(self, *args, **kwargs):
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            future = Future()
            self._results[bytes(goal_handle.goal_id.uuid)] = PendingResult(future, goal_handle)
            self._request_result(goal_handle)
            return future

    def _request_result(self, goal_handle) -> None:
        """With the request lock held: one more result request for the goal."""
        uuid = bytes(goal_handle.goal_id.uuid)
        pending = self._results[uuid]
        pending.asked, pending.requests = time.monotonic(), pending.requests + 1
        request = super()._get_result_async(goal_handle)
        request.add_done_callback(lambda answer: self._result_came(uuid, answer))

    def _result_came(self, uuid: bytes, answer) -> None:
        with self._request_lock:
            pending = self._results.pop(uuid, None)
        if pending is not None and not pending.future.done():
            pending.future.set_result(answer.result())

    def _ask_again_for_results(self) -> None:
        """Ask again for the results of ended goals that have not come. A goal whose
        requests are all sent still waits for an answer: a server that was held up (a
        writer blocked by a killed reader) answers them late, and the first completes it."""
        now = time.monotonic()
        with self._request_lock:
            for uuid, pending in list(self._results.items()):
                if pending.future.done():
                    del self._results[uuid]
                elif (pending.requests < RESULT_REQUESTS and pending.goal_handle.status in ENDED
                      and now - pending.asked > RESULT_GRACE and self.server_is_ready()):
                    self._node.get_logger().warning(
                        f"{self._action_name}: goal {uuid.hex()[:8]} ended but its result has "
                        f"not come; asking for it again")
                    self._request_result(pending.goal_handle)

    def listen(self, listening: bool) -> None:
        """Put the client in its node's wait set (True), where it takes what its server
        sends, or take it out (False). Its result-check timer (a wake-up four times a
        second) exists only while it listens: destroyed, not cancelled, since rclpy 7.1.6
        fails to take a timer cancelled after its wait found it ready ("timer is
        canceled", ros2/rclpy#1485) and leaves its callback group taken for good; a
        destroyed one it skips."""
        with self._request_lock:
            if listening != self._listening:
                if listening:
                    self._node.add_waitable(self)
                    self._result_check = self._new_result_check()
                else:
                    self._node.remove_waitable(self)
                    self._node.destroy_timer(self._result_check)
                self._listening = listening

    def _new_result_check(self) -> Timer:
        return self._node.create_timer(RESULT_GRACE / 2, self._ask_again_for_results,
                                       callback_group=self.callback_group)

    def quiet(self) -> bool:
        """Whether no request of this client waits for an answer (goal, cancel, result)."""
        with self._request_lock:
            return not (self._pending_goal_requests or self._pending_cancel_requests
                        or self._pending_result_requests or self._results)

    def destroy(self) -> None:
        self.listen(True)  # rclpy's destroy takes it out of its node's waitables
        self._node.destroy_timer(self._result_check)
        super().destroy()

    async def execute(self, taken_data):
        with self._request_lock:
            await super().execute(taken_data)


class LockedActionServer(ActionServer):
    """An ActionServer that lists a finished goal in its status messages for a shorter
    time than it keeps its result, and forgets an expired goal only once its result is
    set.

    Every status message lists each goal that rcl has not expired yet, and every client
    of the server converts each one (three a goal): with a result_timeout of seconds a
    busy simulator's status messages hold hundreds of goals, each costly to convert. Here
    rcl expires a goal status_timeout after its end, and its result is kept for
    result_timeout from the end all the same (at least: it is forgotten at a later
    expiry), since result requests are answered from this server's own registry.

    A goal's expiry starts when it ends (succeed, abort, canceled), and its execute task
    sets the result just after. rclpy (7.1.6) forgets an expired goal's handle and result
    future at once: a task held up past the expiry in between (every thread of a node
    waits while a blocked publish holds the GIL) fails with a KeyError that ends the
    executor's spin, and the node exits (ros2/rclpy#1667). Here the goal is forgotten
    only once its result is set, and a result request is looked up under the same lock.
    (Keeping the goal handle past rcl's expiry is safe: rclpy's holds a copy of rcl's.)
    Its services use SERVICE_QOS unless told otherwise.
    """

    def __init__(self, node, *args, result_timeout: float = 900.0,
                 status_timeout: float | None = None, **kwargs) -> None:
        status_timeout = result_timeout if status_timeout is None else min(status_timeout,
                                                                           result_timeout)
        super().__init__(node, *args, **{**ACTION_QOS, **kwargs}, result_timeout=status_timeout)
        self._kept_after_status = result_timeout - status_timeout  # [s]
        self._registry_lock = threading.Lock()
        self._kept: deque[tuple[float, bytes]] = deque()  # (forget at [monotonic s], uuid)

    async def _execute_expire_goals(self, expired_goals) -> None:
        for goal in expired_goals:
            uuid = bytes(goal.goal_id.uuid)
            with self._registry_lock:
                future = self._result_futures.get(uuid)
            if future is not None:  # now, or when the goal's task sets its result
                future.add_done_callback(lambda _, uuid=uuid: self._keep(uuid))
        self._forget_results_kept_long_enough()

    def _keep(self, uuid: bytes) -> None:
        """A goal rcl has expired whose result is set: kept for the rest of its time."""
        with self._registry_lock:
            self._kept.append((time.monotonic() + self._kept_after_status, uuid))
        if self._kept_after_status <= 0.0:
            self._forget_results_kept_long_enough()

    def _forget_results_kept_long_enough(self) -> None:
        now = time.monotonic()
        while True:
            with self._registry_lock:
                if not self._kept or self._kept[0][0] > now:
                    return
                _, uuid = self._kept.popleft()
            self._forget(uuid)

    def _forget(self, uuid: bytes) -> None:
        with self._registry_lock:
            goal_handle = self._goal_handles.pop(uuid, None)
            future = self._result_futures.pop(uuid, None)
        if goal_handle is not None:
            goal_handle.destroy()
        if future is not None:
            self.remove_future(future)

    async def execute(self, taken_data) -> None:
        for kind in ("goal", "result"):  # (header, request)
            if kind in taken_data:
                goal_id = taken_data[kind][1].goal_id  # (the setter would copy the view)
                goal_id._uuid = goal_id.uuid.view(HexGoalId)
        await super().execute(taken_data)

    async def _execute_get_result_request(self, request_header_and_message) -> None:
        with self._registry_lock:  # rclpy's runs to its end without suspending
            await super()._execute_get_result_request(request_header_and_message)


class HexGoalId(np.ndarray):
    """A goal id's uint8[16] array that formats as hex. rclpy's ActionServer formats a
    request's goal id for a debug message whether debug is enabled or not, five times a
    goal, and numpy's str of the array is slow (a few % of a simulator's Python time);
    LockedActionServer views the ids of the requests it takes as this."""

    def __format__(self, spec: str) -> str:
        return bytes(self).hex()


def publish_stream(publisher, message, logger) -> None:
    """Publish a sample of a keep-all stream (simulator_node.STREAM_QOS); a warning
    instead if it found no room (a reader has acknowledged none of the writer's last
    5000 for max_blocking_time: one that hangs and has not been dropped yet), and the
    caller goes on without it."""
    try:
        publisher.publish(message)
    except RuntimeError as error:  # rcl's RCLError: the write timed out
        logger.warning(f"{publisher.topic_name}: a sample was not published ({error}); a "
                       "reader has acknowledged none of the last 5000",
                       throttle_duration_sec=1.0)


ROS_PARAMETER_PREFIXES = ("use_sim_time", "qos_overrides.", "start_type_description_service")
"""Parameters rclpy itself declares on every node."""


class StartupError(RuntimeError):
    """The node cannot start; the message names the parameter and the reason."""


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    description = spec.description
    if spec.choices:
        description += f" (one of: {', '.join(spec.choices)})"
    result = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type_name],
                                 description=description)
    if spec.choices:
        result.additional_constraints = f"one of: {', '.join(spec.choices)}"
    if spec.minimum is not None and spec.type_name == "double":
        result.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    elif spec.minimum is not None and spec.type_name == "integer":
        result.integer_range = [IntegerRange(
            from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
    return result


def plain(value: Any) -> Any:
    """A parameter value as plain Python (arrays as lists)."""
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return list(value)


def declare(node: Node, specs: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Declare parameters with descriptors; the values they took, checked.

    A parameter given to the node (params file or -p) that neither the node nor the
    suite's shared schema knows is refused: a misspelt name would silently keep the
    default otherwise.
    """
    specs = list(specs)
    known = {spec.name for spec in [*PARAMETERS, *specs]}
    for name in sorted(node._parameter_overrides):  # rclpy has no public getter
        if name not in known and not name.startswith(ROS_PARAMETER_PREFIXES):
            close = difflib.get_close_matches(name, sorted(known), n=1)
            raise StartupError(f"unknown parameter '{name}'" + (
                f" (did you mean '{close[0]}'?)" if close else ""))
    values = {}
    for spec in specs:
        try:
            value = plain(node.declare_parameter(spec.name, spec.default,
                                                 descriptor(spec)).value)
        except Exception as error:  # rclpy raises several exception types here
            given = node._parameter_overrides.get(spec.name)
            raise StartupError(value_problem(spec.name, given, specs) or
                               f"parameter '{spec.name}': {error}") from None
        try:
            values[spec.name] = check_value(spec.name, value, specs_by_name(specs))
        except ValueError as error:
            raise StartupError(str(error)) from None
    return values


def value_problem(name: str, given: Parameter | None,
                  specs: Iterable[ParameterSpec]) -> str | None:
    """What the schema says is wrong with a given value (e.g. an integer for a double)."""
    if given is None:
        return None
    try:
        check_value(name, plain(given.value), specs_by_name(specs))
    except ValueError as error:
        return str(error)
    return None


def specs_by_name(specs: Iterable[ParameterSpec]) -> dict[str, ParameterSpec]:
    return {spec.name: spec for spec in specs}


class CellParameters:
    """The suite's shared parameters on a node, validated whenever they change.

    A change that would make an invalid model, task or planner is rejected with the
    reason; an accepted change takes effect for the next request.
    """

    def __init__(self, node: Node, extra: Iterable[ParameterSpec] = ()) -> None:
        self._specs = specs_by_name([*PARAMETERS, *extra])
        self._values = declare(node, self._specs.values())
        try:
            self._config = build_config(self._values)
        except ValueError as error:
            raise StartupError(str(error)) from None
        node.add_on_set_parameters_callback(self._validate)

    @property
    def config(self) -> CellConfig:
        return self._config

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        values = dict(self._values)
        try:
            for parameter in parameters:
                if parameter.name not in self._specs:
                    continue
                values[parameter.name] = check_value(parameter.name, plain(parameter.value),
                                                     self._specs)
            config = build_config(values)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._values, self._config = values, config
        return SetParametersResult(successful=True)


SHUTDOWN_GRACE = 2.0
"""How long a stopping node waits for the callbacks still running [s]."""
WAKE_PERIOD = 0.1
"""The period of a node's wake timer [s]: how soon a stopping node sees SIGINT or
SIGTERM (the signal handler runs in the main thread once its wait returns)."""


class NodeExecutor(MultiThreadedExecutor):
    """A MultiThreadedExecutor whose running callbacks can be waited for at shutdown.

    Ctrl-C ends the spin in the main thread while worker threads may still be in
    callbacks; destroying the node under them invalidates their entities mid-call
    (InvalidHandle, printed as "exception was never retrieved") and lets the recorder's
    final stop race its own writes. rclpy's Executor.shutdown(timeout) does not wait for
    them (jazzy).
    """

    def wait_for_callbacks(self, timeout: float) -> bool:
        """After spin: wait for the started callbacks, then shut down; False if some still
        run. (Shutting down first destroys the guard condition that each callback
        triggers when it ends: "cannot use Destroyable".)"""
        deadline = time.monotonic() + timeout
        while any(not task.done() for task in self._futures):  # the callbacks it started
            if time.monotonic() >= deadline:
                break
            time.sleep(0.005)
        finished = all(task.done() for task in self._futures)
        for task in self._futures:
            error = task.exception() if task.done() else None
            if error is not None:
                print(f"callback failed while stopping: {error!r}", file=sys.stderr)
        self.shutdown()
        return finished


def run(node_factory: Callable[[], Node], name: str, args: list[str] | None = None,
        threads: int = 2, profile: str = "fastdds.xml",
        publication: str = "ASYNCHRONOUS") -> int:
    """init, build the node, spin until Ctrl-C or SIGTERM, shut down cleanly.

    rclpy's own signal handlers shut the context down from a thread of theirs at once,
    under callbacks still running in the executor's workers: a planner node that got
    SIGINT just after answering a plan then sometimes crashed (SIGSEGV) or never
    stopped. Here the signals only set a flag (StopSignals) that the spin loop, woken
    by a timer every WAKE_PERIOD, sees; then the callbacks finish, the node is destroyed
    and the context shut down, in that order. (A timeout of spin_once would do the same,
    but rclpy makes a timer for it at every wake-up: 5% of a simulator's Python time.)

    `profile` is the node's Fast DDS profile in the package's config folder, used unless
    the user chose one (FASTRTPS_DEFAULT_PROFILES_FILE); `publication` its writers' mode
    unless RMW_FASTRTPS_PUBLICATION_MODE is set. Returns the process exit status: 2
    when the node cannot start.
    """
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                          str(default_params_file().parent / profile))
    # ASYNCHRONOUS: writers hand samples to Fast DDS's sending thread, which packs the
    # queued ones into few datagrams, outside the GIL (a throw's joint states in a tenth
    # as many datagrams as samples), which makes a simulator's trial cheaper. SYNCHRONOUS
    # sends on the calling thread, without waking that
    # one: for a node that answers requests rather than streams.
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", publication)
    keep_freed_memory()  # the kernels' arrays, for their next call (no page faults)
    launch_from_one_thread()  # the executor's threads call kernels: one libgomp team
    node = executor = None
    signals = StopSignals()
    try:
        check_params_files(sys.argv if args is None else args)
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as error:  # rcl's RCLError: arguments it cannot parse
            raise StartupError(str(error).split(", at /")[0]) from None
        node = node_factory()
        node.create_timer(WAKE_PERIOD, lambda: None, ReentrantCallbackGroup(),  # not sim time
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        executor = NodeExecutor(num_threads=threads)
        executor.add_node(node)
        while not signals.received and rclpy.ok():
            executor.spin_once()
    except StartupError as error:
        print(f"[{name}] cannot start: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None and not executor.wait_for_callbacks(SHUTDOWN_GRACE):
            print(f"[{name}] stopping with callbacks still running after {SHUTDOWN_GRACE} s",
                  file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        signals.restore()
    return 0


def check_params_files(args: list[str]) -> None:
    """The --params-file files among ROS arguments, checked before rcl reads them."""
    for flag, path in itertools.pairwise(args):
        if flag == "--params-file":
            try:
                read_params_sections(path)
            except ValueError as error:
                raise StartupError(str(error)) from None
