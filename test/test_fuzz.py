"""Fuzzing the suite's service and action inputs over DDS (hypothesis).

Every answer must be a valid plan, throw or campaign, or a clear error; no node may
die or stop answering. Examples are derandomized, so that CI runs the same cases.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import ParameterType, ParameterValue
from ros_harness import (
    STARTUP_DEADLINE,
    Cell,
    action_client,
    set_parameter,
    suite_params,
)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from throw_cell.messages import compact_torques, duration, seconds, torque_program
from throw_interfaces.action import ExecuteThrow, ExecuteTrials, RunMonteCarlo
from throw_interfaces.msg import ModelPerturbation
from throw_interfaces.srv import PlanThrow, StartRecording, StopRecording

pytestmark = pytest.mark.dds

GRAVITY = 9.81


def fuzz(examples: int) -> settings:
    """Settings of a fuzz test: this many cases, always the same ones, no time limit."""
    return settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])



# Numbers a client may send: anything a float64 holds, and plausible ones more often.
numbers = st.one_of(st.floats(-10.0, 10.0), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0.0, -0.0, 0.264, 5.0, 1e-300, 1e300]))
texts = st.one_of(st.sampled_from(["", "initial_angle", "coulomb", "combined", "fixed"]),
                  st.text(max_size=12))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def cell(workdir):
    params = suite_params(workdir, monte_carlo_node={"max_trials": 30},  # more: refused
                          recorder_node={"settle_time": 0.01, "match_timeout": 0.2})
    cell = Cell(params, simulators=1, log=workdir / "cell.log")
    yield cell
    cell.stop()


@pytest.fixture(scope="module")
def plan_client(harness, cell):
    client = harness.node.create_client(PlanThrow, "plan_throw")
    assert client.wait_for_service(STARTUP_DEADLINE)  # the cell has just been started
    return client


@pytest.fixture(scope="module")
def paper_trajectory(harness, plan_client) -> JointTrajectory:
    response = harness.call(plan_client, PlanThrow.Request(landing_x=5.0))
    assert response.success
    return response.plan.trajectory


def all_alive(cell: Cell) -> bool:
    return all(node.process.poll() is None for node in cell.nodes.values())


def landing_of(release, gravity: float = GRAVITY) -> float:
    """Where a ball released at this state lands (closed form, y = 0)."""
    x, y = release.position.x, release.position.y
    vx, vy = release.velocity.x, release.velocity.y
    return x + vx * (vy + math.sqrt(vy * vy + 2.0 * gravity * y)) / gravity


# ---------------------------------------------------------------- plan_throw
def one(values) -> st.SearchStrategy:
    return values.map(lambda v: [v])


def pairs(low, high) -> st.SearchStrategy:
    return st.lists(st.floats(low, high), min_size=2, max_size=2, unique=True).map(sorted)


# Half the requests are sensible (most of them plan), half are anything at all.
plan_requests = st.one_of(
    st.builds(PlanThrow.Request, landing_x=st.floats(4.75, 5.2),
              landing_velocity=st.one_of(st.just([]), st.tuples(
                  st.floats(1.8, 2.2), st.floats(-12.5, -11.5)).map(list)),
              landing_time=st.one_of(st.just([]), one(st.floats(2.4, 2.6))),
              objective=st.sampled_from(["", "initial_angle", "coulomb", "combined"]),
              release_x=st.one_of(st.just([]), one(st.floats(0.2, 0.4))),
              release_x_range=st.one_of(st.just([]), pairs(0.2, 0.4))),
    st.builds(PlanThrow.Request, landing_x=numbers,
              landing_velocity=st.lists(numbers, max_size=2),
              landing_time=st.lists(numbers, max_size=1), objective=texts,
              release_x=st.lists(numbers, max_size=1),
              release_x_range=st.lists(numbers, max_size=2)))


@fuzz(300)
@given(request=plan_requests)
def test_fuzzed_plan_requests_get_a_plan_or_a_reason(harness, plan_client, request):
    response = harness.call(plan_client, request)
    if not response.success:
        kind, _, reason = response.message.partition(": ")
        assert kind in ("bad request", "no plan") and reason, response.message
        return
    plan = response.plan
    assert plan.landing_x == request.landing_x
    # the plan releases the ball on a parabola through the target
    assert landing_of(plan.release) == pytest.approx(request.landing_x, abs=1e-6)
    efforts = np.array([point.effort for point in plan.trajectory.points])
    assert efforts.shape[0] >= 2 and np.all(np.isfinite(efforts))
    if request.release_x:
        assert plan.release.position.x == pytest.approx(request.release_x[0], abs=1e-12)


def test_planner_survived_the_fuzz(cell, harness, plan_client):
    assert all_alive(cell)
    assert harness.call(plan_client, PlanThrow.Request(landing_x=5.0, release_x=[0.3])).success


# -------------------------------------------------------------- execute_throw
@st.composite
def throw_goals(draw, trajectory: JointTrajectory) -> ExecuteThrow.Goal:
    """The paper's trajectory, perturbed as a campaign would, or cut, scaled and spoiled."""
    points = list(trajectory.points)
    if draw(st.booleans()):  # a sensible throw
        return ExecuteThrow.Goal(
            trajectory=trajectory, trial_id=draw(st.integers(0, 2**64 - 1)),
            initial_offset=draw(st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3)),
            coulomb_friction=draw(st.floats(0.0, 2.0)))
    keep = draw(st.integers(0, len(points)))
    scale = draw(st.one_of(st.floats(0.5, 1.5), numbers))
    time_scale = draw(st.one_of(st.just(1.0), st.floats(0.0, 100.0)))
    spoiled = draw(st.one_of(st.none(), st.integers(0, max(0, keep - 1))))
    changed = []
    for k, point in enumerate(points[:keep]):
        effort = [scale * e for e in point.effort]
        if k == spoiled:
            effort = draw(st.lists(numbers, max_size=4))
        total = seconds(point.time_from_start) * time_scale
        changed.append(JointTrajectoryPoint(positions=list(point.positions), effort=effort,
                                            time_from_start=duration(total)))
    names = draw(st.one_of(st.just(list(trajectory.joint_names)),
                           st.lists(st.text(max_size=6), max_size=4)))
    return ExecuteThrow.Goal(
        trajectory=JointTrajectory(joint_names=names, points=changed),
        release_time=draw(st.one_of(st.just(0.0), numbers)),
        initial_offset=draw(st.lists(numbers, min_size=3, max_size=3)),
        coulomb_friction=draw(numbers), trial_id=draw(st.integers(0, 2**64 - 1)))


