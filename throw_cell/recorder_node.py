"""recorder_node: records the suite's topics into rosbag2 bags (MCAP) with rosbags.

Subscriptions are raw: the CDR bytes DDS delivers are written unchanged, with the
type's RIHS01 hash and the publishers' QoS in metadata.yaml, as `ros2 bag record`
does. As there, a recording subscribes at its start and unsubscribes at its stop: a
bag holds what is published after its start, and the last samples of latched topics
(the plan being thrown); topics that appear later are picked up while recording. An
idle recorder has no subscriptions, so the simulators send it nothing (a subscribed
one slowed their throws measurably). The bag is closed on stop, on
SIGINT/SIGTERM and when the node is destroyed; while recording, what has arrived is put
on disk every `flush_period`, so that a recorder killed outright leaves a file
`throw-cell recover` turns into a complete bag.

The streams' subscriptions belong to a node of their own (`<name>_streams`) that no
executor spins: a thread takes their queues every `drain_period`. An executor would
wake for every message and rebuild its wait set each time, which during a campaign
cost more than taking and writing the messages.
"""

from __future__ import annotations

import importlib
import sys
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from throw_cell.bringup import RECORDED_TOPICS
from throw_cell.node_support import SERVICE_QOS, CellNode, declare, run
from throw_cell.params import ParameterSpec
from throw_cell.recording import Recording
from throw_interfaces.srv import StartRecording, StopRecording

DRAIN_LIMIT = 5000  # messages taken from one subscription in one go
STATE_TYPE = "sensor_msgs/msg/JointState"  # a stream that flows while its arm rests
NODE_PARAMETERS = (
    ParameterSpec("topics", RECORDED_TOPICS, "topics recorded when a start request names none "
                  "(throw-cell up adds the streams of simulator_node_2, ...)",
                  fixed_length=False),
    ParameterSpec("output_dir", "results/bags", "where bags without an explicit path go"),
    ParameterSpec("autostart", False, "start recording when the node starts"),
    ParameterSpec("discovery_period", 0.2, "how often to look for topics not yet seen [s]",
                  0.01, 60.0),
    ParameterSpec("match_timeout", 2.0,
                  "at start, wait this long for subscriptions to match publishers, and for "
                  "the streams of the nodes a start request names [s]", 0.0, 60.0),
    ParameterSpec("settle_time", 0.2,
                  "a stop closes the bag once no message came for this long since the stop "
                  "began [s] (samples on their way, or that DDS repairs, arrive late)",
                  0.0, 60.0),
    ParameterSpec("max_settle_time", 10.0, "a stop waits at most this long for quiet [s]",
                  0.0, 600.0),
    ParameterSpec("shutdown_grace", 1.0,
                  "a recorder shutting down (Ctrl-C, SIGTERM) still writes what arrives for "
                  "up to this long, until settle_time passes without a message [s]: what was "
                  "published just before the signal is on its way", 0.0, 60.0),
    ParameterSpec("drain_period", 0.005,
                  "take what has arrived on the recorded streams this often [s] (DDS queues "
                  "up to 100000 samples a stream in between)", 0.001, 60.0),
    ParameterSpec("flush_period", 0.5,
                  "write recorded messages to disk this often [s]: what a recorder killed "
                  "with SIGKILL can lose", 0.01, 60.0),
)


