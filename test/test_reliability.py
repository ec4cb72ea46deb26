"""Faults and load over real DDS: killed simulators and recorders, cancels, floods.

The suite's nodes run as separate processes (ros_harness.Cell) that the tests kill
with real signals and start again; every wait has a deadline.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import yaml
from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import ParameterType, ParameterValue
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import (
    DEADLINE,
    SIMULATORS,
    STARTUP_DEADLINE,
    Cell,
    bag_records,
    boolean,
    campaign_goal,
    double_array,
    paper_config,
    plan_torques,
    set_parameter,
    string_array,
    suite_params,
    wait_until,
)

from throw_cell.bag import recorded_messages, recover
from throw_cell.messages import joint_trajectory, seconds
from throw_cell.node_support import SERVICE_QOS, LockedActionClient
from throw_interfaces.action import ExecuteThrow, RunMonteCarlo
from throw_interfaces.msg import Landing
from throw_interfaces.srv import PlanThrow, StartRecording, StopRecording
from throw_planner.search.planner import plan_throw
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram

pytestmark = pytest.mark.dds

SIMULATOR_TIMEOUT = 3.0  # the shipped monte_carlo_node.simulator_timeout [s]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("reliability")


@pytest.fixture(scope="module")
def params_file(workdir) -> Path:
    path = suite_params(workdir)
    assert yaml.safe_load(path.read_text())["monte_carlo_node"]["ros__parameters"][
        "simulator_timeout"] == SIMULATOR_TIMEOUT
    return path


@pytest.fixture(scope="module")
def clients(harness):
    node = harness.node
    return {"planner_node": node.create_client(PlanThrow, "plan_throw"),
            "monte_carlo_node": LockedActionClient(node, RunMonteCarlo, "run_monte_carlo"),
            "recorder_node": node.create_client(StartRecording, "/recorder_node/start"),
            **{name: LockedActionClient(node, ExecuteThrow, f"/{name}/execute_throw")
               for name in SIMULATORS}}


def wait_ready(clients, names=None) -> None:
    """Every node's server (clients are keyed by node name) answers, within a start-up's
    deadline (the nodes may have just been started)."""
    for name in names or clients:
        client = clients[name]
        ready = (client.wait_for_server(STARTUP_DEADLINE)
                 if isinstance(client, LockedActionClient)
                 else client.wait_for_service(STARTUP_DEADLINE))
        assert ready, f"{name} did not come up"


@pytest.fixture(scope="module")
def cell(params_file, workdir, clients):
    cell = Cell(params_file, simulators=2, log=workdir / "cell.log")
    try:
        wait_ready(clients)
        yield cell
    finally:
        cell.stop()


@pytest.fixture
def one_simulator(harness, cell):
    """The Monte-Carlo node uses simulator_node only (one landing publisher, in order)."""
    assert set_parameter(harness, "monte_carlo_node", "simulators",
                         string_array(["simulator_node"])).successful
    yield
    assert set_parameter(harness, "monte_carlo_node", "simulators",
                         string_array(SIMULATORS)).successful


def restart(cell, clients, name: str) -> None:
    """Start a dead node again once its old endpoints have left the graph."""
    client = clients[name]
    if isinstance(client, LockedActionClient):
        wait_until(lambda: not client.server_is_ready(), what=f"{name} gone from the graph")
    else:
        wait_until(lambda: not client.service_is_ready(), what=f"{name} gone from the graph")
    cell.restart(name)
    if not isinstance(client, LockedActionClient):
        wait_ready(clients, [name])
    elif not client.wait_for_server(DEADLINE):  # one deadline, then why it is not seen
        cell.report_unseen(name, f"/{name}/execute_throw",
                           sorted(client._node.get_node_names()))
        raise AssertionError(f"{name} did not come up")


class Campaign:
    """A run_monte_carlo goal in flight, with its latest feedback."""

    def __init__(self, harness, clients, goal: RunMonteCarlo.Goal) -> None:
        self.harness, self.trials_done = harness, 0
        client = clients["monte_carlo_node"]
        assert client.wait_for_server(DEADLINE)
        self.handle = harness.result(client.send_goal_async(goal, self.feedback))
        assert self.handle.accepted
        self.result_future = self.handle.get_result_async()

    def feedback(self, message) -> None:
        self.trials_done = message.feedback.trials_done

    def wait_for_trials(self, count: int) -> None:
        wait_until(lambda: self.trials_done >= count, timeout=60, what=f"{count} trials")

    def result(self, timeout: float = 120.0):
        response = self.harness.result(self.result_future, timeout)
        return response.status, response.result


def expected_landings(goal: RunMonteCarlo.Goal) -> np.ndarray:
    """The campaign's landings from the core alone (same plan, same draws)."""
    config = paper_config()
    plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty,
                      release_x=goal.release_x[0])
    perturbations = draw_perturbations(goal.trials, goal.initial_angle_std,
                                       tuple(goal.coulomb_friction), goal.seed)
    program = TorqueProgram.of_plan(plan)
    return run_monte_carlo(config.arm, program, perturbations, config.substeps).outcome.landing_x


