"""A cell whose arm is not its model: `throw-cell up --params-file config/throw_cell.yaml
--params-file plant.yaml`, as a user emulates a real robot, then identified from its bags.

The simulators throw on the arm of plant.* (the planner does not know it): a campaign
through them lands where the in-process batch on that arm does. Recorded campaigns at
three targets are bags that `throw-cell identify` turns into the arm's parameters, whose
intervals hold the truth, and into a parameter file the suite loads after its own; the
Monte-Carlo node's identify action does the same for a running cell, whose planner then
re-plans onto the target.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from action_msgs.msg import GoalStatus
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_harness import (
    CONFIG,
    DEADLINE,
    action_client,
    start_suite,
    stop_suite,
    wait_for_ready,
    wait_until,
)

from throw_cell.params import load_config, read_params_file
from throw_interfaces.action import ExecuteThrow, Identify, RunMonteCarlo
from throw_interfaces.srv import PlanThrow
from throw_planner.model.identification import MODEL_PARAMETERS, identifiable_truth
from throw_planner.search.planner import plan_throw
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram

pytestmark = pytest.mark.dds

TARGETS = (3.0, 5.0, 7.0)  # [m]
TRIALS = 7  # per target: 21 recorded throws
PLANT = {"link_mass_offset": [0.03, -0.025, 0.02], "viscous_friction_offset": [0.2, -0.3, 0.25],
         "torque_gain": [0.02, -0.03, 0.025], "torque_offset": [0.1, -0.1, 0.05],
         "coulomb_friction": [0.4, 0.3, 0.2], "release_delay": 0.0005}


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """The shipped cell on an arm off its model, outputs in a folder of the test's own."""
    workdir = tmp_path_factory.mktemp("calibration_cell")
    plant = workdir / "plant.yaml"
    plant.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"plant": PLANT}},
        "monte_carlo_node": {"ros__parameters": {"output_dir": str(workdir / "mc")}},
        "recorder_node": {"ros__parameters": {"output_dir": str(workdir / "bags")}}}))
    log = workdir / "up.log"
    process = start_suite(CONFIG, 1, log, "--params-file", str(plant))
    try:
        wait_for_ready(log, ("planner_node", "simulator_node", "monte_carlo_node",
                             "recorder_node"))
        yield load_config([CONFIG, plant]), workdir
    finally:
        stop_suite(process)


@pytest.fixture(scope="module")
def campaigns(harness, cell):
    """A recorded campaign through the simulator at each target: (result, target)."""
    client = action_client(harness, RunMonteCarlo, "run_monte_carlo")
    results = []
    for seed, target in enumerate(TARGETS):
        goal = RunMonteCarlo.Goal(landing_x=[target], trials=TRIALS, initial_angle_std=0.005,
                                  seed=seed, mode="simulator", record=True)
        _, result = harness.run_action(client, goal, timeout=4 * DEADLINE)
        assert result.statistics.complete, result.statistics.message
        assert result.bag_complete, result.bag_message
        results.append((result, target))
    return results


def test_the_simulators_throw_the_arm_of_plant_parameters(cell, campaigns):
    config, _ = cell
    assert not config.plant.nominal
    for seed, (result, target) in enumerate(campaigns):
        plan = plan_throw(config.arm, config.task.aimed_at(target), config.planner,
                          config.uncertainty)
        perturbations = draw_perturbations(TRIALS, 0.005, 0.0, seed)
        program = TorqueProgram.of_plan(plan)
        true = run_monte_carlo(config.arm, program, perturbations, config.substeps,
                               plan.flight.landing_height, config.plant)
        np.testing.assert_allclose(result.landings, true.landings, atol=1e-6)
        model = run_monte_carlo(config.arm, program, perturbations, config.substeps,
                                plan.flight.landing_height)
        assert np.all(np.abs(model.landings - true.landings) > 0.01)  # an arm of its own


def test_identify_finds_the_arm_in_the_bags(cell, campaigns):
    """The model's parameters (masses, payload, viscous frictions) from 21 recorded
    throws: each interval holds the truth (in units of joint 1's actuator); the file
    written loads after the cell's and carries them."""
    config, workdir = cell
    out = workdir / "identified.yaml"
    bags = [result.bag_path for result, _ in campaigns]
    finished = subprocess.run([str(Path(sys.executable).parent / "throw-cell"), "identify",
                               *bags, "--out", str(out), "--json"], capture_output=True,
                              text=True, timeout=4 * DEADLINE)
    assert finished.returncode == 0, finished.stderr
    summary = json.loads(finished.stdout)
    assert summary["throws"] == len(TARGETS) * TRIALS
    errors = {**config.plant.errors, **{f"coulomb_friction_{j + 1}": mu for j, mu in
                                        enumerate(config.plant.coulomb_friction)}}
    truth = identifiable_truth(config.arm, errors)
    found = {row["name"]: row for row in summary["parameters"]}
    for name in MODEL_PARAMETERS:
        low, high = found[name]["interval_95"]
        assert low <= truth[name] <= high, (name, found[name], truth[name])
    delay = found["release_delay"]  # the ball's first point against the landing's plan
    assert delay["value"] == pytest.approx(PLANT["release_delay"], abs=1e-8)
    assert found["release_delay_jitter"]["value"] < 1e-8
    identified = load_config([CONFIG, out])
    assert identified.uncertainty.release_delay_std == pytest.approx(PLANT["release_delay"],
                                                                     abs=1e-8)
    np.testing.assert_allclose(identified.arm.link_masses,
                               [found[f"link_mass_{j + 1}"]["value"] for j in range(3)],
                               atol=1e-8)
    assert identified.uncertainty.link_mass_std == pytest.approx(
        [found[f"link_mass_{j + 1}"]["std"] for j in range(3)], abs=1e-8)
    assert identified.plant.nominal  # the file sets the model, not the emulated arm


