"""The ROS 2 suite over real DDS: `throw-cell up` with two simulators, and clients.

Each test talks to the nodes as a user's software would: services, actions, topics,
and the bags the recorder writes.
"""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import ParameterType, ParameterValue
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import (
    DEADLINE,
    SIMULATORS,
    bag_records,
    campaign_goal,
    future_result,
    paper_config,
    plan_torques,
    set_parameter,
    start_suite,
    start_table_planner,
    stop_suite,
    string_array,
    suite_params,
    wait_for_ready,
    wait_until,
)
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from throw_cell.messages import compact_torques, seconds, torque_program
from throw_cell.node_support import LockedActionClient
from throw_interfaces.action import ExecuteThrow, ExecuteTrials, RunMonteCarlo
from throw_interfaces.msg import Landing, ThrowPlan
from throw_interfaces.srv import PlanThrow
from throw_planner.search.plan_table import plan_from_table
from throw_planner.search.planner import plan_throw
from throw_sim.plant import simulate_throws

pytestmark = pytest.mark.dds

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("suite")


@pytest.fixture(scope="module")
def params_file(workdir) -> Path:
    return suite_params(workdir)


@pytest.fixture(scope="module")
def suite(params_file, workdir, harness):
    """The whole suite, up until every server answers; stopped however its start ends
    (none of it answers in a later module's place)."""
    log = workdir / "up.log"
    process = start_suite(params_file, simulators=2, log=log)
    try:
        wait_for_ready(log, ("planner_node", *SIMULATORS, "monte_carlo_node",
                             "recorder_node"))
        wait_until(lambda: harness.node.count_services("/plan_throw") > 0, what="plan_throw")
    except BaseException:
        stop_suite(process)
        raise
    yield process
    assert stop_suite(process) == 0, log.read_text()


@pytest.fixture(scope="module")
def plan_client(harness, suite):
    return harness.node.create_client(PlanThrow, "plan_throw")


@pytest.fixture(scope="module")
def campaign_client(harness, suite):
    return LockedActionClient(harness.node, RunMonteCarlo, "run_monte_carlo")


@pytest.fixture(scope="module")
def throw_client(harness, suite):
    return LockedActionClient(harness.node, ExecuteThrow, "/simulator_node/execute_throw")


@pytest.fixture(scope="module")
def config():
    return paper_config()


def throw_goal(plan: ThrowPlan, **fields) -> ExecuteThrow.Goal:
    """A goal that throws a plan: its trajectory, released at its release time."""
    return ExecuteThrow.Goal(trajectory=plan.trajectory, release_time=plan.release.time,
                             **fields)


@pytest.fixture(scope="module")
def paper_plan(harness, plan_client):
    response = harness.call(plan_client, PlanThrow.Request(landing_x=5.0))
    assert response.success, response.message
    return response.plan


def test_plan_efforts_equal_the_core_torques(paper_plan, config):
    core = plan_throw(config.arm, config.task, config.planner, config.uncertainty)
    torques = core.evaluation.motion.candidate(0)["torque"]
    efforts = np.array([point.effort for point in paper_plan.trajectory.points])
    np.testing.assert_allclose(efforts, plan_torques(core), rtol=0, atol=1e-12)
    times = [seconds(p.time_from_start) for p in paper_plan.trajectory.points]
    assert times[len(torques) - 1] == pytest.approx(paper_plan.release.time, abs=1e-9)
    assert times[-1] - paper_plan.release.time == pytest.approx(paper_plan.braking_time,
                                                                abs=1e-9)
    assert paper_plan.braking_time == pytest.approx(core.follow_through.duration, abs=1e-12)
    assert list(paper_plan.braking_peak_torque) == pytest.approx(
        core.follow_through.peak_torque, abs=1e-12)
    assert paper_plan.trajectory.points[-1].velocities == pytest.approx([0, 0, 0], abs=1e-12)
    assert paper_plan.trajectory.joint_names == ["joint1", "joint2", "joint3"]
    assert paper_plan.release.position.x == pytest.approx(core.release_x, abs=1e-12)
    assert len(paper_plan.sweep_release_x) == 184
    assert paper_plan.initial_angle_index == pytest.approx(36.1, rel=0.02)
    rows = core.budget.rows()
    assert [s.source for s in paper_plan.uncertainty_budget] == [r["source"] for r in rows]
    for name in ("sensitivity", "std", "variance", "shift", "share"):
        assert [getattr(s, name) for s in paper_plan.uncertainty_budget] == pytest.approx(
            [r[name] for r in rows], rel=1e-12, abs=0)
    assert paper_plan.budget_landing_std == pytest.approx(core.budget.landing_std, rel=1e-12)
    assert paper_plan.budget_landing_shift == pytest.approx(core.budget.landing_shift, rel=1e-12)
    assert paper_plan.budget_rms_error == pytest.approx(core.budget.rms_error, rel=1e-12)
    assert core.budget.rms_error > core.predicted_landing_std


def throw_cell_call(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).parent / "throw-cell"), "call", *args],
                          capture_output=True, text=True, timeout=60)


def test_a_client_in_another_process_gets_the_plan(suite, paper_plan):
    out = throw_cell_call("plan", "--json")
    assert out.returncode == 0, out.stderr
    answer = json.loads(out.stdout)
    assert answer["success"] is True
    assert answer["release_x"] == pytest.approx(paper_plan.release.position.x, abs=1e-12)
    assert answer["points"] == len(paper_plan.trajectory.points)
    assert [r["source"] for r in answer["uncertainty_budget"]] == [
        s.source for s in paper_plan.uncertainty_budget]
    assert answer["budget_landing_std"] == paper_plan.budget_landing_std
    text = throw_cell_call("plan")
    assert text.returncode == 0, text.stderr
    assert "uncertainty budget (over all sources: landing std" in text.stdout
    assert "link_mass_3" in text.stdout


def test_the_readmes_python_client_plans_and_runs_a_campaign(suite, paper_plan):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("### From a ROS 2 Python program", 1)[1]
    program = section.split("```python\n", 1)[1].split("```", 1)[0]
    ran = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                         timeout=120)
    assert ran.returncode == 0, ran.stderr
    lines = ran.stdout.splitlines()
    assert lines[0].startswith("True release x = 0.2")
    assert f"predicted std {paper_plan.predicted_landing_std}" in lines[1]
    trials, std = lines[2].split(" trials, landing std ")
    linear = 0.005 * np.linalg.norm(paper_plan.initial_angle_sensitivity)  # sigma |dx_l/dtheta|
    assert trials == "200" and float(std) == pytest.approx(linear, rel=0.15)


def test_a_refused_plan_call_exits_1_with_the_reason_on_stderr(suite):
    out = throw_cell_call("plan", "--release-x", "5.0")  # far out of reach
    assert out.returncode == 1, out.stderr
    assert "throw-cell: plan_throw refused: no plan: release x = 5.0 is infeasible" in (
        out.stderr)
    assert "success                  False" in out.stdout  # the answer is still shown


def test_a_refused_campaign_call_exits_1_with_the_reason_on_stderr(suite):
    out = throw_cell_call("montecarlo", "--release-x", "nan", "--trials", "10",
                          "--mode", "batch", "--json")
    assert out.returncode == 1, out.stderr
    assert ("throw-cell: run_monte_carlo did not complete: refused: goal fields must be "
            "finite") in out.stderr
    assert json.loads(out.stdout)["complete"] is False


def test_bad_call_arguments_exit_2(suite):
    out = throw_cell_call("montecarlo", "--trials", "0", "--release-x", "0.264")
    assert out.returncode == 2
    assert "--trials must be positive" in out.stderr


def test_last_plan_and_markers_are_latched(harness, paper_plan):
    plans, markers = [], []
    node = harness.node
    subscriptions = [node.create_subscription(ThrowPlan, "throw_plan", plans.append, LATCHED),
                     node.create_subscription(MarkerArray, "throw_markers", markers.append,
                                              LATCHED)]
    wait_until(lambda: plans and markers, what="latched plan and markers")
    assert plans[-1].objective in ("initial_angle", "fixed")
    assert len(markers[-1].markers) == 3
    harness.destroy(*subscriptions)


