"""A UR5 cell over DDS: `throw-cell up --params-file config/ur5.yaml`, as a user runs it.

Its planner latches the URDF on robot_description; plans, goals and joint states carry
the URDF's joint names and values (checked with Pinocchio's kinematics: the first point
of a plan puts the tool at the task's start position); a campaign through the simulator
lands where the in-process batch of the same draws does.
"""

import threading
from dataclasses import replace

import numpy as np
import pytest
import yaml
from described_arms import CONFIG, described, tool_state
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import (
    DEADLINE,
    action_client,
    start_suite,
    stop_suite,
    wait_for_ready,
    wait_until,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from throw_interfaces.action import ExecuteThrow, RunMonteCarlo
from throw_interfaces.srv import PlanThrow
from throw_planner.search.planner import plan_throw
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram

pytestmark = pytest.mark.dds

TARGET = 0.6  # [m]
TRIALS = 60
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def ur5_cell(tmp_path_factory):
    """The UR5 suite (one simulator) with its outputs in a folder of the test's own."""
    workdir = tmp_path_factory.mktemp("ur5_cell")
    document = yaml.safe_load((CONFIG / "ur5.yaml").read_text())
    for node, folder in (("monte_carlo_node", "mc"), ("recorder_node", "bags")):
        document[node] = {"ros__parameters": {"output_dir": str(workdir / folder)}}
    params = workdir / "ur5_params.yaml"
    params.write_text(yaml.safe_dump(document))
    log = workdir / "up.log"
    process = start_suite(params, 1, log)
    try:
        wait_for_ready(log, ("planner_node", "simulator_node", "monte_carlo_node"),
                       "the UR5 suite ready")
        yield process
    finally:
        stop_suite(process)


def test_the_planner_latches_the_urdf(harness, ur5_cell):
    received: list[str] = []
    subscription = harness.node.create_subscription(
        String, "robot_description", lambda msg: received.append(msg.data), LATCHED)
    try:
        wait_until(lambda: received, what="robot_description")
    finally:
        harness.destroy(subscription)
    assert '<robot name="ur5"' in received[0] and "shoulder_lift_joint" in received[0]


def test_plans_and_joint_states_are_in_the_urdfs_joints(harness, ur5_cell):
    config, model, tool = described("ur5")
    client = harness.node.create_client(PlanThrow, "plan_throw")
    states: list[JointState] = []
    lock = threading.Lock()

    def heard(msg: JointState) -> None:
        with lock:
            states.append(msg)

    subscription = harness.node.create_subscription(JointState, "joint_states", heard, 10)
    try:
        response = harness.call(client, PlanThrow.Request(landing_x=TARGET))
        assert response.success, response.message
        plan = response.plan
        assert list(plan.trajectory.joint_names) == list(config.arm.joint_names)
        # the servo its figures are the closed loop's, for the user's controller
        assert tuple(plan.controller_kp) == config.arm.servo.kp
        assert tuple(plan.controller_kd) == config.arm.servo.kd
        assert plan.controller_rate == config.arm.servo.rate
        start = np.array(plan.trajectory.points[0].positions)
        np.testing.assert_allclose(tool_state(model, tool, start)[0],
                                   config.task.start_position, atol=1e-9)
        wait_until(lambda: states, what="a joint state")  # the resting state, matched
        with lock:
            state = states[-1]
        assert list(state.name) == list(config.arm.joint_names)
        np.testing.assert_allclose(state.position, start, atol=1e-9)  # at rest at the start
    finally:
        harness.destroy(client, subscription)


def test_a_campaign_through_the_simulator_lands_as_the_batch_does(harness, ur5_cell):
    config, _, _ = described("ur5")
    client = action_client(harness, RunMonteCarlo, "run_monte_carlo")
    goal = RunMonteCarlo.Goal(landing_x=[TARGET], trials=TRIALS, initial_angle_std=0.005,
                              coulomb_friction=[0.0, 1.0], seed=5, mode="simulator")
    _, result = harness.run_action(client, goal, timeout=4 * DEADLINE)
    assert result.statistics.complete, result.statistics.message
    plan = plan_throw(config.arm, config.task.aimed_at(TARGET), config.planner,
                      config.uncertainty)
    batch = run_monte_carlo(config.arm, TorqueProgram.of_plan(plan),
                            draw_perturbations(TRIALS, 0.005, (0.0, 1.0), 5),
                            config.substeps, config.task.landing_height,
                            torque_limits=config.drive_limits)
    np.testing.assert_allclose(result.landings, batch.landings, atol=1e-6)


def test_a_gain_sweep_is_a_campaign(harness, ur5_cell):
    """The same cell plans and throws open loop (gain_scale 0) and under half its gains:
    the simulator runs each campaign's servo (its landings are the batch's under it), and
    the feedback narrows the spread."""
    config, _, _ = described("ur5")
    client = action_client(harness, RunMonteCarlo, "run_monte_carlo")
    stds = {}
    for scale in (0.0, 0.5):
        goal = RunMonteCarlo.Goal(landing_x=[TARGET], trials=TRIALS, initial_angle_std=0.005,
                                  coulomb_friction=[0.0, 1.0], seed=6, mode="simulator",
                                  gain_scale=[scale])
        _, result = harness.run_action(client, goal, timeout=4 * DEADLINE)
        assert result.statistics.complete, result.statistics.message
        arm = replace(config.arm, servo=config.arm.servo.scaled(scale))
        plan = plan_throw(arm, config.task.aimed_at(TARGET), config.planner,
                          config.uncertainty)
        batch = run_monte_carlo(arm, TorqueProgram.of_plan(plan),
                                draw_perturbations(TRIALS, 0.005, (0.0, 1.0), 6),
                                config.substeps, config.task.landing_height,
                                torque_limits=config.drive_limits)
        np.testing.assert_allclose(result.landings, batch.landings, atol=1e-6)
        stds[scale] = result.statistics.landing_std
    assert stds[0.5] < 0.2 * stds[0.0]
    goal = RunMonteCarlo.Goal(landing_x=[TARGET], trials=2, mode="batch", gain_scale=[-1.0])
    _, result = harness.run_action(client, goal)
    assert "gain_scale must be finite and non-negative" in result.statistics.message


def test_a_throw_goal_runs_its_own_gains(harness, ur5_cell):
    """A plan's trajectory thrown from a start 0.01 rad off: under the plan's servo it
    lands near the target, with the goal's zero gains (open loop) far off; a goal's
    trajectory without velocities is refused by a pd simulator, with the reason."""
    plan_client = harness.node.create_client(PlanThrow, "plan_throw")
    throw_client = action_client(harness, ExecuteThrow, "/simulator_node/execute_throw")
    try:
        response = harness.call(plan_client, PlanThrow.Request(landing_x=TARGET))
        assert response.success, response.message
        plan = response.plan
        misses = {}
        for name, gains in (("plan", {"controller_kp": plan.controller_kp,
                                      "controller_kd": plan.controller_kd}),
                            ("open", {"controller_kp": [0.0] * 3, "controller_kd": [0.0] * 3})):
            _, result = harness.run_action(throw_client, ExecuteThrow.Goal(
                trajectory=plan.trajectory, release_time=plan.release.time,
                initial_offset=[0.01, -0.01, 0.01], **gains), timeout=2 * DEADLINE)
            assert result.landing.success, result.landing.message
            misses[name] = abs(result.landing.landing_x - TARGET)
        assert misses["plan"] < 0.002 and misses["open"] > 10 * misses["plan"]
        for point in plan.trajectory.points:
            point.velocities = []
        _, result = harness.run_action(throw_client, ExecuteThrow.Goal(
            trajectory=plan.trajectory, release_time=plan.release.time))
        assert not result.landing.success
        assert "needs the plan's joint positions and velocities" in result.landing.message
    finally:
        harness.destroy(plan_client)