def check_output_folder(result) -> dict:
    """trials.csv and summary.json agree with the statistics of the result."""
    folder = Path(result.output_dir)
    summary = json.loads((folder / "summary.json").read_text())
    rows = (folder / "trials.csv").read_text().splitlines()
    statistics = result.statistics
    assert summary["trials_done"] == statistics.trials_done == len(rows) - 1
    assert summary["complete"] == statistics.complete
    assert summary["message"] == statistics.message
    assert summary["landing_std"] == pytest.approx(statistics.landing_std)
    done = np.flatnonzero(~np.isnan(result.landings))
    assert sorted(int(row.split(",")[0]) for row in rows[1:]) == done.tolist()
    return summary


# ------------------------------------------------------------- killed simulators
# Unrecorded campaigns run at several hundred trials a second: these are long enough
# (seconds) that the kill or the plan comes while they run.
def test_campaign_completes_on_the_survivor_of_a_killed_simulator(harness, cell, clients):
    goal = campaign_goal("simulator", trials=2000)
    campaign = Campaign(harness, clients, goal)
    campaign.wait_for_trials(40)
    cell.process("simulator_node_2").kill()
    try:
        status, result = campaign.result()
        statistics = result.statistics
        assert status == GoalStatus.STATUS_SUCCEEDED, statistics.message
        assert statistics.complete and statistics.trials_done == 2000
        assert "simulator_node_2 lost" in statistics.message
        assert "went to simulator_node" in statistics.message
        # every trial, including the ones in flight on the killed simulator, is right
        np.testing.assert_allclose(result.landings, expected_landings(goal), rtol=0,
                                   atol=1e-9)
        check_output_folder(result)
    finally:
        restart(cell, clients, "simulator_node_2")


def test_killed_only_simulator_fails_the_rest_then_a_restarted_one_works(
        harness, cell, clients, one_simulator):
    campaign = Campaign(harness, clients, campaign_goal("simulator", trials=2000))
    campaign.wait_for_trials(20)
    killed = time.monotonic()
    cell.process("simulator_node").kill()
    status, result = campaign.result()
    noticed = time.monotonic() - killed
    statistics = result.statistics
    done = statistics.trials_done
    assert status == GoalStatus.STATUS_ABORTED
    assert not statistics.complete and 20 <= done < 2000
    assert statistics.message.startswith(f"no simulator left; {done} of 2000 trials done; "
                                         "simulator_node lost (")
    assert "were not done" in statistics.message
    # the bound is the parameter (the DDS lease, 10 s, is longer), plus slack
    assert noticed < SIMULATOR_TIMEOUT + 5.0
    assert check_output_folder(result)["complete"] is False
    assert np.isfinite(statistics.landing_std)  # partial statistics of the done trials

    restart(cell, clients, "simulator_node")
    goal = campaign_goal("simulator", trials=20)
    status, result = Campaign(harness, clients, goal).result()
    assert status == GoalStatus.STATUS_SUCCEEDED, result.statistics.message
    assert result.statistics.message == ""
    np.testing.assert_allclose(result.landings, expected_landings(goal), rtol=0, atol=1e-9)


