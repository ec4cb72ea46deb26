"""simulator_node: the `execute_throw` and `execute_trials` actions over the nonlinear plant.

A goal's trajectory runs to its last point (the follow-through brakes the arm to rest)
while the ball, let go at release_time plus the goal's release delay, flies: joint
states, ball positions and the landing go out in one time-ordered stream. An
`execute_trials` goal throws several perturbed trials of one throw like that, one after
the other (a Monte-Carlo campaign's: one goal per trial cost more than the throws).

Simulated time starts at 0 and advances with every throw (as fast as possible, or
at `real_time_factor` times wall-clock pace) and with wall-clock time while idle,
so every stamp the node publishes, and /clock when `publish_clock` is set,
increases.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from array import array
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import Point, PointStamped, Vector3
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from throw_cell.messages import (
    STAMP_FIELDS,
    compact_program,
    goal_program,
    perturbation_values,
    servo_override,
    set_stamp,
    stamp,
    stamp_fields,
)
from throw_cell.node_support import (
    CellNode,
    CellParameters,
    LockedActionServer,
    publish_stream,
    run,
)
from throw_cell.params import ParameterSpec
from throw_cell.serialized import MessageBatch
from throw_cell.trial_dispatch import trial_runs
from throw_interfaces.action import ExecuteThrow, ExecuteTrials
from throw_interfaces.msg import Landing
from throw_planner.motion.ballistics import MAX_LANDING_HEIGHT
from throw_planner.motion.trajectory import start_joint_angles
from throw_sim.kernel import compile_ahead
from throw_sim.plant import commanded_torque, flight_path, simulate_throws

# Keep-all, so that a writer holds back its next sample rather than drop one a reader
# has not acknowledged: Fast DDS's default resource limit holds 5000 of them, and a
# publish waits (max_blocking_time, config/fastdds.xml) for room. A recorder that falls
# behind slows the simulator down instead of losing samples, and a killed reader leaves
# at most 5000 behind when it is dropped a lease later (a keep-last history of 100 000
# held some 30 000: Fast DDS removed them one by one on its event thread, holding the
# writer, for seconds; the simulator stopped and, announcing nothing, left the graph).
# Landings too: the nodes publish asynchronously (node_support.run), and a keep-last
# history replaces samples that Fast DDS's sending thread has not sent yet (a batch
# campaign publishes a chunk of landings at once).
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
"""/clock: a tick a sample, a throw's burst kept until sent; never blocking the arm for
a use_sim_time node that stopped reading."""
JOINT, BALL, LANDED = range(3)  # the kinds of a throw's published events, in tie order
MAX_FLIGHT_POINTS = 10_000  # ball positions of one flight, however long a wild throw flies
CANCEL_CHECK_EVENTS = 20  # a throw's published events between looks for a cancel request
FEEDBACK_PERIOD = 0.5  # [s] of wall-clock time: a paced throw's feedback says it is alive
NODE_PARAMETERS = (
    ParameterSpec("frame_id", "base_link", "frame of joint states, ball and markers"),
    ParameterSpec("joint_state_stride", 1,
                  "publish joint_states every this many samples during a throw", 1, 1000),
    ParameterSpec("idle_rate", 2.0, "joint_states rate while idle [Hz]", 0.1, 100.0),
    ParameterSpec("ball_rate", 50.0, "ball positions per simulated second of flight [Hz]",
                  1.0, 10000.0),
    ParameterSpec("marker_stride", 10, "publish sim_markers every this many samples", 1, 1000),
    ParameterSpec("publish_clock", False, "publish simulated time on /clock"),
    ParameterSpec("result_timeout", 3, "how long a finished throw's result is kept for "
                  "clients [s]", 1, 3600),
    ParameterSpec("status_timeout", 0.5,
                  "how long a finished throw stays listed in the action's status messages "
                  "[s], at most result_timeout: every client converts every status message, "
                  "three a throw", 0.05, 3600.0),
    ParameterSpec("match_timeout", 1.0,
                  "before a throw, how long to wait for this node's writers to match "
                  "readers new in the graph (a recorder just started) [s]", 0.0, 60.0),
    ParameterSpec("real_time_factor", 0.0,
                  "0: as fast as possible; 1: wall-clock pace (for RViz)", 0.0, 100.0),
)


class SimulatorNode(CellNode):
    """Throws the trials of its goals (one of execute_throw, several of execute_trials)
    and publishes what a real cell would."""

    def __init__(self) -> None:
        super().__init__("simulator_node")
        self.parameters = CellParameters(self, NODE_PARAMETERS)
        # Load the compiled plant now: the first goal must not wait for it (on a busy
        # machine that took seconds, and the Monte-Carlo node took the silence for death).
        compile_ahead()
        self.sim_time = 0.0
        self.busy = False
        self.lock = threading.Lock()  # sim_time and busy, shared with the idle timer
        self.throw_lock = threading.Lock()
        self.last_feedback = 0.0  # wall clock of the running throw's last feedback
        # Deep enough for a whole throw and flight, so that no reader misses a sample.
        # joint_states last: a reader's match of it implies that of the others (below).
        self.ball_publisher = self.create_publisher(PointStamped, "ball", STREAM_QOS)
        self.landing_publisher = self.create_publisher(Landing, "landing", STREAM_QOS)
        self.joint_publisher = self.create_publisher(
            JointState, "joint_states", STREAM_QOS, event_callbacks=PublisherEventCallbacks(
                matched=self.joint_reader_matched, use_default_callbacks=False))
        self.joint_state = JointState()  # refilled per idle sample
        self.batches_for = None  # (frame_id, joint names) of the serialized batches
        self.marker_publisher = self.create_publisher(MarkerArray, "sim_markers", 10)
        self.clock_publisher = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS)
        self.action_server = self.throw_server(ExecuteThrow, "~/execute_throw", self.execute)
        self.trials_server = self.throw_server(ExecuteTrials, "~/execute_trials",
                                               self.execute_trials)
        self.streams = (self.joint_publisher, self.ball_publisher, self.landing_publisher)
        self.readers_waited_for = {publisher.topic_name: 0 for publisher in self.streams}
        self.wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.idle_timer = self.create_timer(1.0 / self.parameters["idle_rate"], self.idle,
                                            ReentrantCallbackGroup(), clock=self.wall_clock)
        self.get_logger().info(f"ready: actions {self.action_server_name()}, "
                               f"{self.get_fully_qualified_name()}/execute_trials, topics "
                               "joint_states, ball, landing, sim_markers")

    def throw_server(self, action_type, name: str, execute) -> LockedActionServer:
        """An action server of throws: every goal accepted, each in a group of its own."""
        return LockedActionServer(
            self, action_type, name, execute, goal_callback=lambda _: GoalResponse.ACCEPT,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
            callback_group=MutuallyExclusiveCallbackGroup(),
            # Finished goals stay in every status message for status_timeout: rclpy's
            # default 900 s made a campaign's status messages O(N) long; 10 s at 60 throws
            # a second, 600 goals: the Monte-Carlo node spent half its CPU converting them.
            result_timeout=float(self.parameters["result_timeout"]),
            status_timeout=self.parameters["status_timeout"])

    def action_server_name(self) -> str:
        return f"{self.get_fully_qualified_name()}/execute_throw"

    # ------------------------------------------------------------------- idle
    def idle(self) -> None:
        """Resting arm at the start pose; simulated time follows the wall clock."""
        with self.lock:
            if self.busy:
                return
            self.sim_time += 1.0 / self.parameters["idle_rate"]
            config = self.parameters.config
            try:
                theta = start_joint_angles(config.arm, config.task)
            except ValueError:
                return
            torque = config.arm.inverse_dynamics(theta[:, None], np.zeros((3, 1)),
                                                 np.zeros((3, 1)))[:, 0]
            self.publish_joints(self.sim_time, theta, np.zeros(3), torque)

    def joint_reader_matched(self, info: QoSPublisherMatchedInfo) -> None:
        """A resting joint state as soon as a new reader matches joint_states: a
        recorder's start waits for one, to know that this node sends to its readers."""
        if info.current_count_change > 0:
            self.idle()

    # ------------------------------------------------------------------ throw
    def execute(self, goal_handle) -> ExecuteThrow.Result:
        # rclpy runs each accepted goal as an executor task, outside callback groups:
        # goals of both actions queue here so that throws never overlap in simulated time.
        with self.throw_lock:
            return self.throw(goal_handle)

    def execute_trials(self, goal_handle) -> ExecuteTrials.Result:
        with self.throw_lock:
            return self.throw_trials(goal_handle)

    def throw(self, goal_handle) -> ExecuteThrow.Result:
        goal = goal_handle.request
        landing = Landing(trial_id=goal.trial_id, landing_height=goal.landing_height,
                          model=goal.model)
        landing.initial_offset = list(goal.initial_offset)
        landing.coulomb_friction = goal.coulomb_friction
        try:
            arm = servo_override(self.parameters.config.arm, goal.controller_kp,
                                 goal.controller_kd)
            program = goal_program(goal).in_planar_angles(arm)
            trial = self.simulate(arm, program, landing)
        except ValueError as error:
            landing.success, landing.message = False, f"bad goal: {error}"
            self.get_logger().warning(f"trial {goal.trial_id}: {landing.message}")
            goal_handle.abort()
            return ExecuteThrow.Result(landing=landing)

        def feedback(sim_time: float, phase: str) -> None:
            self.send_feedback(goal_handle, ExecuteThrow.Feedback(sim_time=sim_time,
                                                                  phase=phase))

        if self.publish_trial(goal_handle, *trial, landing, feedback):
            goal_handle.canceled()
            landing.success, landing.message = False, "canceled"
            return ExecuteThrow.Result(landing=landing)
        if landing.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return ExecuteThrow.Result(landing=landing)

    def throw_trials(self, goal_handle) -> ExecuteTrials.Result:
        """The goal's trials one after the other, each as `throw` would; every trial is
        simulated before the first is published, so a bad goal publishes nothing."""
        goal = goal_handle.request
        landings = trial_landings(goal)
        try:
            if len(goal.initial_offsets) != 3 * len(landings) or len(
                    goal.coulomb_frictions) != len(landings) or (
                    goal.models and len(goal.models) != len(landings)):
                raise ValueError(f"{len(landings)} trial_ids need {3 * len(landings)} "
                                 f"initial_offsets, {len(landings)} coulomb_frictions and "
                                 f"{len(landings)} models or none; got "
                                 f"{len(goal.initial_offsets)}, {len(goal.coulomb_frictions)}"
                                 f" and {len(goal.models)}")
            if not landings:
                raise ValueError("no trial_ids")
            arm = servo_override(self.parameters.config.arm, goal.controller_kp,
                                 goal.controller_kd)
            program = compact_program(goal).in_planar_angles(arm)
            trials = [self.simulate(arm, program, landing) for landing in landings]
        except ValueError as error:
            for landing in landings:
                landing.success, landing.message = False, f"bad goal: {error}"
            self.get_logger().warning(f"trials {trial_runs(goal.trial_ids)}: bad goal: "
                                      f"{error}")
            goal_handle.abort()
            return ExecuteTrials.Result(landings=landings)
        done, started = 0, time.monotonic()

        def feedback(sim_time: float, phase: str) -> None:  # at once, then at most every
            # FEEDBACK_PERIOD (a campaign's client hears each; a goal's result says more)
            if self.last_feedback < started or (
                    time.monotonic() - self.last_feedback >= FEEDBACK_PERIOD):
                self.send_feedback(goal_handle, ExecuteTrials.Feedback(trials_done=done,
                                                                       sim_time=sim_time))

        for landing, trial in zip(landings, trials, strict=True):
            if self.publish_trial(goal_handle, *trial, landing, feedback):
                for rest in landings[done:]:
                    rest.success, rest.message = False, "canceled"
                goal_handle.canceled()
                return ExecuteTrials.Result(landings=landings)
            done += 1
        goal_handle.succeed()
        return ExecuteTrials.Result(landings=landings)

    def simulate(self, arm, program, landing: Landing) -> tuple:
        """One trial of the program, perturbed as `landing` says (initial_offset,
        coulomb_friction, model, landing_height) on the arm of plant.* (the model's arm,
        with its servo), its outcome filled into `landing`: (the commanded program, which
        joint_states' efforts carry as an effort interface reports them, outcome, release
        time); ValueError says what is wrong."""
        offset = np.asarray(landing.initial_offset, dtype=float)
        if not np.all(np.isfinite(offset)):
            raise ValueError("initial_offset must be finite")
        friction = landing.coulomb_friction
        if not math.isfinite(friction) or friction < 0:
            raise ValueError(f"coulomb_friction must be finite and non-negative, got "
                             f"{friction}")
        if not 0.0 <= landing.landing_height <= MAX_LANDING_HEIGHT:  # NaN included
            raise ValueError(f"landing_height must be in [0, {MAX_LANDING_HEIGHT:g}] m, got "
                             f"{landing.landing_height}")
        true_arm, delay = self.perturbed(arm, perturbation_values(landing.model),
                                         landing.trial_id)
        limits = self.parameters.config.drive_limits
        outcome = simulate_throws(true_arm, program, offset[None],
                                  self.parameters.config.plant.coulomb(friction),
                                  self.parameters.config.substeps, record=True,
                                  landing_height=landing.landing_height, release_delay=delay,
                                  torque_limits=limits)
        failed = bool(outcome.failed[0])
        landing.release_position = Point(x=float(outcome.release_position[0, 0]),
                                         y=float(outcome.release_position[0, 1]))
        landing.release_velocity = Vector3(x=float(outcome.release_velocity[0, 0]),
                                           y=float(outcome.release_velocity[0, 1]))
        landing.flight_time = 0.0 if failed else float(outcome.flight_time[0])
        if failed:
            landing.success = False
            landing.landing_x = float("nan")
            landing.message = ("the simulation diverged" if not np.all(np.isfinite(
                outcome.release_velocity)) else "the ball was released below the ground")
            self.get_logger().warning(f"trial {landing.trial_id} failed: {landing.message}")
        else:
            landing.success, landing.landing_x = True, float(outcome.landing_x[0])
        landing.planned_release_time = program.release_time
        commanded = replace(program, torque=commanded_torque(arm, program,
                                                             outcome.joint_trajectory, limits))
        return commanded, outcome, program.release_time + delay

    def publish_trial(self, goal_handle, program, outcome, release_time: float,
                      landing: Landing, feedback: Callable[[float, str], None]) -> bool:
        """Publish a simulated trial (`simulate`'s program, outcome and release time)
        after the last stamp (`play`); True if canceled."""
        self.wait_for_new_readers()
        with self.lock:
            self.busy = True
            start_time = self.sim_time + program.time_step  # after the last stamp
        try:  # while busy, only this thread advances sim_time (as it publishes)
            return self.play(goal_handle, program, outcome, start_time, release_time,
                             landing, feedback)
        finally:
            with self.lock:
                self.busy = False

    def wait_for_new_readers(self) -> None:
        """Until the streams' readers new in the graph have matched this node's writers,
        both ways.

        Discovery is not symmetric, and a volatile writer drops what it publishes before
        it has matched a reader, a volatile reader what arrives before it has matched the
        writer: a recorder started just now (its start waits for its readers' side
        only), or a recorder that has not seen this restarted node yet, would miss the
        first throws. So, when a topic has more readers than at the last throw: until each
        writer has matched as many readers as the graph shows, then a resting joint state
        that every reader acknowledges (a reader acknowledges only a writer it has
        matched; joint_states is discovered after ball and landing, in creation order).
        At most match_timeout (an incompatible reader never matches). A recorder's readers
        come and go with its recordings; a stop and a start with no throw between leave
        the count as it was, and there the recorder's start has waited for this node's
        streams (`joint_reader_matched`) if it was named. A query of the readers' endpoint
        ids would see that too, at ten times the cost a topic a throw.
        """
        deadline = time.monotonic() + self.parameters["match_timeout"]
        grown = False
        for publisher in self.streams:
            topic = publisher.topic_name
            readers = self.count_subscribers(topic)
            known, self.readers_waited_for[topic] = self.readers_waited_for[topic], readers
            if readers <= known:  # also fewer: then the next recording's readers are new
                continue
            grown = True
            while publisher.get_subscription_count() < readers:
                if time.monotonic() >= deadline:
                    self.get_logger().warning(
                        f"{topic}: {publisher.get_subscription_count()} of {readers} readers "
                        f"matched after match_timeout ({self.parameters['match_timeout']} s)")
                    break
                time.sleep(0.002)
        if grown:
            self.idle()
            left = Duration(seconds=max(0.0, deadline - time.monotonic()))
            if not self.joint_publisher.wait_for_all_acked(left):
                self.get_logger().warning(
                    f"{self.joint_publisher.topic_name}: not every reader acknowledged the "
                    f"resting state within match_timeout ({self.parameters['match_timeout']} "
                    "s): its first samples may be missing there")

    def perturbed(self, arm, values: dict[str, float], trial_id: int):
        """The simulated arm (plant.*'s) with a goal's model errors and its release delay;
        ValueError says which is wrong."""
        if not all(math.isfinite(v) for v in values.values()):
            raise ValueError("model perturbation fields must be finite")
        try:
            return self.parameters.config.plant.trial_arm(arm, values, trial_id)
        except ValueError as error:
            raise ValueError(f"model perturbation makes an impossible arm: {error}") from None

    def play(self, goal_handle, program, outcome, start_time: float, release_time: float,
             landing: Landing, feedback: Callable[[float, str], None]) -> bool:
        """Publish the throw as it happens, one time-ordered stream: the arm's samples
        through the follow-through, the ball's flight from the release at ball_rate and
        the landing when the ball arrives; True if the goal was canceled."""
        stride = self.parameters["joint_state_stride"]
        marker_stride = self.parameters["marker_stride"]
        samples = len(program.torque)
        joints = np.array([i for i in range(samples) if i % stride == 0 or i == samples - 1])
        path, flight = np.empty((0, 2)), np.empty(0)
        if landing.success:
            count = min(max(2, int(landing.flight_time * self.parameters["ball_rate"]) + 1),
                        MAX_FLIGHT_POINTS)
            flight = np.linspace(0.0, landing.flight_time, count)
            path = flight_path(outcome.release_position[0], outcome.release_velocity[0],
                               self.parameters.config.arm.gravity, flight)
        # (time, kind, row): at equal times a joint state, then the ball, then the landing
        joint_times = joints * program.time_step
        ball_times = release_time + flight
        events = [(t, JOINT, row) for row, t in enumerate(joint_times.tolist())]
        events += [(t, BALL, row) for row, t in enumerate(ball_times.tolist())]
        landing_at = release_time + landing.flight_time if landing.success else float(
            joint_times[-1])
        events.append((landing_at, LANDED, 0))
        events.sort()
        history = outcome.joint_trajectory
        joint_messages, ball_messages = self.serialized_streams(
            start_time + joint_times, history[joints], program.torque[joints],
            start_time + ball_times, path)
        theta, trace, phase = history[0, 0, :, 0], None, "throwing"
        logger = self.get_logger()
        wall_start = time.monotonic()
        feedback(0.0, phase)
        for n, (t, kind, row) in enumerate(events):
            if n % CANCEL_CHECK_EVENTS == 0 and goal_handle.is_cancel_requested:
                return True
            self.pace(feedback, wall_start, t, phase)
            if kind == JOINT:
                publish_stream(self.joint_publisher, joint_messages[row], logger)
                index = joints[row]
                theta = history[index, 0, :, 0]
                show = index % marker_stride == 0 or index == samples - 1
            elif kind == BALL:
                if row == 0:
                    phase = "flight"
                    feedback(t, phase)
                publish_stream(self.ball_publisher, ball_messages[row], logger)
                trace = path[: row + 1]
                show = row % marker_stride == 0 or row == len(flight) - 1
            else:
                landing.header = Header(stamp=stamp(start_time + t),
                                        frame_id=self.parameters["frame_id"])
                publish_stream(self.landing_publisher, landing, logger)
                phase = "landed"
                feedback(t, phase)
                show = False
            self.advance(start_time + t)
            if show:
                self.publish_markers(start_time + t, theta, trace)
        return False

    def serialized_streams(self, joint_times: np.ndarray, joints: np.ndarray,
                           torque: np.ndarray, ball_times: np.ndarray,
                           path: np.ndarray) -> tuple[list[bytes], list[bytes]]:
        """A throw's JointState and ball messages, serialized in two batches."""
        frame_id, names = self.parameters["frame_id"], self.parameters.config.arm.joint_names
        if self.batches_for != (frame_id, names):
            state = JointState(name=list(names), position=[0.0] * 3, velocity=[0.0] * 3,
                               effort=[0.0] * 3)
            state.header.frame_id = frame_id
            ball = PointStamped()
            ball.header.frame_id = frame_id
            self.joint_batch = MessageBatch(state, {**STAMP_FIELDS, "position": ("float64", 3),
                                                    "velocity": ("float64", 3),
                                                    "effort": ("float64", 3)})
            self.ball_batch = MessageBatch(ball, {**STAMP_FIELDS, "point.x": ("float64", 1),
                                                  "point.y": ("float64", 1)})
            self.batches_for = (frame_id, names)
        arm = self.parameters.config.arm  # the robot's own joint values
        joint_messages = self.joint_batch.serialize({
            **stamp_fields(joint_times), "position": arm.joint_positions(joints[:, 0, :, 0].T).T,
            "velocity": arm.joint_rates(joints[:, 1, :, 0].T).T,
            "effort": arm.joint_rates(np.asarray(torque).T).T})
        ball_messages = self.ball_batch.serialize({
            **stamp_fields(ball_times), "point.x": path[:, 0], "point.y": path[:, 1]}
        ) if len(ball_times) else []
        return joint_messages, ball_messages

    def pace(self, feedback: Callable[[float, str], None], wall_start: float,
             sim_elapsed: float, phase: str) -> None:
        """Wait for the wall clock at real_time_factor, with feedback every FEEDBACK_PERIOD."""
        factor = self.parameters["real_time_factor"]
        if factor <= 0:
            return
        wake = wall_start + sim_elapsed / factor
        while (delay := wake - time.monotonic()) > 0:
            time.sleep(min(delay, FEEDBACK_PERIOD))
            if time.monotonic() - self.last_feedback >= FEEDBACK_PERIOD:
                feedback(sim_elapsed, phase)

    def send_feedback(self, goal_handle, message) -> None:
        goal_handle.publish_feedback(message)
        self.last_feedback = time.monotonic()

    # --------------------------------------------------------------- publish
    def publish_joints(self, sim_time: float, theta, theta_dot, torque) -> None:
        # One message refilled per sample: publish serializes it at once, and building a
        # JointState with its Header and Time each time was half of a throw's cost.
        state = self.joint_state
        set_stamp(state.header.stamp, sim_time)
        state.header.frame_id = self.parameters["frame_id"]
        arm = self.parameters.config.arm  # the robot's own joint values
        state.name = arm.joint_names
        state.position = array("d", arm.joint_positions(theta).tobytes())
        state.velocity = array("d", arm.joint_rates(theta_dot).tobytes())
        state.effort = array("d", arm.joint_rates(torque).tobytes())
        publish_stream(self.joint_publisher, state, self.get_logger())
        self.advance(sim_time)

    def advance(self, sim_time: float) -> None:
        """Simulated time is now sim_time: keep it, and publish /clock if configured.

        The ball's first point shares the release instant with the last joint state;
        /clock only ever moves forward.
        """
        moved = sim_time > self.sim_time
        self.sim_time = sim_time
        if moved and self.parameters["publish_clock"]:
            self.clock_publisher.publish(ClockMsg(clock=stamp(sim_time)))

    def publish_markers(self, sim_time: float, theta, trace) -> None:
        if self.marker_publisher.get_subscription_count() == 0:
            return  # building markers costs more than the throw; only for a viewer
        header = Header(stamp=stamp(sim_time), frame_id=self.parameters["frame_id"])
        arm = self.parameters.config.arm
        alpha = np.cumsum(theta)
        joints = np.vstack([[0.0, 0.0], np.cumsum(
            arm.lengths[:, None] * np.stack([np.cos(alpha), np.sin(alpha)], axis=1), axis=0)])
        links = Marker(header=header, ns="arm", id=0, type=Marker.LINE_STRIP,
                       action=Marker.ADD, color=ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0))
        links.scale.x = 0.04
        links.pose.orientation.w = 1.0
        links.points = [Point(x=float(x), y=float(y)) for x, y in joints]
        markers = [links]
        if trace is not None:
            ball = Marker(header=header, ns="ball", id=1, type=Marker.SPHERE, action=Marker.ADD,
                          color=ColorRGBA(r=0.9, g=0.5, b=0.0, a=1.0))
            ball.pose.position = Point(x=float(trace[-1][0]), y=float(trace[-1][1]))
            ball.pose.orientation.w = 1.0
            ball.scale.x = ball.scale.y = ball.scale.z = 0.06
            path = Marker(header=header, ns="trace", id=2, type=Marker.LINE_STRIP,
                          action=Marker.ADD, color=ColorRGBA(r=0.9, g=0.5, b=0.0, a=0.6))
            path.scale.x = 0.01
            path.pose.orientation.w = 1.0
            path.points = [Point(x=float(x), y=float(y)) for x, y in trace]
            markers += [ball, path]
        self.marker_publisher.publish(MarkerArray(markers=markers))


def trial_landings(goal) -> list[Landing]:
    """An ExecuteTrials goal's trials as Landings that carry their perturbations (where the
    goal has them: one that lacks some is refused)."""
    offsets = np.asarray(goal.initial_offsets, dtype=float)
    landings = []
    for n, trial_id in enumerate(goal.trial_ids):
        landing = Landing(trial_id=int(trial_id), landing_height=goal.landing_height)
        if len(offsets) >= 3 * n + 3:
            landing.initial_offset = offsets[3 * n:3 * n + 3]
        if len(goal.coulomb_frictions) > n:
            landing.coulomb_friction = float(goal.coulomb_frictions[n])
        if len(goal.models) > n:
            landing.model = goal.models[n]
        landings.append(landing)
    return landings


def main(args: list[str] | None = None) -> int:
    return run(SimulatorNode, "simulator_node", args, threads=3)


if __name__ == "__main__":
    sys.exit(main())