def test_a_compact_plan_is_the_plan_without_its_points(harness, plan_client, paper_plan):
    """A compact request's plan has the flat arrays alone, equal to the points of the
    same plan; the latched plan of that call still has its points."""
    response = harness.call(plan_client, PlanThrow.Request(landing_x=5.0, compact=True))
    assert response.success, response.message
    compact = response.plan
    assert len(compact.trajectory.points) == 0
    assert compact.trajectory.joint_names == paper_plan.trajectory.joint_names
    points = paper_plan.trajectory.points
    for field, name in (("positions", "positions"), ("velocities", "velocities"),
                        ("accelerations", "accelerations"), ("effort", "efforts")):
        values = np.array([getattr(point, field) for point in points]).ravel()
        np.testing.assert_array_equal(np.array(getattr(compact, name)), values)
    times = np.array([seconds(point.time_from_start) for point in points])
    np.testing.assert_allclose(compact.sample_time * np.arange(len(points)), times,
                               rtol=0, atol=1e-9)
    assert compact.release.time == paper_plan.release.time
    assert compact.budget_landing_std == paper_plan.budget_landing_std
    plans = []
    subscription = harness.node.create_subscription(ThrowPlan, "throw_plan", plans.append,
                                                    LATCHED)
    wait_until(lambda: plans, what="the latched plan")
    assert plans[-1].header.stamp == compact.header.stamp
    assert len(plans[-1].trajectory.points) == len(points)
    latched = np.array([point.effort for point in plans[-1].trajectory.points]).ravel()
    np.testing.assert_array_equal(latched, np.array(compact.efforts))
    harness.destroy(subscription)


def test_plan_calls_are_introspected(harness, plan_client):
    events = []
    topic = "/plan_throw/_service_event"
    subscription = harness.node.create_subscription(PlanThrow.Event, topic, events.append, 10)
    wait_until(lambda: subscription.get_publisher_count() > 0, what="service event publisher")

    def introspected() -> bool:
        # This reader seeing the planner's event writer does not mean that the writer has
        # matched this reader yet (a volatile writer drops what it wrote before); the
        # events of a call made after it has arrive (acceptance run 4 of b18098a).
        harness.call(plan_client, PlanThrow.Request(landing_x=5.0, release_x=[0.3]))
        return len(events) >= 2

    wait_until(introspected, what="request and response events")
    assert any(e.request and e.request[0].release_x[0] == 0.3 for e in events)
    assert any(e.response and e.response[0].success for e in events)
    harness.destroy(subscription)


def compact_goal(plan: ThrowPlan, **fields) -> ExecuteThrow.Goal:
    """A plan's throw without its trajectory: flat torques (what run_monte_carlo sends)."""
    program = torque_program(plan.trajectory, plan.release.time)
    return ExecuteThrow.Goal(**compact_torques(program), **fields)


@pytest.mark.parametrize("form", ["trajectory", "compact"])
def test_execute_throw_lands_where_the_batch_engine_says(harness, throw_client, paper_plan,
                                                         config, form):
    offset, friction = [0.004, -0.003, 0.002], 0.6
    states = []
    subscription = harness.node.create_subscription(JointState, "joint_states", states.append,
                                                    500)
    wait_until(lambda: subscription.get_publisher_count() == 1, what="joint_states publisher")
    goal = (throw_goal if form == "trajectory" else compact_goal)(
        paper_plan, initial_offset=offset, coulomb_friction=friction, trial_id=42)
    assert bool(goal.trajectory.points) == (form == "trajectory")
    _, result = harness.run_action(throw_client, goal)
    landing = result.landing
    assert landing.success and landing.trial_id == 42
    batch = simulate_throws(config.arm, torque_program(paper_plan.trajectory,
                                                       paper_plan.release.time),
                            np.array([offset]), friction, config.substeps)
    assert abs(landing.landing_x - batch.landing_x[0]) <= 1e-9
    assert landing.flight_time == pytest.approx(batch.flight_time[0], abs=1e-9)

    def moving() -> list:  # idle states (at rest) come before and after; these are the throw's
        return [s for s in list(states) if any(v != 0.0 for v in s.velocity)]

    wait_until(lambda: len(moving()) >= len(paper_plan.trajectory.points) - 1,
               what="the throw's joint states")
    harness.destroy(subscription)
    throw = moving()
    stamps = [seconds(s.header.stamp) for s in throw]
    assert len(throw) == len(paper_plan.trajectory.points) - 1  # all but the resting start
    assert throw[0].name == ["joint1", "joint2", "joint3"]
    assert np.all(np.diff(stamps) > 0)
    np.testing.assert_allclose(np.diff(stamps),
                               seconds(paper_plan.trajectory.points[1].time_from_start),
                               atol=2e-9)


@pytest.fixture(scope="module")
def trials_client(harness, suite):
    return LockedActionClient(harness.node, ExecuteTrials, "/simulator_node/execute_trials")


def trials_goal(plan: ThrowPlan, offsets: list, frictions: list, models: list = (),
                first_id: int = 60) -> ExecuteTrials.Goal:
    """An execute_trials goal of a plan's compact throw, one trial per offset."""
    program = torque_program(plan.trajectory, plan.release.time)
    return ExecuteTrials.Goal(**compact_torques(program),
                              trial_ids=list(range(first_id, first_id + len(offsets))),
                              initial_offsets=[v for offset in offsets for v in offset],
                              coulomb_frictions=frictions, models=list(models))


def test_execute_trials_throws_each_trial_as_the_plant_says(harness, trials_client, paper_plan,
                                                           config):
    """Three trials in one goal, one of them with a wrong arm: each lands where the plant
    says and is published whole (its joint states, its landing), in the goal's order."""
    from throw_cell.messages import model_perturbation
    from throw_sim.model_trials import perturbed_arm

    offsets = [[0.004, -0.003, 0.002], [-0.002, 0.001, 0.0], [0.0, 0.0, 0.003]]
    frictions, errors = [0.6, 0.0, 0.3], {"link_mass_3": 0.01, "torque_gain_2": 0.01}
    models = [model_perturbation({}), model_perturbation(errors), model_perturbation({})]
    states, landings = [], []
    joints = harness.node.create_subscription(JointState, "joint_states", states.append, 2000)
    landed = harness.node.create_subscription(Landing, "landing", landings.append, 100)
    wait_until(lambda: joints.get_publisher_count() >= 1 and landed.get_publisher_count() >= 1,
               what="joint_states and landing publishers")
    status, result = harness.run_action(trials_client,
                                        trials_goal(paper_plan, offsets, frictions, models))
    assert status == GoalStatus.STATUS_SUCCEEDED
    assert [landing.trial_id for landing in result.landings] == [60, 61, 62]
    program = torque_program(paper_plan.trajectory, paper_plan.release.time)
    for n, landing in enumerate(result.landings):
        arm, _ = perturbed_arm(config.arm, errors if n == 1 else {})
        plant = simulate_throws(arm, program, np.array([offsets[n]]), frictions[n],
                                config.substeps)
        assert landing.success, landing.message
        assert abs(landing.landing_x - plant.landing_x[0]) <= 1e-9
        assert landing.coulomb_friction == frictions[n] and landing.model == models[n]
    samples = len(paper_plan.trajectory.points) - 1  # all but the resting start, per trial

    def moving() -> list:
        return [s for s in list(states) if any(v != 0.0 for v in s.velocity)]

    wait_until(lambda: len(moving()) >= 3 * samples and len(landings) >= 3,
               what="the three trials' joint states and landings")
    harness.destroy(joints)
    harness.destroy(landed)
    assert len(moving()) == 3 * samples
    assert np.all(np.diff([seconds(s.header.stamp) for s in moving()]) > 0)
    assert [(landing.trial_id, landing.landing_x) for landing in landings] == [
        (landing.trial_id, landing.landing_x) for landing in result.landings]