# ------------------------------------------------------------------- cancel
def test_cancel_half_way_keeps_a_consistent_partial_campaign(harness, cell, clients):
    campaign = Campaign(harness, clients, campaign_goal("simulator", record=True, trials=400))
    campaign.wait_for_trials(100)
    harness.result(campaign.handle.cancel_goal_async())
    status, result = campaign.result()
    statistics = result.statistics
    assert status == GoalStatus.STATUS_CANCELED
    assert not statistics.complete and statistics.message == "canceled"
    assert 100 <= statistics.trials_done < 400
    check_output_folder(result)
    landings = bag_landings(Path(result.bag_path))
    # the trials in flight at the cancel finish and are recorded; nothing else is
    assert sorted(m.trial_id for m in landings) == np.flatnonzero(
        ~np.isnan(result.landings)).tolist()

    status, again = Campaign(harness, clients, campaign_goal("simulator")).result()
    assert status == GoalStatus.STATUS_SUCCEEDED and again.statistics.complete


def test_plan_during_a_campaign_is_answered_while_it_runs(harness, cell, clients):
    campaign = Campaign(harness, clients, campaign_goal("simulator", trials=4000))
    campaign.wait_for_trials(20)
    response = harness.call(clients["planner_node"], PlanThrow.Request(landing_x=5.0))
    running = not campaign.result_future.done()
    harness.result(campaign.handle.cancel_goal_async())
    campaign.result()
    assert response.success and running
    assert response.plan.release.position.x == pytest.approx(0.2650, abs=5e-4)


# ------------------------------------------------------------------ recorder
def bag_messages(bag: Path, topic: str) -> list:
    """The messages of one topic in a bag, read back with rosbags."""
    return [message for _, message in bag_records(bag, topic)]


def bag_landings(bag: Path) -> list:
    return bag_messages(bag, "/landing")


PROBE_TRIAL = 10**9  # trial ids of landing_log's probe throws


@pytest.fixture(scope="module")
def probe_goal() -> ExecuteThrow.Goal:
    """A throw of the paper's optimum, planned in-process."""
    config = paper_config()
    plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty,
                      release_x=0.264)
    return ExecuteThrow.Goal(trajectory=joint_trajectory(plan, config.arm),
                             release_time=float(plan.evaluation.motion.release.time[0]))


def campaign_landings(bag: Path) -> list[int]:
    """The trial ids of a bag's landings, without landing_log's probes (one that DDS
    repaired late can arrive after the recording started)."""
    return [m.trial_id for m in bag_landings(bag) if m.trial_id < PROBE_TRIAL]


@pytest.fixture
def landing_log(harness, cell, clients, probe_goal):
    """Every landing the simulators publish, in the order they arrive here, from the
    first. That this reader sees a simulator's writer does not mean that the writer
    sees it yet (a volatile writer drops what it published before): one probe throw
    per simulator, heard here, proves both ends matched."""
    log: list[Landing] = []
    probes: set[int] = set()

    def heard(landing: Landing) -> None:  # a probe's landing may come twice (a resent goal)
        if landing.trial_id >= PROBE_TRIAL:
            probes.add(landing.trial_id)
        else:
            log.append(landing)

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    subscription = harness.node.create_subscription(Landing, "landing", heard, qos)
    wait_until(lambda: subscription.get_publisher_count() >= 2, what="landing publishers")
    for k, name in enumerate(SIMULATORS):
        probe_goal.trial_id = PROBE_TRIAL + k
        harness.run_action(clients[name], probe_goal)
        wait_until(lambda k=k: PROBE_TRIAL + k in probes, what=f"the probe landing of {name}")
    yield log
    harness.destroy(subscription)


def newest_bag(workdir: Path) -> Path:
    bags = sorted((workdir / "mc").glob("*/bag"), key=lambda p: p.stat().st_mtime)
    return bags[-1]


def test_a_recording_started_just_after_a_simulator_restart_holds_its_first_throw(
        harness, cell, clients, workdir, probe_goal):
    """Discovery is not symmetric: the recorder may have matched a restarted simulator's
    writers while the simulator does not know the recorder's readers yet, and sends them
    nothing. A start that names the simulator answers once its stream has arrived."""
    cell.process("simulator_node").kill()
    restart(cell, clients, "simulator_node")
    stop = harness.node.create_client(StopRecording, "/recorder_node/stop",
                                      qos_profile=SERVICE_QOS)
    try:
        started = harness.call(clients["recorder_node"], StartRecording.Request(
            bag_path=str(workdir / "after_restart"), publishers=["simulator_node"]))
        assert started.success and "heard" not in started.message, started.message
        probe_goal.trial_id = PROBE_TRIAL
        harness.run_action(clients["simulator_node"], probe_goal)
        assert harness.call(stop, StopRecording.Request()).success
    finally:
        harness.destroy(stop)
    bag = Path(started.bag_path)
    assert [m.trial_id for m in bag_landings(bag)] == [PROBE_TRIAL]
    moving = [state for state in bag_messages(bag, "/joint_states")
              if any(v != 0.0 for v in state.velocity)]
    assert len(moving) == len(probe_goal.trajectory.points) - 1  # all but the first