def planned_landing(harness, target: float) -> float:
    """Where the planner's throw for the target lands when the simulator throws it as
    planned (no perturbation of the goal's own)."""
    plan_client = harness.node.create_client(PlanThrow, "plan_throw")
    throw_client = action_client(harness, ExecuteThrow, "/simulator_node/execute_throw")
    try:
        response = harness.call(plan_client, PlanThrow.Request(landing_x=target))
        assert response.success, response.message
        plan = response.plan
        _, result = harness.run_action(throw_client, ExecuteThrow.Goal(
            trajectory=plan.trajectory, release_time=plan.release.time), timeout=2 * DEADLINE)
        assert result.landing.success, result.landing.message
        return result.landing.landing_x
    finally:
        harness.destroy(plan_client)


def test_the_identify_action_lets_the_running_planner_replan(harness, cell, campaigns):
    """The Monte-Carlo node's identify action on the recorded bags; its parameters set on
    the running planner; the planner's next 5 m throw lands within 5 mm where the
    model's landed decimetres short."""
    client = action_client(harness, Identify, "identify")
    feedback: list = []
    status, result = harness.run_action(
        client, Identify.Goal(bag_paths=[r.bag_path for r, _ in campaigns]),
        timeout=4 * DEADLINE, feedback=lambda message: feedback.append(message.feedback))
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    assert result.throws == len(TARGETS) * TRIALS
    assert feedback and feedback[-1].bags_read == feedback[-1].bags_total == len(TARGETS)
    before = planned_landing(harness, 5.0)
    setter = harness.node.create_client(SetParameters, "/planner_node/set_parameters")
    shipped = read_params_file(CONFIG)
    try:
        answer = harness.call(setter, SetParameters.Request(parameters=result.parameters))
        assert all(r.successful for r in answer.results), [r.reason for r in answer.results]
        after = planned_landing(harness, 5.0)
    finally:  # the planner's model back as it was, for the tests after this one
        harness.call(setter, SetParameters.Request(parameters=[
            Parameter(p.name, value=shipped[p.name]).to_parameter_msg()
            for p in result.parameters]))
        harness.destroy(setter)
    assert abs(before - 5.0) > 0.1
    assert abs(after - 5.0) < 0.005, (before, after)


def test_an_identify_goal_without_bags_it_can_read_is_refused(harness, cell):
    client = action_client(harness, Identify, "identify")
    status, result = harness.run_action(client, Identify.Goal(bag_paths=["/no/such/bag"]))
    assert status == GoalStatus.STATUS_ABORTED and not result.success
    assert "cannot read bag /no/such/bag" in result.message
    status, result = harness.run_action(client, Identify.Goal())
    assert not result.success and "no recorded throws" in result.message


def test_aiming_from_the_landings_brings_the_mean_error_inside_the_std(harness, cell):
    """aim.from_landings on the planner and the Monte-Carlo node: the first campaign at a
    new target lands decimetres off (the model's arm is not the true one); the second,
    aimed at the target less that mean error, lands within its own std; the planner,
    which heard both campaigns' statistics, aims the same way."""
    client = action_client(harness, RunMonteCarlo, "run_monte_carlo")
    setters = {node: harness.node.create_client(SetParameters, f"/{node}/set_parameters")
               for node in ("planner_node", "monte_carlo_node")}
    plan_client = harness.node.create_client(PlanThrow, "plan_throw")

    def aim(enabled: bool) -> None:
        for setter in setters.values():
            answer = harness.call(setter, SetParameters.Request(parameters=[
                Parameter("aim.from_landings", value=enabled).to_parameter_msg()]))
            assert answer.results[0].successful, answer.results[0].reason

    try:
        aim(True)
        found = []
        for seed in (11, 12):
            _, result = harness.run_action(client, RunMonteCarlo.Goal(
                landing_x=[6.0], trials=10, initial_angle_std=0.005, seed=seed,
                mode="simulator"), timeout=4 * DEADLINE)
            statistics = result.statistics
            assert statistics.complete, statistics.message
            assert statistics.target_x == 6.0
            found.append(statistics)
        first, second = found
        assert abs(first.landing_mean - 6.0) > 0.05 and first.aimed_x == 6.0
        assert second.aimed_x == pytest.approx(6.0 - (first.landing_mean - 6.0), abs=1e-9)
        assert abs(second.landing_mean - 6.0) < second.landing_std
        responses = []

        def heard_both() -> bool:
            responses.append(harness.call(plan_client, PlanThrow.Request(landing_x=6.0,
                                                                         compact=True)))
            return responses[-1].plan.aim_throws == 20

        wait_until(heard_both, what="the planner aimed from both campaigns")
        plan = responses[-1].plan
        errors = [s.landing_mean - s.aimed_x for s in found]
        assert plan.landing_x == 6.0
        assert plan.aim_correction == pytest.approx(-np.mean(errors), abs=1e-9)
    finally:
        aim(False)
        harness.destroy(plan_client, *setters.values())