def test_a_bad_execute_trials_goal_is_refused_and_nothing_is_thrown(harness, trials_client,
                                                                    paper_plan):
    landings = []
    landed = harness.node.create_subscription(Landing, "landing", landings.append, 100)
    wait_until(lambda: landed.get_publisher_count() >= 1, what="landing publisher")
    goal = trials_goal(paper_plan, [[0.0] * 3, [0.0] * 3], [0.0])  # a friction short
    status, result = harness.run_action(trials_client, goal)
    assert status == GoalStatus.STATUS_ABORTED
    assert [landing.trial_id for landing in result.landings] == [60, 61]
    for landing in result.landings:
        assert not landing.success
        assert landing.message == ("bad goal: 2 trial_ids need 6 initial_offsets, 2 "
                                   "coulomb_frictions and 2 models or none; got 6, 1 and 0")
    bad_friction = trials_goal(paper_plan, [[0.0] * 3, [0.0] * 3], [0.0, -1.0])
    status, result = harness.run_action(trials_client, bad_friction)
    assert status == GoalStatus.STATUS_ABORTED
    assert result.landings[0].message == ("bad goal: coulomb_friction must be finite and "
                                          "non-negative, got -1.0")
    # the node still throws, and only this goal's trial landed
    status, result = harness.run_action(trials_client, trials_goal(paper_plan, [[0.0] * 3],
                                                                   [0.0], first_id=70))
    assert status == GoalStatus.STATUS_SUCCEEDED and result.landings[0].success
    wait_until(lambda: any(landing.trial_id == 70 for landing in landings),
               what="the good goal's landing")
    harness.destroy(landed)
    assert [landing.trial_id for landing in landings] == [70]


def test_the_arm_brakes_while_the_ball_flies(harness, throw_client, paper_plan):
    """One time-ordered stream: joint states through the follow-through to rest, the
    ball from the release, the landing stamped when the ball arrives."""
    states, balls = [], []
    joints = harness.node.create_subscription(JointState, "joint_states", states.append, 1000)
    ball = harness.node.create_subscription(PointStamped, "ball", balls.append, 1000)
    wait_until(lambda: joints.get_publisher_count() == 1 and ball.get_publisher_count() == 1,
               what="joint_states and ball publishers")
    _, result = harness.run_action(throw_client, throw_goal(paper_plan, trial_id=43))
    points = paper_plan.trajectory.points
    wait_until(lambda: len([s for s in list(states) if any(s.velocity)]) >= len(points) - 1
               and balls and seconds(balls[-1].header.stamp) >= seconds(
                   result.landing.header.stamp) - 1e-9, what="the throw's stream")
    harness.destroy(joints)
    harness.destroy(ball)
    step = seconds(points[1].time_from_start)
    moving = [s for s in list(states) if any(s.velocity)]
    start = seconds(moving[0].header.stamp) - step  # the throw's time 0
    last = moving[-1]
    assert seconds(last.header.stamp) - start == pytest.approx(
        seconds(points[-1].time_from_start), abs=2e-9)  # through the follow-through
    assert max(abs(v) for v in last.velocity) < 0.05  # the plant's arm is at rest
    flight = [seconds(b.header.stamp) - start for b in balls
              if seconds(b.header.stamp) >= start]
    assert flight[0] == pytest.approx(paper_plan.release.time, abs=2e-9)
    assert sum(t < seconds(last.header.stamp) - start for t in flight) >= 2  # while braking
    assert seconds(result.landing.header.stamp) - start == pytest.approx(
        paper_plan.release.time + result.landing.flight_time, abs=2e-9)


def test_a_late_release_from_a_wrong_arm_lands_where_the_plant_says(
        harness, throw_client, paper_plan, config):
    from throw_cell.messages import model_perturbation
    from throw_sim.model_trials import perturbed_arm

    errors = {"link_mass_3": 0.01, "torque_gain_2": 0.01, "viscous_friction_1": 0.02,
              "link_length_2": 0.001, "torque_offset_1": 0.05, "release_delay": 0.002}
    goal = throw_goal(paper_plan, trial_id=44, model=model_perturbation(errors))
    _, result = harness.run_action(throw_client, goal)
    assert result.landing.success, result.landing.message
    assert result.landing.model == goal.model
    arm, delay = perturbed_arm(config.arm, errors)
    program = torque_program(paper_plan.trajectory, paper_plan.release.time)
    plant = simulate_throws(arm, program, np.zeros((1, 3)), 0.0, config.substeps,
                            release_delay=delay)
    assert abs(result.landing.landing_x - plant.landing_x[0]) <= 1e-9
    nominal = harness.run_action(throw_client, throw_goal(paper_plan))[1].landing.landing_x
    assert abs(result.landing.landing_x - nominal) > 0.1  # 10 g on link 3 alone: ~0.47 m


@pytest.mark.parametrize(("errors", "fragment"), [
    ({"release_delay": 5.0}, "release_delay must keep the release within the program"),
    ({"torque_gain_1": math.nan}, "model perturbation fields must be finite"),
    ({"link_mass_2": -10.0}, "model perturbation makes an impossible arm: arm.link_masses"),
])
def test_an_impossible_model_perturbation_is_refused(harness, throw_client, paper_plan,
                                                     errors, fragment):
    from throw_cell.messages import model_perturbation

    goal = throw_goal(paper_plan, model=model_perturbation(errors))
    _, result = harness.run_action(throw_client, goal)
    assert not result.landing.success and fragment in result.landing.message
    assert harness.run_action(throw_client, throw_goal(paper_plan))[1].landing.success


def test_up_gives_the_monte_carlo_node_every_simulator(harness, suite):
    from rcl_interfaces.srv import GetParameters

    client = harness.node.create_client(GetParameters, "/monte_carlo_node/get_parameters")
    response = harness.call(client, GetParameters.Request(names=["simulators"]))
    harness.destroy(client)
    assert response.values[0].string_array_value == SIMULATORS


def test_monte_carlo_through_two_simulators_equals_batch(harness, campaign_client):
    _, batch = harness.run_action(campaign_client, campaign_goal("batch"))
    assert batch.statistics.complete, batch.statistics.message
    _, simulated = harness.run_action(campaign_client, campaign_goal("simulator"),
                                           timeout=120)
    assert simulated.statistics.complete, simulated.statistics.message
    np.testing.assert_allclose(simulated.landings, batch.landings, rtol=0, atol=1e-9)
    assert len(batch.landings) == 20 and not np.isnan(batch.landings).any()
    summary = json.loads((Path(simulated.output_dir) / "summary.json").read_text())
    assert summary["trials_done"] == 20
    assert summary["landing_std"] == pytest.approx(simulated.statistics.landing_std)
    rows = (Path(simulated.output_dir) / "trials.csv").read_text().splitlines()
    assert len(rows) == 21


def test_a_campaign_with_every_model_source_is_the_same_through_the_simulators(
        harness, campaign_client):
    """Trial k draws the same arm in both modes; the statistics give the std's 95%
    interval and whether the budget's prediction lies in it."""
    double = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.0)
    goal = campaign_goal("batch")
    goal.model_sources = True
    # the shipped payload std needs a payload; this arm (like the paper's) has none
    _, refused = harness.run_action(campaign_client, goal)
    assert "nominal arm.payload_mass" in refused.statistics.message
    assert set_parameter(harness, "monte_carlo_node", "uncertainty.payload_mass_std",
                         double).successful
    try:
        _, batch = harness.run_action(campaign_client, goal)
        goal.mode = "simulator"
        _, simulated = harness.run_action(campaign_client, goal, timeout=120)
    finally:
        double.double_value = 0.005
        set_parameter(harness, "monte_carlo_node", "uncertainty.payload_mass_std", double)
    assert simulated.statistics.complete, simulated.statistics.message
    np.testing.assert_allclose(simulated.landings, batch.landings, rtol=0, atol=1e-9)
    _, paper = harness.run_action(campaign_client, campaign_goal("batch"))
    assert np.std(batch.landings) > 1.5 * np.std(paper.landings)  # masses, gains, ...
    statistics = simulated.statistics
    assert statistics.model_sources and not paper.statistics.model_sources
    assert statistics.landing_std_low < statistics.landing_std < statistics.landing_std_high
    assert statistics.predicted_landing_std > paper.statistics.predicted_landing_std
    assert statistics.predicted_std_inside == (
        statistics.landing_std_low <= statistics.predicted_landing_std
        <= statistics.landing_std_high)
    header = (Path(simulated.output_dir) / "trials.csv").read_text().splitlines()[0]
    assert "link_mass_3" in header and "release_delay" in header