def test_back_to_back_recordings_each_hold_their_whole_throw(harness, cell, clients, workdir,
                                                             probe_goal):
    """A recording subscribes at its start and unsubscribes at its stop. A start that
    follows a stop with no throw between finds the simulator counting as many readers as
    at its last throw; the start answers once the simulator's stream has arrived."""
    stop = harness.node.create_client(StopRecording, "/recorder_node/stop",
                                      qos_profile=SERVICE_QOS)
    bags = []
    try:
        for k in range(2):
            started = harness.call(clients["recorder_node"], StartRecording.Request(
                bag_path=str(workdir / f"back_to_back_{k}"), publishers=["simulator_node"]))
            assert started.success and "heard" not in started.message, started.message
            probe_goal.trial_id = PROBE_TRIAL + k
            harness.run_action(clients["simulator_node"], probe_goal)
            assert harness.call(stop, StopRecording.Request()).success
            bags.append(Path(started.bag_path))
    finally:
        harness.destroy(stop)
    for k, bag in enumerate(bags):
        assert [m.trial_id for m in bag_landings(bag)] == [PROBE_TRIAL + k]
        moving = [state for state in bag_messages(bag, "/joint_states")
                  if any(v != 0.0 for v in state.velocity)]
        assert len(moving) == len(probe_goal.trajectory.points) - 1  # all but the first


def test_a_recorded_campaign_through_two_simulators_keeps_every_sample(harness, cell, workdir,
                                                                      clients):
    """Both arms stream about 10000 messages a second; the bag must hold them all, and
    nothing of the previous test's campaign, which has just ended."""
    goal = campaign_goal("simulator", record=True, trials=400)
    status, result = Campaign(harness, clients, goal).result()
    assert status == GoalStatus.STATUS_SUCCEEDED, result.statistics.message
    config = paper_config()
    plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty,
                      release_x=goal.release_x[0])
    samples = len(plan_torques(plan))
    bag = Path(result.bag_path)
    moving = sum(any(v != 0.0 for v in state.velocity)
                 for topic in ("/joint_states", "/simulator_node_2/joint_states")
                 for state in bag_messages(bag, topic))
    recorder = [line for line in (workdir / "cell.log").read_text().splitlines()
                if "[recorder_node]" in line]
    assert moving == 400 * (samples - 1), recorder  # all but each throw's first sample
    assert len(bag_landings(bag)) == 400


# Recorded campaigns run at ~125 trials a second: 600 trials outlast the signal or kill.
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorder_stopped_by_a_signal_keeps_every_landing(harness, cell, clients, workdir,
                                                         one_simulator, landing_log, signum):
    campaign = Campaign(harness, clients, campaign_goal("simulator", record=True, trials=600))
    campaign.wait_for_trials(40)
    published_before = len(landing_log)
    try:
        assert cell.signal("recorder_node", signum) == 0
        status, result = campaign.result()
    finally:
        restart(cell, clients, "recorder_node")
    assert status == GoalStatus.STATUS_SUCCEEDED, result.statistics.message
    in_bag = campaign_landings(Path(result.bag_path))
    published = [m.trial_id for m in landing_log]
    # closed cleanly: exactly the first landings published, none missing, none extra
    assert in_bag == published[:len(in_bag)]
    assert published_before <= len(in_bag) < 600


