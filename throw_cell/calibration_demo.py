"""The demo's "Calibration": a cell whose arm is not its model learns it and re-plans.

Through the running suite: a true arm drawn at three times the budget's default stds
(plant.* on the simulators, which the planner does not know); the nominal plan thrown
(landing bias and std); 20 recorded throws (four excitations, which reverse every joint,
and sixteen of the planner's own throws, which reach its speeds); the Monte-Carlo node's
identify action on their bag; its parameters set on the planner and the Monte-Carlo
node; the re-planned throw thrown. In-process afterwards: the plan's uncertainty budget
before (the prior stds) and after (the posterior ones).

Why both kinds of throw: a throw moves each joint one way, so its Coulomb friction is a
constant that its torque offset cannot be told from (a Panda re-planned from throws
alone missed by 50-70 mm where two joints never reversed); the excitation's swings
separate them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from rclpy.parameter import parameter_value_to_python

from throw_cell.client import SuiteClient
from throw_cell.messages import compact_torques
from throw_cell.params import CellConfig, build_config, plant_parameters, resolve
from throw_interfaces.action import ExecuteThrow
from throw_interfaces.srv import PlanThrow
from throw_planner.model.identification import identifiable_truth
from throw_planner.motion.excitation import excitation_motion
from throw_planner.search.planner import plan_throw
from throw_sim.plant import TorqueProgram
from throw_sim.plant_error import draw_plant_error

TARGET = 5.0  # [m]
EXCITATIONS = ((1.0, 0.4), (1.0, 0.4), (1.5, 0.4), (1.5, 0.4))  # (duration [s], amplitude [rad])
THROW_TARGETS = (3.0, 4.0, 6.0, 7.0)  # [m], four throws each
START_OFFSET_STD = 0.005  # [rad] of each recorded throw's start


def run_calibration(client: SuiteClient, config: CellConfig, values: dict,
                    simulators: list[str], bag_path: Path, seed: int, campaign,
                    steps) -> dict:
    """The section through the suite (see the module); `values` the user's parameter
    values (the prior), `campaign(label, goal fields)` a campaign's data (a step of
    `steps`, which numbers the recording and identification too)."""
    plant = draw_plant_error(config.arm, config.uncertainty.source_stds(), seed)
    for name in simulators:
        client.set_parameters(name, plant_parameters(plant))
    goal = {"landing_x": [TARGET], "flight": "free", "objective": "initial_angle",
            "initial_angle_std": START_OFFSET_STD}
    before = campaign(f"calibration: the nominal plan on the true arm (seed {seed})", goal)
    steps.begin(f"calibration: {len(EXCITATIONS)} excitations and "
                f"{4 * len(THROW_TARGETS)} throws recorded, identified, set on the planner")
    bag = client.start_recording(str(bag_path))
    rng = np.random.default_rng([seed, 1])
    for goal_fields in excitation_goals(config) + throw_goals(client):
        client.throw(ExecuteThrow.Goal(
            **goal_fields, initial_offset=rng.normal(0.0, START_OFFSET_STD, 3).tolist()))
    client.stop_recording()
    identified = client.identify([bag])
    parameters = {p.name: parameter_value_to_python(p.value) for p in identified.parameters}
    for node in ("planner_node", "monte_carlo_node"):
        client.set_parameters(node, parameters)
    steps.end(f"({identified.throws} throws, {identified.samples} samples)")
    after = campaign("calibration: the re-planned throw on the true arm", goal)
    errors = {**plant.errors, **{f"coulomb_friction_{j + 1}": mu
                                 for j, mu in enumerate(plant.coulomb_friction)}}
    truth = {**identifiable_truth(config.arm, errors),
             "release_delay": errors.get("release_delay", 0.0),
             "release_delay_jitter": plant.release_delay_jitter}
    return {"seed": seed, "target": TARGET, "bag": bag, "throws": identified.throws,
            "samples": identified.samples, "one_way": list(identified.one_way),
            "parameters": [{"name": name, "value": value, "std": std, "low": low,
                            "high": high, "truth": truth[name]}
                           for name, value, std, low, high in zip(
                               identified.names, identified.values, identified.stds,
                               identified.interval_low, identified.interval_high,
                               strict=True)],
            "identified_parameters": parameters, "before": before, "after": after,
            "budgets": budgets(config, values, parameters)}


def excitation_goals(config: CellConfig) -> list[dict]:
    """ExecuteThrow fields of each excitation (compact efforts, released at the end)."""
    goals = []
    for duration, amplitude in EXCITATIONS:
        motion = excitation_motion(config.arm, config.task, duration,
                                   config.planner.sample_time, amplitude,
                                   np.asarray(config.planner.torque_limits))
        program = TorqueProgram.of_samples(motion.time_step, motion.theta, motion.theta_dot,
                                       motion.torque)
        goals.append(compact_torques(program.in_joint_values(config.arm)))
    return goals


def throw_goals(client: SuiteClient) -> list[dict]:
    """ExecuteThrow fields of the planner's own throws, four at each of THROW_TARGETS."""
    goals = []
    for target in THROW_TARGETS:
        response = client.plan(PlanThrow.Request(landing_x=target, flight="free",
                                                 objective="initial_angle"))
        if not response.success:
            raise RuntimeError(f"plan_throw failed for {target} m: {response.message}")
        plan = response.plan
        goals += [{"trajectory": plan.trajectory, "release_time": plan.release.time}] * 4
    return goals


def budgets(config: CellConfig, values: dict, identified: dict) -> dict:
    """The 5 m plan's uncertainty budget on the model with the prior stds, and on the
    identified arm with the posterior ones (free flight, initial_angle)."""
    out = {}
    for name, config_values in (("before (prior stds)", values),
                                ("after (posterior stds)", {**values, **identified})):
        cell = build_config(resolve(config_values))
        planner = dataclasses.replace(cell.planner, flight="free")
        plan = plan_throw(cell.arm, cell.task.aimed_at(TARGET), planner, cell.uncertainty,
                          "initial_angle")
        out[name] = {"rows": plan.budget.rows(), "landing_std": plan.budget.landing_std,
                     "release_x": plan.release_x,
                     "peak_torque": plan.summary()["peak_torque"]}
    return out