def test_a_campaign_reports_its_progress_at_every_percent_its_goals_pass(harness,
                                                                       campaign_client):
    """230 trials in goals of 25: each goal passes a 1% mark (2.3 trials), so each one's
    completion is reported, and the last feedback is the whole campaign."""
    done = []
    _, result = harness.run_action(
        campaign_client, campaign_goal("simulator", trials=230),
        feedback=lambda message: done.append(message.feedback.trials_done))
    assert result.statistics.complete, result.statistics.message
    # the goals' 10 completions (nine of 25 trials, one of 5, in any order), each counted
    # once (before: 50, 100, 150, 200 and 230)
    assert len(done) == len(set(done)) == 10 and max(done) == 230
    assert all(count % 25 in (0, 5) for count in done)


def test_up_records_every_simulators_arm(harness, campaign_client, config):
    """A recorded campaign through both simulators: both arms' motion is in the bag."""
    from rosbags.rosbag2 import Reader

    from throw_cell.bag import cell_typestore

    # three goals of trials_per_goal (25): the second simulator takes one at once
    _, result = harness.run_action(campaign_client,
                                   campaign_goal("simulator", True, trials=60), timeout=120)
    assert result.statistics.complete, result.statistics.message
    typestore = cell_typestore()
    moving: dict[str, int] = {}
    with Reader(result.bag_path) as reader:
        for connection, _, raw in reader.messages():
            if connection.msgtype == "sensor_msgs/msg/JointState":
                state = typestore.deserialize_cdr(raw, connection.msgtype)
                moving[connection.topic] = moving.get(connection.topic, 0) + any(
                    v != 0.0 for v in state.velocity)
        topics = {connection.topic for connection in reader.connections}
    assert {"/ball", "/simulator_node_2/ball"} <= topics
    core = plan_throw(config.arm, config.task, config.planner, config.uncertainty,
                      release_x=0.264)
    samples = len(plan_torques(core))
    assert set(moving) == {"/joint_states", "/simulator_node_2/joint_states"}
    assert min(moving.values()) > 0  # both arms threw
    assert sum(moving.values()) == 60 * (samples - 1)  # all but each throw's first sample


@pytest.fixture(scope="module")
def recorded_campaign(harness, campaign_client):
    """A recorded 20-trial campaign through one simulator (one simulated clock)."""
    assert set_parameter(harness, "monte_carlo_node", "simulators",
                         string_array(["simulator_node"])).successful
    try:
        _, result = harness.run_action(campaign_client, campaign_goal("simulator", True),
                                            timeout=120)
    finally:
        set_parameter(harness, "monte_carlo_node", "simulators", string_array(SIMULATORS))
    assert result.statistics.complete, result.statistics.message
    assert result.bag_path
    return result


def test_recorded_bag_reads_back_with_rosbags(recorded_campaign):
    from rosbags.rosbag2 import Reader

    from throw_cell.bag import cell_typestore

    typestore = cell_typestore()
    landings, stamps = [], []
    metadata = yaml.safe_load((Path(recorded_campaign.bag_path) / "metadata.yaml").read_text())
    assert metadata["rosbag2_bagfile_information"]["version"] == 9
    assert metadata["rosbag2_bagfile_information"]["storage_identifier"] == "mcap"
    with Reader(recorded_campaign.bag_path) as reader:
        for connection, _, raw in reader.messages():
            message = typestore.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == "/landing":
                landings.append(message)
            elif connection.topic == "/joint_states":
                stamps.append(seconds(message.header.stamp))
    assert sorted(m.trial_id for m in landings) == list(range(20))
    np.testing.assert_allclose(sorted(m.landing_x for m in landings),
                               sorted(recorded_campaign.landings), atol=1e-12)
    assert len(stamps) > 20 * 100
    steps = np.diff(stamps)
    assert np.all(steps > 0), [(k, stamps[k - 1:k + 3]) for k in np.flatnonzero(steps <= 0)]


def test_recorded_bag_reads_back_with_mcap(recorded_campaign):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = Path(recorded_campaign.bag_path)
    counts: dict[str, int] = {}
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/landing":
                assert math.isfinite(message.landing_x)
    assert counts["/landing"] == 20
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in metadata["topics_with_message_count"]}
    assert hashes["/landing"].startswith("RIHS01_")


PROBE_SOURCE = """
import sys
import time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from throw_cell.node_support import LATCHED
from throw_interfaces.msg import Landing

rclpy.init()
node = rclpy.create_node("probe_source")
topic, deadline, latched_trial = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
publisher = node.create_publisher(Landing, topic, QoSProfile(
    depth=100_000, reliability=ReliabilityPolicy.RELIABLE))
latched = node.create_publisher(Landing, topic + "_latched", LATCHED)
latched.publish(Landing(trial_id=latched_trial))
print("up", flush=True)
for line in sys.stdin:  # "readers n": wait until topic's writer has matched n readers;
    command, first, *count = line.split()  # "publish first count": trial ids first..
    if command == "readers":
        until = time.monotonic() + deadline
        while publisher.get_subscription_count() != int(first) and time.monotonic() < until:
            time.sleep(0.01)
        print(publisher.get_subscription_count(), flush=True)
    else:
        for k in range(int(first), int(first) + int(count[0])):
            publisher.publish(Landing(trial_id=k))
        print("published", flush=True)
"""

PROBE_LATCHED = 999_999


@dataclass
class ProbeSource:
    """The process PROBE_SOURCE runs, publishing on its topic (and its latched sample,
    trial id PROBE_LATCHED, on the topic + '_latched'), asked over its stdin."""

    process: subprocess.Popen

    def ask(self, line: str) -> str:
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()
        return self.process.stdout.readline().strip()

    def publish(self, first: int, count: int) -> None:
        assert self.ask(f"publish {first} {count}") == "published"

    def readers(self, count: int) -> int:
        """The readers its topic's writer has matched, once they are count (or after
        DEADLINE)."""
        return int(self.ask(f"readers {count}"))


@contextlib.contextmanager
def probe_recorder(namespace: str, topic: str, *parameters):
    """A recorder in a context of its own, never spun, beside a ProbeSource on topic
    whose publishers it sees in the graph: (recorder, start(path, topics), source).
    start records topics (default: topic) and returns once topic's writer has matched
    the recorder's reader too."""
    import rclpy
    from rclpy.parameter import Parameter

    from throw_cell.recorder_node import RecorderNode

    context = rclpy.Context()
    rclpy.init(context=context)
    source = ProbeSource(subprocess.Popen(
        [sys.executable, "-c", PROBE_SOURCE, topic, str(DEADLINE), str(PROBE_LATCHED)], text=True,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE))
    assert source.process.stdout.readline().strip() == "up"

    def start(path: Path, topics: list[str] | None = None) -> None:
        recorder.start(path, topics or [topic])
        assert source.readers(1) == 1

    try:
        recorder = RecorderNode(namespace=namespace, context=context, parameter_overrides=[
            Parameter("topics", value=[topic]), Parameter("settle_time", value=0.5),
            *parameters])
        wait_until(lambda: recorder.count_publishers(topic) and recorder.count_publishers(
            topic + "_latched"), what="the probe source's publishers in the recorder's graph")
        yield recorder, start, source
        recorder.destroy_node()
    finally:
        source.process.communicate("", timeout=DEADLINE)
        rclpy.try_shutdown(context=context)