def test_killed_recorder_leaves_messages_that_recover_into_a_bag(harness, cell, clients,
                                                                workdir, one_simulator,
                                                                landing_log):
    campaign = Campaign(harness, clients, campaign_goal("simulator", record=True, trials=600))
    campaign.wait_for_trials(40)
    bag = newest_bag(workdir)
    mcap = bag / f"{bag.name}.mcap"

    def on_disk(enough: int | None = None) -> int:  # landings a reader finds in the file
        landings = (1 for _, channel, _ in recorded_messages(mcap) if channel.topic == "/landing")
        return sum(itertools.islice(landings, enough))  # (stops at enough: a loaded
        # machine reading the whole growing file each time let the campaign end first)

    wait_until(lambda: on_disk(40) >= 40, what="40 landings flushed to disk")
    assert not campaign.result_future.done(), "the campaign ended before the kill"
    try:
        cell.process("recorder_node").kill()
        cell.process("recorder_node").wait(DEADLINE)
        readable = on_disk()
        status, result = campaign.result()
    finally:
        restart(cell, clients, "recorder_node")
    assert status == GoalStatus.STATUS_SUCCEEDED, result.statistics.message
    assert not (bag / "metadata.yaml").exists()  # what SIGKILL leaves: no summary either

    recovered = recover(bag)
    in_bag = campaign_landings(bag)
    assert recovered.counts["/landing"] == len(bag_landings(bag)) == readable >= 40
    assert in_bag == [m.trial_id for m in landing_log][:len(in_bag)]
    # the state stream too, as far as the recorder had taken it from DDS (a killed
    # process loses what it had not taken yet)
    stamps = [seconds(m.header.stamp) for m in bag_messages(bag, "/joint_states")]
    assert len(stamps) == recovered.counts["/joint_states"] > 0
    assert np.all(np.diff(stamps) > 0)
    assert recovered.damaged_file.exists()


def test_no_node_takes_user_data_over_shared_memory(harness, cell, clients):
    """config/fastdds.xml and fastdds_recorder.xml keep user data on UDP: no node maps a
    Fast DDS shared-memory port (a listener maps its own, a writer the ports of its
    readers), and neither does this test process, which took the nodes' profile."""
    status, result = Campaign(harness, clients, campaign_goal("simulator")).result()
    assert status == GoalStatus.STATUS_SUCCEEDED, result.statistics.message
    pids = {name: node.process.pid for name, node in cell.nodes.items()}
    for name, pid in {**pids, "the test process": os.getpid()}.items():
        maps = Path(f"/proc/{pid}/maps").read_text()
        assert "fastrtps_port" not in maps, f"{name} maps a shared-memory port"


# ---------------------------------------------------------------------- load
def test_fifty_concurrent_plan_clients_get_their_own_plans(harness, cell):
    """50 clients, each with its own target, call plan_throw at once."""
    targets = [4.8 + 0.04 * (k % 10) for k in range(50)]  # ten targets the arm reaches
    config = paper_config()
    expected = {target: plan_throw(config.arm, dataclasses.replace(config.task,
                                                                   landing_x=target),
                                   config.planner, config.uncertainty)
                for target in set(targets)}
    # Each client's reader gets all 50 answers: a default one (keep last 10) drops its own
    # when ten others arrive before the harness takes it.
    plan_clients = [harness.node.create_client(PlanThrow, "plan_throw", qos_profile=SERVICE_QOS)
                    for _ in targets]
    for client in plan_clients:
        assert client.wait_for_service(DEADLINE)

    def call(k: int):
        return harness.call(plan_clients[k], PlanThrow.Request(landing_x=targets[k]), 120)

    with ThreadPoolExecutor(len(targets)) as pool:
        responses = list(pool.map(call, range(len(targets))))
    for target, response in zip(targets, responses, strict=True):
        assert response.success, response.message
        core = expected[target]
        efforts = np.array([point.effort for point in response.plan.trajectory.points])
        np.testing.assert_allclose(efforts, plan_torques(core), rtol=0, atol=1e-12)
        assert response.plan.release.position.x == pytest.approx(core.release_x, abs=1e-12)
    harness.destroy(*plan_clients)


def test_a_quick_plan_is_not_held_up_by_a_slow_one(harness, cell, clients):
    """The planner's reentrant group: a one-point evaluation overtakes a free-flight search.

    The search is a cold free flight (0.27 s in-process, under torque limits set for this
    test) against the evaluation's 1 ms. A fixed-flight `combined` plan served as the slow
    one until the planner made it ~10 ms: with a core busy, it once finished first."""
    client = clients["planner_node"]
    finished: list[str] = []
    limits = "planner.torque_limits"
    # no floor: the fixed flight's x_r = 0.3 takes joint 2 below it
    assert set_parameter(harness, "planner_node", "cell.floor", boolean(False)).successful
    assert set_parameter(harness, "planner_node", limits,
                         double_array([1000.0, 1000.0, 200.0])).successful
    try:
        slow = client.call_async(PlanThrow.Request(landing_x=5.0, flight="free"))
        slow.add_done_callback(lambda _: finished.append("slow"))
        quick = client.call_async(PlanThrow.Request(landing_x=5.0, release_x=[0.3]))
        quick.add_done_callback(lambda _: finished.append("quick"))
        assert harness.result(slow).success and harness.result(quick).success
    finally:
        assert set_parameter(harness, "planner_node", limits,
                             double_array([0.0, 0.0, 0.0])).successful
        assert set_parameter(harness, "planner_node", "cell.floor", boolean(True)).successful
    assert finished == ["quick", "slow"]