@pytest.fixture(scope="module")
def throw_client(harness, cell):
    return action_client(harness, ExecuteThrow, "/simulator_node/execute_throw")


@fuzz(300)
@given(data=st.data())
def test_fuzzed_throws_land_or_say_why(harness, throw_client, paper_trajectory, data):
    goal = data.draw(throw_goals(paper_trajectory))
    _, result = harness.run_action(throw_client, goal)
    assert result.landing.trial_id == goal.trial_id
    check_landing(result.landing)


def check_landing(landing) -> None:
    """A landing, or the reason a throw has none."""
    if landing.success:
        assert math.isfinite(landing.landing_x) and landing.flight_time > 0
    else:
        assert landing.message.startswith("bad goal: ") or landing.message in (
            "the simulation diverged", "the ball was released below the ground"), (
            landing.message)


def test_simulator_survived_the_fuzz(cell, harness, throw_client, paper_trajectory):
    assert all_alive(cell)
    goal = ExecuteThrow.Goal(trajectory=paper_trajectory)
    assert harness.run_action(throw_client, goal)[1].landing.success


@st.composite
def trials_goals(draw, trajectory: JointTrajectory) -> ExecuteTrials.Goal:
    """The paper's compact throw with a few trials, their fields of any length and value."""
    fields = compact_torques(torque_program(trajectory, 0.0))
    if draw(st.booleans()):
        fields["efforts"] = draw(st.lists(numbers, max_size=12))
        fields["time_step"] = draw(numbers)
    trials = draw(st.integers(0, 4))
    sensible = draw(st.booleans())
    lengths = (3 * trials, trials, draw(st.sampled_from([0, trials]))) if sensible else (
        draw(st.integers(0, 14)), draw(st.integers(0, 5)), draw(st.integers(0, 5)))
    values = st.floats(-0.01, 0.01) if sensible else numbers
    models = [ModelPerturbation(payload_mass_offset=draw(st.one_of(st.just(0.0), numbers)),
                                release_delay=draw(st.one_of(st.just(0.0), numbers)))
              for _ in range(lengths[2])]
    return ExecuteTrials.Goal(
        **fields, landing_height=draw(st.one_of(st.just(0.0), numbers)),
        trial_ids=list(range(trials)),
        initial_offsets=draw(st.lists(values, min_size=lengths[0], max_size=lengths[0])),
        coulomb_frictions=draw(st.lists(st.floats(0.0, 1.0) if sensible else numbers,
                                        min_size=lengths[1], max_size=lengths[1])),
        models=models)


@pytest.fixture(scope="module")
def trials_client(harness, cell):
    return action_client(harness, ExecuteTrials, "/simulator_node/execute_trials")


@fuzz(150)
@given(data=st.data())
def test_fuzzed_trial_goals_land_or_say_why(harness, trials_client, paper_trajectory, data):
    goal = data.draw(trials_goals(paper_trajectory))
    status, result = harness.run_action(trials_client, goal)
    assert [landing.trial_id for landing in result.landings] == list(goal.trial_ids)
    if not goal.trial_ids:
        assert status == GoalStatus.STATUS_ABORTED  # "no trial_ids", logged
    for landing in result.landings:
        check_landing(landing)