def probe_landings(bag: Path, topic: str) -> list[tuple[int, int]]:
    """(log time [ns], trial id) of each Landing a probe recorder wrote on topic."""
    return [(stamp, landing.trial_id) for stamp, landing in bag_records(bag, topic)]


def test_a_recording_subscribes_at_its_start_and_unsubscribes_at_its_stop(tmp_path):
    """As with `ros2 bag record`: a bag holds what was published after its start, and a
    latched topic's last sample from before it; an idle recorder has no readers, so a
    writer sends it nothing. Twice, on one recorder."""
    topic = "/subscription_probe/landing"
    latched = topic + "_latched"
    with probe_recorder("/subscription_probe", topic) as (recorder, start, source):
        assert source.readers(0) == 0
        recordings = []
        for first in (100, 200):
            source.publish(first - 100, 10)  # read by no one
            start(tmp_path / f"bag_{first}", [topic, latched])
            source.publish(first, 10)
            recordings.append(recorder.stop())  # takes what comes until settle_time passes
            assert source.readers(0) == 0
            assert recorder.streams == {}
    for first, recording in zip((100, 200), recordings, strict=True):
        assert [trial for _, trial in probe_landings(recording.path, topic)] == list(
            range(first, first + 10))
        assert [trial for _, trial in probe_landings(recording.path, latched)] == [
            PROBE_LATCHED]


@pytest.mark.parametrize("sim_time", [False, True])
def test_a_recording_is_stamped_with_the_recorders_clock(tmp_path, sim_time):
    """Messages are logged at their receive time on the node's clock: the system time,
    or with use_sim_time the simulated time (set as a /clock message would). The drain
    thread takes them (drain_period 1 ms)."""
    from rclpy.parameter import Parameter
    from rclpy.time import Time

    topic, simulated = "/clock_probe/landing", Time(seconds=1000, nanoseconds=5)
    with probe_recorder("/clock_probe", topic, Parameter("drain_period", value=0.001),
                        Parameter("use_sim_time", value=sim_time)) as (recorder, start, source):
        if sim_time:
            recorder.get_clock().set_ros_time_override(simulated)
        start(tmp_path / "bag")
        started = time.time_ns()
        source.publish(0, 50)
        recording = recorder.stop()
        stopped = time.time_ns()
    recorded = probe_landings(recording.path, topic)
    assert [trial for _, trial in recorded] == list(range(50))
    stamps = {stamp for stamp, _ in recorded}
    if sim_time:
        assert stamps == {simulated.nanoseconds}
    else:
        assert started <= min(stamps) and max(stamps) <= stopped


def test_a_stop_after_a_quiet_spell_still_takes_what_arrives_during_it(tmp_path):
    """Quiet is counted from the stop on: a recording quiet for longer than settle_time
    before its stop still takes the messages published as the stop begins (counted
    from the last message alone, the stop closed the bag at once, without them)."""
    from rclpy.parameter import Parameter

    topic = "/quiet_probe/landing"
    with probe_recorder("/quiet_probe", topic, Parameter("settle_time", value=1.0),
                        Parameter("drain_period", value=0.001)) as (recorder, start, source):
        start(tmp_path / "bag")
        time.sleep(1.2)  # the recording quiet for longer than settle_time (not a wait for
        # discovery: start has matched both sides)
        stopped: list = []
        stopping = threading.Thread(target=lambda: stopped.append(recorder.stop()))
        began = time.monotonic()
        stopping.start()
        source.publish(0, 50)
        stopping.join(DEADLINE)
        took = time.monotonic() - began
    [recording] = stopped
    assert [trial for _, trial in probe_landings(recording.path, topic)] == list(range(50))
    assert took >= 1.0


def test_a_message_the_bag_cannot_take_stops_the_bag_where_it_is_readable(tmp_path):
    """A write that fails (a full disk): the messages before it stay readable, the later
    ones are counted as lost (not written after a torn chunk), the drain thread goes on
    and the recording says it is incomplete and why."""
    from rclpy.parameter import Parameter

    from throw_cell.bag import recover

    topic, failures = "/fault_probe/landing", []
    with probe_recorder("/fault_probe", topic,
                        Parameter("drain_period", value=0.001)) as (recorder, start, source):
        start(tmp_path / "bag")
        recording = recorder.recording
        source.publish(0, 5)
        wait_until(lambda: recording.counts[topic] == 5, what="the first writes")
        recorder.flush()  # on disk, as the flush timer would put them
        def failing(*args):
            failures.append(threading.current_thread().name)
            raise OSError(28, "No space left on device")

        recording.writer.write = failing
        source.publish(5, 5)
        wait_until(lambda: recording.lost == 5, what="the lost messages counted")
        assert recorder.drainer.is_alive()
        recorder.stop()
    assert failures == ["drain"]  # tried once, then the bag is left as it was
    assert not recording.complete and "No space left on device" in recording.problem()
    assert not (recording.path / "metadata.yaml").exists()
    recover(recording.path)
    assert [trial for _, trial in probe_landings(recording.path, topic)] == list(range(5))


@contextlib.contextmanager
def action_probe(server_class, execute, **server_options):
    """An ExecuteThrow server of server_class and a LockedActionClient of it on one node
    of a context of their own, spun by three threads (a held-up execute callback
    leaves the others free); yields (server, client, spinner): the spinning thread,
    with what ended its spin, if anything, in its `error`."""
    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("result_probe", context=context)
    server = server_class(node, ExecuteThrow, "/result_probe/execute_throw", execute,
                          **server_options)
    client = LockedActionClient(node, ExecuteThrow, "/result_probe/execute_throw")
    executor = MultiThreadedExecutor(num_threads=3, context=context)
    executor.add_node(node)

    def spin() -> None:
        try:
            executor.spin()
        except Exception as error:  # what would end a node's process (node_support.run)
            spinner.error = error

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.error = None
    spinner.start()
    try:
        assert client.wait_for_server(DEADLINE)
        yield server, client, spinner
    finally:
        executor.shutdown()
        spinner.join()
        client.destroy()
        server.destroy()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize("server", ["forgets the first request", "answers only the last, late"])
def test_a_result_request_the_server_never_saw_is_sent_again(server):
    """A goal's result comes although the server dropped result requests.

    A server's reader drops what a client sends before it has matched the client's
    writer, which the client cannot see: the stand-in server here forgets the first
    result request the same way. A server held up (its writer blocked by a killed
    reader) answers late: this one forgets all requests but the client's last and
    answers that after the client has stopped asking (most likely how a killed-recorder
    campaign lost a trial in DDS run 5 of e03312e, a core busy: its client had given up
    waiting after its third request).
    """
    from throw_cell.node_support import RESULT_GRACE, RESULT_REQUESTS, LockedActionServer
    from throw_interfaces.msg import Landing

    forget = 1 if server == "forgets the first request" else RESULT_REQUESTS - 1

    class ForgetfulServer(LockedActionServer):
        dropped = 0

        async def _execute_get_result_request(self, request_header_and_message):
            if self.dropped < forget:
                self.dropped += 1
                return
            if forget == RESULT_REQUESTS - 1:  # answered by a timer on the executor, late
                header, request = request_header_and_message

                def answer_late() -> None:
                    late.cancel()
                    self._send_result_response(
                        header, self._result_futures[bytes(request.goal_id.uuid)])
                late = self._node.create_timer(4 * RESULT_GRACE, answer_late)
                return
            await super()._execute_get_result_request(request_header_and_message)

    def execute(goal_handle) -> ExecuteThrow.Result:
        goal_handle.succeed()
        return ExecuteThrow.Result(landing=Landing(trial_id=goal_handle.request.trial_id))

    with action_probe(ForgetfulServer, execute) as (action_server, client, spinner):
        handle = future_result(client.send_goal_async(ExecuteThrow.Goal(trial_id=7)), spinner)
        response = future_result(handle.get_result_async(), spinner)
    assert spinner.error is None
    assert action_server.dropped == forget
    assert response.result.landing.trial_id == 7