class RecorderNode(CellNode):
    """Start/stop services around a Recording, with topic discovery."""

    def __init__(self, **kwargs) -> None:
        super().__init__("recorder_node", **kwargs)
        self.parameters = declare(self, NODE_PARAMETERS)
        self.recording: Recording | None = None
        # topic: (subscription, type, offered QoS), while recording
        self.streams: dict[str, tuple] = {}
        # One group: services, discovery and flushes never overlap; takes and writes go
        # under take_lock (the drain thread's and those of start and stop).
        self.group = group = MutuallyExclusiveCallbackGroup()
        self.stream_node = Node(f"{self.get_name()}_streams", namespace=self.get_namespace(),
                                context=self.context, use_global_arguments=False,
                                start_parameter_services=False, enable_rosout=False)
        self.take_lock = threading.Lock()
        self.stopping = threading.Event()
        self.subscribed = threading.Event()  # set while there are streams to drain
        self.drainer = threading.Thread(target=self.drain_streams, name="drain", daemon=True)
        self.create_service(StartRecording, "~/start", self.start_callback,
                            qos_profile=SERVICE_QOS, callback_group=group)
        self.create_service(StopRecording, "~/stop", self.stop_callback,
                            qos_profile=SERVICE_QOS, callback_group=group)
        self.discovery = self.create_timer(self.parameters["discovery_period"], self.discover,
                                           group)
        self.flusher = self.create_timer(self.parameters["flush_period"], self.flush, group)
        if self.parameters["autostart"]:
            self.start(Path(self.default_path()), self.parameters["topics"])
        self.drainer.start()
        self.get_logger().info(f"ready: services {self.get_fully_qualified_name()}/start, "
                               "/stop")

    def default_path(self) -> str:
        stamp = datetime.now(UTC).strftime("bag_%Y%m%dT%H%M%S_%f")
        return str(Path(self.parameters["output_dir"]) / stamp)

    # -------------------------------------------------------------- services
    def start_callback(self, request, response):
        path = Path(request.bag_path or self.default_path())
        try:
            unheard = self.start(path, list(request.topics) or self.parameters["topics"],
                                 list(request.publishers))
        except Exception as error:  # a folder it cannot create, a type rosbags cannot store
            response.success = False
            response.message = (f"cannot create the bag folder {path}: {error.strerror}"
                                if isinstance(error, OSError) else str(error))
            self.get_logger().warning(f"start refused: {response.message}")
            return response
        response.success, response.bag_path = True, str(path.resolve())
        response.message = f"recording {len(self.recording.topics)} topics" + (
            f"; no stream of {', '.join(unheard)} heard yet" if unheard else "")
        return response

    def stop_callback(self, request, response):
        if self.recording is None:
            response.success, response.message = False, "not recording"
            return response
        recording = self.stop()
        response.success, response.bag_path = recording.complete, str(recording.path.resolve())
        response.message_count = sum(recording.counts.values())
        counts = ", ".join(f"{topic}: {n}" for topic, n in recording.counts.items())
        problem = recording.problem()
        response.message = f"{problem}; written {counts}" if problem else counts
        return response

    # ------------------------------------------------------------- recording
    def start(self, path: Path, topics: list[str], publishers: list[str] = ()) -> list[str]:
        """Open a bag for the topics; the named publisher nodes whose streams did not
        arrive within match_timeout."""
        if self.recording is not None:
            raise RuntimeError(f"already recording into {self.recording.path}")
        if path.exists():
            raise RuntimeError(f"bag path {path} already exists")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.recording = Recording(path, [t if t.startswith("/") else f"/{t}" for t in topics])
        try:
            self.discover()
        except Exception:  # a type rosbags cannot store: no recording, no subscriptions
            self.recording.close()
            self.recording = None
            self.unsubscribe()
            raise
        # Every publisher in the graph, also one that came after a subscription was made
        # (a restarted simulator), is matched before the start is answered: what it
        # publishes next is recorded.
        deadline = time.monotonic() + self.parameters["match_timeout"]
        while unmatched := self.unmatched_topics():
            if time.monotonic() >= deadline:
                self.get_logger().warning(
                    f"recording starts with publishers of {', '.join(unmatched)} not yet "
                    f"matched after match_timeout ({self.parameters['match_timeout']} s): "
                    "their first messages may be missing")
                break
            time.sleep(0.01)
        unheard = self.wait_for_streams(publishers, deadline)
        if unheard:
            self.get_logger().warning(
                f"recording starts before a stream of {', '.join(unheard)} arrived within "
                f"match_timeout ({self.parameters['match_timeout']} s): their first "
                "messages may be missing")
        self.get_logger().info(f"recording {', '.join(self.recording.topics)} into {path}")
        return unheard

    def wait_for_streams(self, publishers: list[str], deadline: float) -> list[str]:
        """Until each node's own recorded streams (topics it alone publishes) have
        delivered a message published after the start; the nodes whose did not.

        Discovery is not symmetric: a reader that has matched a writer is not yet known
        to the writer, which sends it nothing until it is (a simulator restarted just
        before the start lost its first throws here). A message that arrived proves both
        sides; a simulator publishes a resting joint state as soon as its joint_states
        writer matches a new reader, and its joint_states are discovered after its ball
        and landing (and subscribed after them: `discover`), so they prove those too.
        """
        waiting = {name.strip("/") for name in publishers}
        while waiting and time.monotonic() < deadline:
            self.discover()
            for name in sorted(waiting):
                streams = self.streams_of(name)
                for topic in streams:
                    self.drain(topic, self.streams[topic][0])
                if streams and any(topic in self.recording.heard for topic in streams):
                    waiting.discard(name)
            if waiting:
                time.sleep(0.01)
        return sorted(waiting)

    def streams_of(self, name: str) -> list[str]:
        """The recorded, subscribed topics whose publishers in the graph are all node name."""
        topics = []
        for topic in self.recording.topics:
            if topic not in self.streams:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers and all(
                    f"{info.node_namespace.rstrip('/')}/{info.node_name}".strip("/") == name
                    for info in publishers):
                topics.append(topic)
        return topics

    def unmatched_topics(self) -> list[str]:
        """Recorded topics with more publishers in the graph than their subscription has."""
        return [topic for topic in self.recording.topics if topic in self.streams and (
            self.streams[topic][0].get_publisher_count() < self.count_publishers(topic))]

    def stop(self, settle: bool = True) -> Recording:
        """Close the bag with what has arrived; the recording.

        Both wait until the topics have been quiet for settle_time since the stop began
        (samples that DDS repairs, or that were on their way, come late: a bag quiet
        for longer before a stop lost the messages published just before it): a stop
        request at most max_settle_time, then with a warning; a node shutting down at
        most shutdown_grace, since a live campaign is never quiet.
        """
        recording = self.recording
        limit = "max_settle_time" if settle else "shutdown_grace"
        began = time.monotonic()
        deadline = began + self.parameters[limit]
        while True:
            for topic, (subscription, _, _) in list(self.streams.items()):
                self.drain(topic, subscription)
            quiet_since = max(recording.last_message, began)
            if time.monotonic() - quiet_since >= self.parameters["settle_time"]:
                break
            if time.monotonic() >= deadline:
                if settle:
                    self.get_logger().warning(
                        f"closing {recording.path} after max_settle_time "
                        f"({self.parameters['max_settle_time']} s) with messages still "
                        "arriving: what comes later is not in the bag")
                break
            time.sleep(0.01)
        self.recording = None
        count = recording.close()
        self.unsubscribe()
        closed = (f"closed {recording.path}: {count} messages "
                  f"({', '.join(f'{t} {n}' for t, n in recording.counts.items())})")
        if recording.complete:
            self.get_logger().info(closed)
        else:
            self.get_logger().error(f"{closed}; {recording.problem()}")
        return recording

    def unsubscribe(self) -> None:
        """Drop the streams' subscriptions: an idle recorder is sent nothing."""
        with self.take_lock:
            for subscription, _, _ in self.streams.values():
                self.stream_node.destroy_subscription(subscription)
            self.streams.clear()
            self.subscribed.clear()

    def flush(self) -> None:
        if self.recording is not None:
            self.recording.flush()

    def discover(self) -> list[str]:
        """Subscribe to the recording's topics that now have publishers; the new
        subscriptions (none while not recording)."""
        recording = self.recording
        if recording is None:
            return []
        wanted = list(recording.topics)
        types = dict(self.get_topic_names_and_types())
        # State streams last: a writer discovers a participant's readers in the order they
        # were made, so one that sends joint_states here knows the others (wait_for_streams).
        wanted.sort(key=lambda topic: types.get(topic, [""])[0] == STATE_TYPE)
        fresh = []
        for topic in wanted:
            if topic not in self.streams and topic in types:
                publishers = self.get_publishers_info_by_topic(topic)
                if not publishers:
                    continue
                msgtype = types[topic][0]
                offered = [offered_qos(info.qos_profile) for info in publishers]
                if topic not in recording.connections:  # before the drain thread sees it
                    recording.add(topic, msgtype, offered)
                subscription = self.stream_node.create_subscription(  # taken by drain
                    message_class(msgtype), topic, lambda *_: None,
                    subscription_qos([info.qos_profile for info in publishers]), raw=True)
                self.streams[topic] = (subscription, msgtype, offered)
                self.subscribed.set()
                fresh.append(topic)
        return fresh

    def drain_streams(self) -> None:
        """The drain thread: every drain_period, what each stream has delivered; while
        there are none, it sleeps (200 wake-ups a second took an idle recorder's CPU
        from 1.6% of a core to 4.8%)."""
        while not self.stopping.wait(self.parameters["drain_period"]):
            self.subscribed.wait()
            for topic, (subscription, _, _) in list(self.streams.items()):
                self.drain(topic, subscription)

    def drain(self, topic: str, subscription, limit: int = DRAIN_LIMIT) -> int:
        """Write what DDS has delivered on a stream, in one batch; how many.

        At most `limit` messages, so that a stream faster than the recorder cannot
        keep the other topics waiting.
        """
        with self.take_lock:
            if self.streams.get(topic, (None,))[0] is not subscription:
                return 0  # unsubscribed by a stop since the caller looked it up
            now, take = self.receive_clock(), subscription.handle.take_message
            msg_type, messages = subscription.msg_type, []
            for _ in range(limit):
                taken = take(msg_type, True)
                if not taken:
                    break
                messages.append((now(), taken[0], taken[1]["source_timestamp"]))
            recording = self.recording
            if (messages and recording is not None and topic in recording.connections
                    and recording.write(topic, messages)):  # a bag it cannot write (disk full)
                self.get_logger().error(f"{topic}: cannot record: {recording.failure}",
                                        throttle_duration_sec=1.0)
            return len(messages)

    def receive_clock(self) -> Callable[[], int]:
        """The node's time in ns: the system clock's, read directly (0.1 us against
        Clock.now's 5 us), unless use_sim_time has made it simulated time."""
        clock = self.get_clock()
        return (lambda: clock.now().nanoseconds) if clock.ros_time_is_active else time.time_ns

    def destroy_node(self) -> None:
        self.stopping.set()
        self.subscribed.set()  # wakes an idle drain thread, which then sees stopping
        if self.drainer.is_alive():
            self.drainer.join()
        if self.recording is not None:
            self.stop(settle=False)
        self.stream_node.destroy_node()
        super().destroy_node()


def message_class(msgtype: str):
    """The generated class of 'pkg/msg/Type' or 'pkg/srv/Service_Event' (and _Request...)."""
    package, kind, name = msgtype.split("/")
    module = importlib.import_module(f"{package}.{kind}")
    if kind == "srv":
        service, part = name.rsplit("_", 1)
        return getattr(getattr(module, service), part)
    return getattr(module, name)


def subscription_qos(offered: list[QoSProfile]) -> QoSProfile:
    """Keep everything DDS delivers; reliable and transient-local where every publisher is."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=100_000,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def offered_qos(profile: QoSProfile) -> Qos:
    """A publisher's QoS in the form metadata.yaml stores it."""
    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               _time(profile.deadline), _time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), _time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def _time(value) -> QosTime:
    return QosTime(value.nanoseconds // 1_000_000_000, value.nanoseconds % 1_000_000_000)


def main(args: list[str] | None = None) -> int:
    # A shorter lease than the other nodes' (config/fastdds_recorder.xml).
    return run(RecorderNode, "recorder_node", args, threads=2, profile="fastdds_recorder.xml")


if __name__ == "__main__":
    sys.exit(main())