def test_simulator_survived_the_trials_fuzz(cell, harness, trials_client, paper_trajectory):
    assert all_alive(cell)
    goal = ExecuteTrials.Goal(**compact_torques(torque_program(paper_trajectory, 0.0)),
                              trial_ids=[1, 2], initial_offsets=[0.0] * 6,
                              coulomb_frictions=[0.0, 0.5])
    assert all(landing.success for landing in harness.run_action(trials_client, goal)[1].landings)


# ------------------------------------------------------------ run_monte_carlo
campaign_goals = st.one_of(
    st.builds(RunMonteCarlo.Goal,
              objective=st.sampled_from(["", "initial_angle", "coulomb", "combined"]),
              release_x=st.one_of(st.just([]), one(st.floats(0.2, 0.4))),
              trials=st.integers(1, 30), initial_angle_std=st.floats(0.0, 0.02),
              coulomb_friction=st.one_of(st.just([]), one(st.floats(0.0, 1.0)), pairs(0.0, 1.0)),
              seed=st.integers(0, 2**32 - 1),
              mode=st.sampled_from(["batch", "batch", "batch", "", "simulator"])),
    st.builds(RunMonteCarlo.Goal, objective=texts, release_x=st.lists(numbers, max_size=1),
              trials=st.integers(0, 2**32 - 1), initial_angle_std=numbers,
              coulomb_friction=st.lists(numbers, max_size=2), seed=st.integers(0, 2**32 - 1),
              mode=st.one_of(st.just("batch"), st.text(max_size=8))))


@pytest.fixture(scope="module")
def campaign_client(harness, cell):
    return action_client(harness, RunMonteCarlo, "run_monte_carlo")


@fuzz(200)
@given(goal=campaign_goals)
def test_fuzzed_campaigns_run_or_are_refused(harness, campaign_client, goal):
    _, result = harness.run_action(campaign_client, goal, timeout=60)
    statistics = result.statistics
    if statistics.complete:
        assert statistics.trials_done == goal.trials == len(result.landings)
        assert statistics.trials_failed == int(np.isnan(result.landings).sum())
    else:
        assert statistics.message, "an incomplete campaign must say why"
        assert statistics.message.startswith("refused: ") or goal.mode == "simulator"


def test_monte_carlo_node_survived_the_fuzz(cell, harness, campaign_client):
    assert all_alive(cell)
    assert set_parameter(harness, "monte_carlo_node", "max_trials", ParameterValue(
        type=ParameterType.PARAMETER_INTEGER, integer_value=30)).successful
    goal = RunMonteCarlo.Goal(release_x=[0.264], trials=30, initial_angle_std=0.005,
                              mode="batch")
    _, result = harness.run_action(campaign_client, goal)
    assert result.statistics.complete


# ------------------------------------------------------------- start/stop recording
@pytest.fixture(scope="module")
def recorder_clients(harness, cell):
    clients = (harness.node.create_client(StartRecording, "/recorder_node/start"),
               harness.node.create_client(StopRecording, "/recorder_node/stop"))
    for client in clients:
        assert client.wait_for_service(STARTUP_DEADLINE)  # the cell has just been started
    return clients


topic_names = st.one_of(st.sampled_from(["/landing", "landing", "/joint_states", "/ball",
                                         "/no_such_topic", "", "/", "//x", "~/x", "a b"]),
                        st.text(max_size=10))


@fuzz(100)
@given(name=st.one_of(st.just(""), st.text(max_size=20)),
       where=st.sampled_from(["inside", "inside", "unwritable", "existing", "under a file"]),
       topics=st.lists(topic_names, max_size=4))
def test_fuzzed_recordings_start_and_stop_or_say_why(harness, recorder_clients, workdir,
                                                      name, where, topics):
    start, stop = recorder_clients
    (workdir / "a_file").touch()
    bag_path = {"inside": str(workdir / "fuzzed" / name) if name else "",  # "": default
                "unwritable": "/proc/throw_cell/" + name,
                "existing": str(workdir),
                "under a file": str(workdir / "a_file" / (name or "bag"))}[where]
    started = harness.call(start, StartRecording.Request(bag_path=bag_path, topics=topics))
    stopped = harness.call(stop, StopRecording.Request())
    if started.success:
        assert stopped.success and stopped.bag_path == started.bag_path
        assert (Path(started.bag_path) / "metadata.yaml").exists()
    else:
        assert started.message and not stopped.success
        assert stopped.message == "not recording"


def test_recorder_survived_the_fuzz(cell, harness, recorder_clients, workdir):
    assert all_alive(cell)
    start, stop = recorder_clients
    assert harness.call(start, StartRecording.Request(bag_path=str(workdir / "last"))).success
    assert harness.call(stop, StopRecording.Request()).success