def test_a_client_that_does_not_listen_takes_nothing_until_it_listens_again():
    """LockedActionClient.listen(False) takes a client out of its node's wait set, and
    destroys its timer: the status and feedback of another client's goals wait in its
    readers, untaken; back in it, it takes them, and its own goal runs as before, after
    which it is quiet."""
    from throw_cell.node_support import LockedActionServer
    from throw_interfaces.msg import Landing

    takes = []

    class CountingClient(LockedActionClient):
        def take_data(self):
            takes.append(time.monotonic())
            return super().take_data()

    def execute(goal_handle) -> ExecuteThrow.Result:
        goal_handle.publish_feedback(ExecuteThrow.Feedback())
        goal_handle.succeed()
        return ExecuteThrow.Result(landing=Landing(trial_id=goal_handle.request.trial_id))

    with action_probe(LockedActionServer, execute) as (_, client, spinner):
        node = client._node
        idle = CountingClient(node, ExecuteThrow, "/result_probe/execute_throw")
        try:
            idle.listen(False)
            assert idle not in list(node.waitables) and idle.quiet()
            assert idle._result_check not in list(node.timers)  # its timer wakes no one
            assert idle.wait_for_server(DEADLINE)
            for k in range(3):  # the other client's goals, to their results
                handle = future_result(client.send_goal_async(ExecuteThrow.Goal(trial_id=k)),
                                       spinner)
                future_result(handle.get_result_async(), spinner)
            assert takes == []
            idle.listen(True)
            assert idle._result_check in list(node.timers)
            wait_until(lambda: len(takes) > 0, what="the waiting status and feedback taken")
            handle = future_result(idle.send_goal_async(ExecuteThrow.Goal(trial_id=9)), spinner)
            response = future_result(handle.get_result_async(), spinner)
            assert response.result.landing.trial_id == 9
            wait_until(idle.quiet, what="no request of the client waiting")
        finally:
            idle.destroy()
    assert spinner.error is None


def test_a_client_stops_and_starts_listening_under_a_spinning_executor(monkeypatch):
    """listen(False) and listen(True) from another thread, thousands of times, while the
    executor's threads wait on and take the client's result-check timer (fired every
    millisecond here): the spin goes on and the client's goals run. rclpy 7.1.6 raises
    "timer is canceled" when a timer it found ready is cancelled before it takes it
    (ros2/rclpy#1485), and leaves the timer's callback group taken for good; a
    Monte-Carlo node under the fuzzed campaigns stopped answering, then its spin ended."""
    from throw_cell import node_support

    monkeypatch.setattr(node_support, "RESULT_GRACE", 0.002)

    def execute(goal_handle) -> ExecuteThrow.Result:
        goal_handle.succeed()
        return ExecuteThrow.Result()

    with action_probe(node_support.LockedActionServer, execute) as (_, client, spinner):
        toggled = client.__class__(client._node, ExecuteThrow, "/result_probe/execute_throw")
        try:
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline and spinner.error is None:
                toggled.listen(False)
                time.sleep(0.0002)
                toggled.listen(True)
                time.sleep(0.0002)
            handle = future_result(toggled.send_goal_async(ExecuteThrow.Goal(trial_id=3)),
                                   spinner)  # and the client and its callback group work on
            assert future_result(handle.get_result_async(), spinner).status == (
                GoalStatus.STATUS_SUCCEEDED)
        finally:
            toggled.destroy()
        assert spinner.error is None and spinner.is_alive()


def test_a_locked_action_server_formats_goal_ids_cheaply():
    """rclpy's ActionServer formats every request's goal id for a debug message, debug
    enabled or not; the ids LockedActionServer takes format as hex (numpy's str took
    0.14 ms), all through a goal, and the goal runs as before."""
    from throw_cell.node_support import LockedActionServer
    from throw_interfaces.msg import Landing

    formatted = []

    def execute(goal_handle) -> ExecuteThrow.Result:
        formatted.append(f"{goal_handle.goal_id.uuid}")  # as rclpy's debug log formats it
        goal_handle.succeed()
        return ExecuteThrow.Result(landing=Landing(trial_id=goal_handle.request.trial_id))

    with action_probe(LockedActionServer, execute) as (_, client, spinner):
        handle = future_result(client.send_goal_async(ExecuteThrow.Goal(trial_id=4)), spinner)
        response = future_result(handle.get_result_async(), spinner)
    assert response.result.landing.trial_id == 4
    assert formatted == [bytes(handle.goal_id.uuid).hex()]