def test_a_waiting_client_learns_that_the_monte_carlo_node_died(harness, cell, clients,
                                                                landing_log):
    command = [str(Path(sys.executable).parent / "throw-cell"), "call", "montecarlo",
               "--trials", "2000", "--release-x", "0.264", "--mode", "simulator"]
    client = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    try:
        wait_until(lambda: len(landing_log) > 10, what="the campaign under way")
        cell.process("monte_carlo_node").kill()
        _, errors = client.communicate(timeout=DEADLINE)
    finally:
        if client.poll() is None:
            client.kill()
        restart(cell, clients, "monte_carlo_node")
    assert client.returncode == 1
    assert "the server went away before it answered" in errors


# ------------------------------------------------------------- a full disk
@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB filesystem (tmpfs), unmounted however the test ends."""
    mount = tmp_path / "small_disk"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if made.returncode:
        pytest.skip(f"cannot mount a small filesystem here: {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def readable_part(bag: Path, copy: Path) -> list[int]:
    """The trial ids of the landings a cut-off bag holds, read from a copy off the full
    disk (recovered into a complete bag when the recorder could not close it)."""
    shutil.copytree(bag, copy)
    if not (copy / "metadata.yaml").exists():
        recover(copy)
    return [m.trial_id for _, m in bag_records(copy, "/landing")]


def test_a_bag_the_disk_cannot_hold_is_reported_not_claimed(harness, cell, clients,
                                                             small_disk, tmp_path):
    stop = harness.node.create_client(StopRecording, "/recorder_node/stop")
    bag = small_disk / "bag"
    started = harness.call(clients["recorder_node"], StartRecording.Request(
        bag_path=str(bag), publishers=list(SIMULATORS)))
    assert started.success, started.message
    status, result = Campaign(harness, clients, campaign_goal("simulator", trials=400)).result()
    assert status == GoalStatus.STATUS_SUCCEEDED, result.statistics.message
    stopped = harness.call(stop, StopRecording.Request())
    harness.destroy(stop)
    assert not stopped.success
    assert "bag incomplete" in stopped.message and "No space left on device" in stopped.message
    landings = readable_part(bag, tmp_path / "copy")
    assert stopped.message_count > 0 and len(landings) <= 400
    assert len(landings) == len(set(landings))  # what was written is intact, once each

    # the recorder records the next bag, on a disk with room, completely
    status, result = Campaign(harness, clients,
                              campaign_goal("simulator", record=True, trials=20)).result()
    assert status == GoalStatus.STATUS_SUCCEEDED and result.bag_complete, result.bag_message
    assert len(bag_landings(Path(result.bag_path))) == 20


def test_a_campaign_whose_files_fill_the_disk_says_so_and_the_cli_exits_1(
        harness, cell, clients, small_disk, tmp_path):
    folder = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(small_disk))
    kept = ParameterValue(type=ParameterType.PARAMETER_STRING,
                          string_value=str(tmp_path / "montecarlo"))
    assert set_parameter(harness, "monte_carlo_node", "output_dir", folder).successful
    try:
        status, result = Campaign(harness, clients,
                                  campaign_goal("simulator", record=True, trials=400)).result()
        assert status == GoalStatus.STATUS_ABORTED
        assert not result.bag_complete and "No space left on device" in result.bag_message
        assert "not written: No space left on device" in result.statistics.message
        called = subprocess.run(
            [sys.executable, "-m", "throw_cell.cli", "call", "montecarlo", "--mode",
             "simulator", "--record", "--trials", "50", "--json"],
            capture_output=True, text=True, timeout=120)
        assert called.returncode == 1, called.stderr
        assert "No space left on device" in called.stderr
    finally:
        assert set_parameter(harness, "monte_carlo_node", "output_dir", kept).successful