def test_cell_node_publishers_have_no_event_handlers_unless_given_some():
    """A CellNode's publishers, rclpy's own parameter-events one too, add no QoS event
    handler to the wait set its executor rebuilds at every wake-up; a publisher given
    event callbacks has them, and its matched callback hears a subscription match."""
    import rclpy
    from rclpy.event_handler import EventHandler, PublisherEventCallbacks
    from rclpy.executors import SingleThreadedExecutor

    from throw_cell.node_support import CellNode

    context = rclpy.Context()
    rclpy.init(context=context)
    node = CellNode("event_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def handlers() -> int:
        return sum(isinstance(waitable, EventHandler) for waitable in node.waitables)

    try:
        node.create_publisher(JointState, "event_probe_plain", 10)
        assert handlers() == 0
        matched = []
        node.create_publisher(JointState, "event_probe_watched", 10,
                              event_callbacks=PublisherEventCallbacks(
                                  matched=matched.append, use_default_callbacks=False))
        assert handlers() == 1
        node.create_subscription(JointState, "event_probe_watched", lambda _: None, 10)
        deadline = time.monotonic() + DEADLINE
        while not matched and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert matched and matched[-1].current_count == 1
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_finished_goal_leaves_the_status_messages_before_its_result_is_forgotten():
    """With status_timeout 0.2 s and result_timeout 3 s, a finished goal is not listed in
    the status messages that follow its expiry, its result is still answered then, and
    it is forgotten (a result request gets STATUS_UNKNOWN) at the first expiry after its
    result_timeout."""
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from rclpy.qos import qos_profile_action_status_default

    from throw_cell.node_support import LockedActionServer
    from throw_interfaces.msg import Landing

    class Observed(LockedActionServer):
        expiries = threading.Semaphore(0)

        async def _execute_expire_goals(self, expired_goals):
            await super()._execute_expire_goals(expired_goals)
            self.expiries.release()

    def execute(goal_handle) -> ExecuteThrow.Result:
        goal_handle.succeed()
        return ExecuteThrow.Result(landing=Landing(trial_id=goal_handle.request.trial_id))

    def throw(trial_id: int):
        handle = future_result(client.send_goal_async(ExecuteThrow.Goal(trial_id=trial_id)),
                               spinner)
        return handle, future_result(handle.get_result_async(), spinner)

    arrays: list[GoalStatusArray] = []
    listed = threading.Condition()

    def status(message: GoalStatusArray) -> None:
        with listed:
            arrays.append(message)
            listed.notify_all()

    def final_status(handle) -> GoalStatusArray:
        """The first status message that lists the goal as succeeded."""
        uuid = bytes(handle.goal_id.uuid)

        def lists_it(array: GoalStatusArray) -> bool:
            return any(bytes(s.goal_info.goal_id.uuid) == uuid and
                       s.status == GoalStatus.STATUS_SUCCEEDED for s in array.status_list)

        with listed:
            assert listed.wait_for(lambda: any(map(lists_it, arrays)), DEADLINE), (
                "no status message lists the goal as succeeded")
            return next(filter(lists_it, arrays))

    def listed_goals(array: GoalStatusArray) -> set[bytes]:
        return {bytes(s.goal_info.goal_id.uuid) for s in array.status_list}

    with action_probe(Observed, execute, result_timeout=3.0, status_timeout=0.2) as (
            server, client, spinner):
        server._node.create_subscription(GoalStatusArray,
                                         "/result_probe/execute_throw/_action/status", status,
                                         qos_profile_action_status_default)
        first, answer = throw(1)
        ended = time.monotonic()
        assert answer.status == GoalStatus.STATUS_SUCCEEDED
        assert server.expiries.acquire(timeout=DEADLINE), "the first goal did not expire"
        second, _ = throw(2)
        assert listed_goals(final_status(second)) == {bytes(second.goal_id.uuid)}
        again = future_result(first.get_result_async(), spinner)  # after its expiry
        assert again.status == GoalStatus.STATUS_SUCCEEDED and again.result.landing.trial_id == 1
        assert time.monotonic() - ended < 3.0, "too slow to test within result_timeout"

        time.sleep(max(0.0, ended + 3.0 - time.monotonic()))
        assert server.expiries.acquire(timeout=DEADLINE), "the second goal did not expire"
        third, _ = throw(3)  # the first expiry after the first goal's result_timeout
        assert server.expiries.acquire(timeout=DEADLINE), "the third goal did not expire"
        forgotten = future_result(first.get_result_async(), spinner)
        kept = future_result(third.get_result_async(), spinner)  # after its own expiry
    assert spinner.error is None
    assert forgotten.status == GoalStatus.STATUS_UNKNOWN
    assert kept.status == GoalStatus.STATUS_SUCCEEDED and kept.result.landing.trial_id == 3


@pytest.mark.parametrize("server", ["LockedActionServer", "rclpy's ActionServer"])
def test_a_goal_held_up_past_result_timeout_still_gets_its_result(server):
    """The nodes' action server keeps a result that its goal's task sets after the goal
    has expired (result_timeout from its end; here 1 s): the task waits, after
    succeed(), until the expiry has run. rclpy's own forgets the goal, and the late
    result ends the executor's spin with a KeyError (ros2/rclpy#1667): a node would
    exit, as a simulator held up by a blocked publish could. Once
    that case fails, rclpy keeps such results and LockedActionServer can go."""
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionServer

    from throw_cell.node_support import LockedActionServer
    from throw_interfaces.msg import Landing

    base = LockedActionServer if server == "LockedActionServer" else ActionServer

    class Observed(base):
        expired = threading.Event()

        async def _execute_expire_goals(self, expired_goals):
            await super()._execute_expire_goals(expired_goals)
            self.expired.set()

    def execute(goal_handle) -> ExecuteThrow.Result:
        goal_handle.succeed()  # its result_timeout starts
        assert Observed.expired.wait(DEADLINE), "the goal did not expire"
        return ExecuteThrow.Result(landing=Landing(trial_id=goal_handle.request.trial_id))

    with action_probe(Observed, execute, result_timeout=1) as (_, client, spinner):
        handle = future_result(client.send_goal_async(ExecuteThrow.Goal(trial_id=8)), spinner)
        result = handle.get_result_async()
        if base is ActionServer:
            spinner.join(DEADLINE)
            assert isinstance(spinner.error, KeyError)
            return
        response = future_result(result, spinner)
    assert spinner.error is None
    assert response.status == GoalStatus.STATUS_SUCCEEDED
    assert response.result.landing.trial_id == 8


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(("request_fields", "fragment"), [
    ({"landing_x": math.nan}, "must be finite"),
    ({"landing_x": 5.0, "landing_velocity": [0.0, -12.0]}, "v_x must be positive"),
    ({"landing_x": 5.0, "landing_velocity": [2.0, 3.0]}, "v_y must be negative"),
    ({"landing_x": 5.0, "objective": "fastest"}, "objective must be one of"),
    ({"landing_x": 5.0, "landing_time": [0.5]}, "no feasible release in [0.104, 0.47]"),
    ({"landing_x": 5.0, "release_x_range": [0.0, 0.1]}, "no feasible release in [0.0, 0.1]"),
    ({"landing_x": 5.0, "release_x_range": [0.3, 0.2]}, "min < max"),
    ({"landing_x": 5.0, "release_x": [0.9]}, "release x = 0.9 is infeasible"),
    ({"landing_x": 5.0, "flight": "free"}, "free flight needs planner.torque_limits"),
    ({"landing_x": 5.0, "flight": "sideways"}, "flight must be empty, fixed or free"),
    ({"landing_x": 5.0, "flight": "free", "landing_time": [2.5]}, "give no landing_velocity"),
    ({"landing_x": 5.0, "landing_height": [math.nan]}, "must be finite"),
    ({"landing_x": 5.0, "landing_height": [-1.0]}, "task.landing_height must be in [0, 10]"),
])
def test_bad_plan_requests_get_a_reason(harness, plan_client, request_fields, fragment):
    response = harness.call(plan_client, PlanThrow.Request(**request_fields))
    assert not response.success and fragment in response.message
    assert harness.call(plan_client, PlanThrow.Request(landing_x=5.0, release_x=[0.2])).success


def broken(trajectory, how: str):
    points = [type(p)(positions=list(p.positions), effort=list(p.effort),
                      time_from_start=p.time_from_start) for p in trajectory.points]
    bad = type(trajectory)(joint_names=list(trajectory.joint_names), points=points)
    if how == "joints":
        bad.joint_names = ["a", "b"]
    elif how == "lengths":
        bad.points[3].effort = [1.0, 2.0]
    elif how == "times":
        bad.points[5].time_from_start = bad.points[4].time_from_start
    elif how == "nan":
        bad.points[7].effort = [math.nan, 0.0, 0.0]
    elif how == "diverge":
        for point in bad.points:
            point.effort = [1e12, -1e12, 1e12]
    return bad


@pytest.mark.parametrize(("how", "message"), [
    ("joints", "bad goal: trajectory has 2 joint names, the arm has 3 joints"),
    ("lengths", "bad goal: trajectory point 3 has 2 efforts, expected 3 torques"),
    ("times", "bad goal: trajectory times must start at 0 and increase"),
    ("nan", "bad goal: trajectory point 7 has a non-finite torque"),
    ("diverge", "the simulation diverged"),
])
def test_bad_throws_get_a_reason(harness, throw_client, paper_plan, how, message):
    goal = ExecuteThrow.Goal(trajectory=broken(paper_plan.trajectory, how), trial_id=5,
                             release_time=paper_plan.release.time)
    _, result = harness.run_action(throw_client, goal)
    assert not result.landing.success
    assert result.landing.message == message
    good = throw_goal(paper_plan, trial_id=6)
    assert harness.run_action(throw_client, good)[1].landing.success


@pytest.mark.parametrize(("changes", "message"), [
    ({"efforts": [0.0] * 10}, "bad goal: a goal without trajectory needs efforts for 3 or "
     "more samples of 3 joints, got 10 values"),
    ({"time_step": 0.0}, "bad goal: time_step must be positive, got 0.0"),
    ({"start_positions": [0.0, math.nan, 0.0]}, "bad goal: start_positions must be finite"),
    ({"release_time": 1e3}, "bad goal: release_time 1000.0 s is not the time of a point"),
])
def test_bad_compact_throws_get_a_reason(harness, throw_client, paper_plan, changes, message):
    goal = compact_goal(paper_plan, trial_id=7)
    for name, value in changes.items():
        setattr(goal, name, value)
    _, result = harness.run_action(throw_client, goal)
    assert not result.landing.success
    assert result.landing.message.startswith(message), result.landing.message


def test_negative_friction_throw_is_refused(harness, throw_client, paper_plan):
    goal = throw_goal(paper_plan, coulomb_friction=-1.0)
    _, result = harness.run_action(throw_client, goal)
    assert "coulomb_friction must be finite and non-negative" in result.landing.message


@pytest.mark.parametrize(("changes", "fragment"), [
    ({"trials": 0}, "trials must be positive"),
    ({"trials": 10**9}, "exceeds max_trials"),
    ({"initial_angle_std": -0.1}, "initial_angle_std must be non-negative"),
    ({"initial_angle_std": math.inf}, "must be finite"),
    ({"coulomb_friction": [-1.0]}, "coulomb_friction must be"),
    ({"coulomb_friction": [1.0, 0.5]}, "coulomb_friction must be"),
    ({"mode": "cloud"}, "mode must be one of"),
    ({"objective": "fastest"}, "objective must be one of"),
    ({"flight": "free", "release_x": []}, "free flight needs planner.torque_limits"),
    ({"flight": "free"}, "cannot go with flight free"),
    ({"flight": "sideways"}, "flight must be empty, fixed or free"),
    ({"landing_height": [math.nan]}, "must be finite"),
])
def test_bad_campaigns_get_a_reason(harness, campaign_client, changes, fragment):
    goal = campaign_goal("batch", trials=5)
    for name, value in changes.items():
        setattr(goal, name, value)
    _, result = harness.run_action(campaign_client, goal)
    assert not result.statistics.complete and fragment in result.statistics.message
    _, again = harness.run_action(campaign_client, campaign_goal("batch", trials=5))
    assert again.statistics.complete


def test_invalid_parameter_changes_are_rejected(harness, plan_client, suite):
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                           double_array_value=[0.5, -0.5, 0.4])
    result = set_parameter(harness, "planner_node", "arm.link_masses", value)
    assert not result.successful and "arm.link_masses must be positive" in result.reason
    assert harness.call(plan_client, PlanThrow.Request(landing_x=5.0, release_x=[0.2])).success


def test_valid_parameter_changes_apply_to_the_next_plan(harness, plan_client, suite):
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="coulomb")
    try:
        assert set_parameter(harness, "planner_node", "planner.objective", value).successful
        plan = harness.call(plan_client, PlanThrow.Request(landing_x=5.0)).plan
        assert plan.objective == "coulomb" and plan.coulomb_index < 3.32e-3
    finally:
        value.string_value = "initial_angle"
        set_parameter(harness, "planner_node", "planner.objective", value)


def test_a_free_flight_to_a_raised_target_is_planned_and_lands_there(
        harness, plan_client, throw_client, suite):
    limits = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                            double_array_value=[100.0, 100.0, 20.0])
    try:
        assert set_parameter(harness, "planner_node", "planner.torque_limits", limits).successful
        response = harness.call(plan_client, PlanThrow.Request(
            landing_x=4.0, landing_height=[0.5], flight="free"), timeout=120.0)
    finally:
        limits.double_array_value = [0.0, 0.0, 0.0]
        set_parameter(harness, "planner_node", "planner.torque_limits", limits)
    assert response.success, response.message
    plan = response.plan
    assert (plan.flight, plan.landing_x, plan.landing_height) == ("free", 4.0, 0.5)
    assert max(plan.peak_torque[:2]) <= 100.0 and plan.peak_torque[2] <= 20.0
    assert plan.landing_velocity[1] < 0 and plan.release.position.y > 0.5
    assert plan.initial_angle_index < 0.1  # the paper's optimum: 36.2
    goal = throw_goal(plan, trial_id=11, landing_height=0.5)
    _, result = harness.run_action(throw_client, goal)
    assert result.landing.success and result.landing.landing_height == 0.5
    assert abs(result.landing.landing_x - 4.0) < 5e-3
    assert result.landing.flight_time == pytest.approx(plan.flight_time, abs=2e-3)


def test_a_campaign_plans_a_free_flight_for_its_target(harness, campaign_client, suite):
    limits = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                            double_array_value=[100.0, 100.0, 20.0])
    goal = RunMonteCarlo.Goal(objective="initial_angle", landing_x=[3.0], landing_height=[0.5],
                              flight="free", trials=2000, initial_angle_std=0.005, seed=3,
                              mode="batch")
    try:
        assert set_parameter(harness, "monte_carlo_node", "planner.torque_limits",
                             limits).successful
        _, result = harness.run_action(campaign_client, goal, timeout=120.0)
    finally:
        limits.double_array_value = [0.0, 0.0, 0.0]
        set_parameter(harness, "monte_carlo_node", "planner.torque_limits", limits)
    statistics = result.statistics
    assert statistics.complete, statistics.message
    assert abs(statistics.landing_mean - 3.0) < 5e-3
    assert statistics.landing_std == pytest.approx(statistics.second_order_landing_std,
                                                   rel=0.05)
    summary = json.loads((Path(result.output_dir) / "summary.json").read_text())
    assert (summary["flight"], summary["landing_height"]) == ("free", 0.5)


def test_clock_and_real_time_factor(harness, throw_client, paper_plan):
    """publish_clock puts simulated time on /clock; real_time_factor paces the throw."""
    from rosgraph_msgs.msg import Clock

    ticks = []
    subscription = harness.node.create_subscription(Clock, "/clock", ticks.append, 1000)
    double = ParameterType.PARAMETER_DOUBLE
    try:
        assert set_parameter(harness, "simulator_node", "publish_clock", ParameterValue(
            type=ParameterType.PARAMETER_BOOL, bool_value=True)).successful
        assert set_parameter(harness, "simulator_node", "real_time_factor", ParameterValue(
            type=double, double_value=10.0)).successful
        wait_until(lambda: subscription.get_publisher_count() > 0, what="/clock publisher")
        started = time.monotonic()
        _, result = harness.run_action(throw_client,
                                       throw_goal(paper_plan))
        elapsed = time.monotonic() - started
    finally:
        set_parameter(harness, "simulator_node", "publish_clock", ParameterValue(
            type=ParameterType.PARAMETER_BOOL, bool_value=False))
        set_parameter(harness, "simulator_node", "real_time_factor", ParameterValue(
            type=double, double_value=0.0))
    simulated = paper_plan.release.time + result.landing.flight_time
    assert elapsed >= simulated / 10.0  # paced at ten times wall-clock speed
    landing = result.landing.header.stamp
    landed = seconds(landing)

    def stamps() -> list[float]:
        return [seconds(t.clock) for t in list(ticks)]

    # the flight's last point is the landing: /clock reaches it
    wait_until(lambda: any(abs(t - landed) < 1e-6 for t in stamps()), what="/clock at landing")
    harness.destroy(subscription)
    received = stamps()
    assert len([t for t in received if t <= landed]) > len(paper_plan.trajectory.points)
    steps = np.diff(received)
    assert np.all(steps > 0), [received[k - 1:k + 3] for k in np.flatnonzero(steps <= 0)]


def test_a_planner_with_a_cached_table_plans_its_targets_from_it(harness, tmp_path):
    """A planner node started with plan_table and a cache file for its parameters loads the
    file and answers a covered target from it, another one by a cold search."""
    log = tmp_path / "planner.log"
    with open(log, "w") as out:
        node, config, table = start_table_planner(tmp_path, [4.5, 5.0], 0.5, out)
    client = harness.node.create_client(PlanThrow, "/table/plan_throw")
    try:
        covered = harness.call(client, PlanThrow.Request(landing_x=4.75), timeout=60.0)
        outside = harness.call(client, PlanThrow.Request(landing_x=5.5), timeout=60.0)
    finally:
        harness.destroy(client)
        node.send_signal(2)
        try:
            status = node.wait(DEADLINE)
        finally:
            if node.poll() is None:  # not stopped in time: none of it may outlive the test
                node.kill()
                node.wait()
    assert status == 0, log.read_text()
    assert covered.success and outside.success, (covered.message, outside.message)
    assert (covered.plan.source, covered.plan.flight, covered.plan.landing_x) == (
        "table", "free", 4.75)
    expected = plan_from_table(table, config.arm, config.task.aimed_at(4.75), config.planner,
                               config.uncertainty)
    assert covered.plan.release.position.x == pytest.approx(expected.release_x, abs=1e-12)
    assert covered.plan.predicted_landing_std == pytest.approx(
        expected.predicted_landing_std, rel=1e-9)
    assert outside.plan.source == "search" and outside.plan.landing_x == 5.5
    assert "plan table loaded from" in log.read_text()
