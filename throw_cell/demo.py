"""`throw-cell demo`: the paper's Sections V-VI end to end through the cell.

Brings the suite up on a ROS domain of its own, drives it as any ROS client would
(plan_throw, execute_throw, run_monte_carlo), records the campaigns, shuts the suite
down (also on Ctrl-C), and writes a report folder that never overwrites an earlier one.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import TextIO

import numpy as np
import yaml

from throw_cell.bringup import (
    simulator_names,
    start,
    stop,
    suite_commands,
)
from throw_cell.calibration_demo import run_calibration
from throw_cell.client import ProgressBar, SuiteClient, monte_carlo_summary
from throw_cell.messages import seconds
from throw_cell.params import CellConfig, default_params_file, load_config, read_params_file
from throw_cell.plan_tables import default_cache_dir
from throw_cell.real_arms import floor_cost, real_arms
from throw_cell.report import write_report
from throw_cell.robustness_map import FULL, MapLayout, robustness_map
from throw_interfaces.action import ExecuteThrow, RunMonteCarlo
from throw_interfaces.srv import PlanThrow
from throw_planner.model.perturbation import PER_JOINT_SOURCES
from throw_planner.search.plan_table import TableRange
from throw_planner.search.planner import plan_throw
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES, Uncertainty
from throw_sim.model_trials import plant_sensitivity
from throw_sim.montecarlo import campaign_summary, draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram

FIXED_RELEASES = ("0.264", "0.180", "0.284", "0.330", "0.20", "0.40")
FRICTION_POINTS = (("optimal (x_r = 0.284)", 0.284), ("non-optimal (x_r = 0.330)", 0.330))
SIGMA = 0.005
DEMO_BALL_RATE = 20.0  # [Hz]
PAPER_OPTIMUM = 0.264  # [m], Table II
CALIBRATION_SEED = 1000  # the true arm's seed: montecarlo.seed + this (printed)
CALIBRATION_TRIALS = 200  # each of its two campaigns' (fewer with --trials)
FREE_TORQUE_LIMITS = (100.0, 100.0, 20.0)  # [Nm] of the free flights when none are set


def run_folder(out: Path | None) -> Path:
    """A new folder: results/<timestamp>/ by default; never an existing one."""
    base = out or Path("results") / datetime.now().strftime("%Y%m%d-%H%M%S")
    folder, k = base, 1
    while folder.exists() and any(folder.iterdir()):
        k += 1
        folder = base.with_name(f"{base.name}-{k}")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def suite_params(params_file: Path, folder: Path, simulators: int) -> Path:
    """The user's parameter file, with the campaign and bag folders inside the run, in
    the paper's mode (fixed flight, no torque limits), with its two uncertainty sources
    only and without the planner's plan table."""
    document = yaml.safe_load(params_file.read_text())
    for node, output in (("monte_carlo_node", "campaigns"), ("recorder_node", "bags")):
        section = document.setdefault(node, {}).setdefault("ros__parameters", {})
        section["output_dir"] = str(folder / output)
    # The demo's free plans are its own targets; the robustness map builds its tables.
    document.setdefault("planner_node", {}).setdefault("ros__parameters", {})[
        "plan_table"] = False
    # The paper's reproduction weighs its two sources only: the other model sources'
    # stds are 0 here (they would move the combined objective's optimum). The
    # Monte-Carlo node keeps them for the all-source campaign (its other campaigns throw
    # fixed release points and draw the paper's two only); its section comes last,
    # after "/**", so that it wins.
    shared = document.setdefault("/**", {}).setdefault("ros__parameters", {})
    # and in its own mode: the task's parabola, no torque limits (as the paper)
    shared.setdefault("planner", {}).update(flight="fixed", torque_limits=[0.0, 0.0, 0.0])
    uncertainty = shared.setdefault("uncertainty", {})
    for kind in PER_JOINT_SOURCES:
        uncertainty[f"{kind}_std"] = [0.0, 0.0, 0.0]
    uncertainty["payload_mass_std"] = 0.0
    uncertainty["release_delay_std"] = 0.0
    model = demo_uncertainty(load_config(params_file))
    monte_carlo = document.pop("monte_carlo_node", {})
    section = monte_carlo.setdefault("ros__parameters", {})
    section.setdefault("uncertainty", {}).update(
        {name: list(value) if isinstance(value, tuple) else value
         for name, value in dataclasses.asdict(model).items()
         if name not in ("initial_angle_std", "coulomb_friction")})
    document["monte_carlo_node"] = monte_carlo
    # The report draws flights from release states; 20 ball positions per simulated
    # second keep the recorded flights smooth for a viewer at half the traffic. Extra
    # simulators read a section under their own name.
    simulator = dict(document.get("simulator_node", {}).get("ros__parameters", {}),
                     ball_rate=DEMO_BALL_RATE)
    for name in simulator_names(simulators):
        document[name] = {"ros__parameters": dict(simulator)}
    path = folder / "params.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def demo_uncertainty(config: CellConfig) -> Uncertainty:
    """The user's stds of every source; a massless ball has no payload to be off."""
    if config.arm.payload_mass > 0:
        return config.uncertainty
    return dataclasses.replace(config.uncertainty, payload_mass_std=0.0)


def free_limits(config: CellConfig) -> tuple[float, float, float]:
    """The user's torque limits for the free flights, or FREE_TORQUE_LIMITS without any."""
    limits = config.planner.torque_limits
    return tuple(limits) if any(limits) else FREE_TORQUE_LIMITS


def model_uncertainty_data(config: CellConfig, trials: int) -> dict:
    """Every model source, in-process: the budgets of the paper's optimum and of two
    free-flight optima, the paper optimum's sensitivities against the plant's central
    differences, and all-source batch campaigns of the free-flight optima."""
    uncertainty = demo_uncertainty(config)
    limits = free_limits(config)
    fixed = dataclasses.replace(config.planner, flight="fixed", torque_limits=(0.0,) * 3)
    free = dataclasses.replace(config.planner, flight="free", torque_limits=limits)
    plans = {
        "paper optimum": plan_throw(config.arm, config.task, fixed, uncertainty,
                                    release_x=PAPER_OPTIMUM),
        "free flight, initial_angle": plan_throw(config.arm, config.task, free, uncertainty,
                                                 "initial_angle"),
        "free flight, combined (every source)": plan_throw(config.arm, config.task, free,
                                                           uncertainty, "combined"),
    }
    paper = plans["paper optimum"]
    program = TorqueProgram.of_plan(paper)
    budget = {row["source"]: row for row in paper.budget.rows()}
    differences = [{"source": source, "linearized": budget[source]["sensitivity"],
                    "plant": plant_sensitivity(config.arm, program, source)}
                   for source in MODEL_SOURCES]
    perturbations = draw_perturbations(trials, uncertainty.initial_angle_std, 0.0,
                                       config.seed, uncertainty)
    campaigns = {}
    for name in list(plans)[1:]:
        plan = plans[name]
        result = run_monte_carlo(config.arm, TorqueProgram.of_plan(plan), perturbations,
                                 config.substeps, plan.flight.landing_height,
                                 torque_limits=config.drive_limits)
        campaigns[name] = campaign_summary(plan, result, plan.flight.landing_x, config.arm,
                                           config.drive_limits)
    return {"stds": uncertainty.source_stds(), "torque_limits": list(limits),
            "budgets": {name: {"rows": plan.budget.rows(),
                               "landing_std": plan.budget.landing_std,
                               "release_x": plan.release_x,
                               "peak_torque": plan.summary()["peak_torque"]}
                        for name, plan in plans.items()},
            "differences": differences, "campaigns": campaigns}


def plan_data(plan) -> dict:
    """A plan's numbers for the report: the motion to the release, then its follow-through."""
    times = [seconds(p.time_from_start) for p in plan.trajectory.points]
    release = next(k for k, t in enumerate(times) if t >= plan.release.time - 1e-6) + 1
    points, braking = plan.trajectory.points[:release], plan.trajectory.points[release:]
    return {
        "objective": plan.objective,
        "release": {"position": [plan.release.position.x, plan.release.position.y],
                    "velocity": [plan.release.velocity.x, plan.release.velocity.y],
                    "time": plan.release.time},
        "initial_angle_index": plan.initial_angle_index,
        "coulomb_sensitivity": plan.coulomb_sensitivity, "coulomb_index": plan.coulomb_index,
        "predicted_landing_std": plan.predicted_landing_std,
        "peak_torque": list(plan.peak_torque), "flight": plan.flight,
        "planning_time": seconds(plan.planning_time),
        "time": [seconds(p.time_from_start) for p in points],
        "positions": [list(p.positions) for p in points],
        "effort": [list(p.effort) for p in points],
        "follow_through": {"time": times[release:], "effort": [list(p.effort) for p in braking]},
        "sweep": {"release_x": list(plan.sweep_release_x),
                  "initial_angle_index": list(plan.sweep_initial_angle_index),
                  "coulomb_sensitivity": list(plan.sweep_coulomb_sensitivity)},
    }


def campaign_data(result) -> dict:
    """The campaign's statistics, landings and per-trial release states (trials.csv)."""
    trials = []
    with open(Path(result.output_dir) / "trials.csv") as stream:
        for line in csv.DictReader(stream):
            trials.append({"trial": int(line["trial"]),
                           "release_position": [float(line["release_x"]),
                                                float(line["release_y"])],
                           "release_velocity": [float(line["release_vx"]),
                                                float(line["release_vy"])]})
    return {**monte_carlo_summary(result), "landings": list(result.landings),
            "trials": trials}


class Steps:
    """Numbered progress lines, with the elapsed time of each step."""

    def __init__(self, total: int, stream: TextIO) -> None:
        self.total, self.stream, self.done = total, stream, 0
        self.began = self.started = time.monotonic()

    def elapsed(self) -> float:
        """Seconds since the first step began [s]."""
        return time.monotonic() - self.began

    def begin(self, text: str) -> None:
        self.done += 1
        self.started = time.monotonic()
        self.stream.write(f"[{self.done}/{self.total}] {text}\n")
        self.stream.flush()

    def end(self, text: str = "") -> None:
        self.stream.write(f"      done in {time.monotonic() - self.started:.1f} s {text}\n")
        self.stream.flush()


def run_demo(out: Path | None, trials: int, params_file: Path, simulators: int = 2,
             stream: TextIO = sys.stderr, layout: MapLayout = FULL) -> Path:
    """Run the experiment through a fresh suite; the folder of the report (its
    robustness map over `layout`'s targets)."""
    config = load_config(params_file)
    folder = run_folder(out)
    nodes = suite_commands(suite_params(params_file, folder, simulators), simulators)
    steps = Steps(16, stream)
    stream.write(f"throw-cell demo: {folder} (ROS domain {os.environ['ROS_DOMAIN_ID']})\n")
    steps.begin(f"bringing the suite up ({len(nodes)} nodes, log in suite.log)")
    with open(folder / "suite.log", "w") as log:
        start(nodes, log)
        try:
            with SuiteClient(timeout=60) as client:
                steps.end()
                target = config.task.landing_x

                def plan(**fields) -> dict:
                    response = client.plan(PlanThrow.Request(landing_x=target, **fields))
                    if not response.success:
                        raise RuntimeError(f"plan_throw failed: {response.message}")
                    return plan_data(response.plan)

                steps.begin("planning: the three objectives and six fixed release points")
                plans = {name: plan(objective=name)
                         for name in ("initial_angle", "coulomb", "combined")}
                plans.update({f"fixed_{x}": plan(release_x=[float(x)])
                              for x in FIXED_RELEASES})
                steps.end()

                def campaign(label: str, record: bool, count: int = trials,
                             **fields) -> dict:
                    steps.begin(f"Monte-Carlo {label}: {count} trials through the simulators")
                    progress = ProgressBar(count, stream)
                    goal = RunMonteCarlo.Goal(trials=count, seed=config.seed,
                                              mode="simulator", record=record, **fields)
                    result = client.monte_carlo(goal, progress.update)
                    progress.close()
                    if not result.statistics.complete:
                        raise RuntimeError(f"campaign {label} incomplete: "
                                           f"{result.statistics.message}")
                    if record and not result.bag_complete:
                        raise RuntimeError(f"campaign {label}'s {result.bag_message}")
                    steps.end(f"(std {result.statistics.landing_std:.4f} m)")
                    return campaign_data(result)

                campaigns = {
                    "optimal": campaign("optimal x_r = 0.264", True, release_x=[0.264],
                                        initial_angle_std=SIGMA),
                    "non_optimal": campaign("non-optimal x_r = 0.180", True,
                                            release_x=[0.180], initial_angle_std=SIGMA),
                    # the planner's combined optimum (the paper's two sources): the
                    # Monte-Carlo node's own would weigh every model source
                    "combined": campaign("combined objective, mu_c uniform in [0, 1]", False,
                                         release_x=[plans["combined"]["release"]["position"][0]],
                                         initial_angle_std=SIGMA,
                                         coulomb_friction=[0.0, 1.0]),
                    "every_source": campaign(
                        f"every model source at x_r = {PAPER_OPTIMUM}", False,
                        release_x=[PAPER_OPTIMUM], initial_angle_std=SIGMA,
                        model_sources=True),
                }
                steps.begin("Coulomb friction 0 ... 1 at x_r = 0.284 and 0.330 (22 throws)")
                friction = {}
                for name, x in FRICTION_POINTS:
                    thrown = client.plan(PlanThrow.Request(landing_x=target, release_x=[x])).plan
                    throws = []
                    for mu in np.linspace(0.0, 1.0, 11):
                        landing = client.throw(ExecuteThrow.Goal(
                            trajectory=thrown.trajectory, release_time=thrown.release.time,
                            coulomb_friction=float(mu))).landing
                        throws.append({"coulomb_friction": float(mu),
                                       "landing_x": landing.landing_x,
                                       "release": {"position": [landing.release_position.x,
                                                                landing.release_position.y],
                                                   "velocity": [landing.release_velocity.x,
                                                                landing.release_velocity.y]}})
                    friction[name] = throws
                steps.end()
                steps.begin("beyond the paper: the planner chooses the flight "
                            f"(initial_angle within {list(free_limits(config))} Nm)")
                # the paper's part is over: the free flight needs torque limits
                limits = {"planner.torque_limits": [float(t) for t in free_limits(config)]}
                for node in ("planner_node", "monte_carlo_node"):
                    client.set_parameters(node, limits)
                free = plan(flight="free", objective="initial_angle")
                steps.end(f"(planned in {free['planning_time']:.2f} s)")
                campaigns["free_flight"] = campaign(
                    "free flight, initial_angle", False, flight="free",
                    objective="initial_angle", initial_angle_std=SIGMA)
                plans["free_flight"] = free

                def calibration_campaign(label: str, fields: dict) -> dict:
                    return campaign(label, False, min(trials, CALIBRATION_TRIALS), **fields)

                calibration = run_calibration(
                    client, config, {**read_params_file(params_file), **limits},
                    simulator_names(simulators), folder / "bags" / "calibration",
                    config.seed + CALIBRATION_SEED, calibration_campaign, steps)
        finally:
            stop(nodes)
    steps.begin(f"every model source in-process: budgets, finite differences, {trials} "
                "trials of two free-flight optima")
    model = model_uncertainty_data(config, trials)
    steps.end()
    cache_dir = default_cache_dir()
    points = sum(len(TableRange(row, layout.step).targets) for _, row in layout.rows)
    steps.begin(f"robustness map: {points * len(layout.limits)} free-flight plans (combined; "
                f"plan tables in {cache_dir}), {trials} batch trials each")
    def say(line: str) -> None:
        stream.write(f"      {line}\n")

    robustness = robustness_map(config, layout, trials, cache_dir, say, say)
    steps.end()
    steps.begin(f"real arms: the UR5 and the Panda from their URDFs, {trials} batch trials "
                "a target; the paper's arm with and without the floor")
    quick = layout is not FULL
    arms = real_arms(default_params_file().parent, trials, config.seed, quick)
    cost = floor_cost(config, quick)
    steps.end()
    steps.begin("writing the report: figures, summary.json, report.md")
    write_report(folder, {"gravity": config.arm.gravity, "target": target,
                          "link_lengths": list(config.arm.link_lengths), "plans": plans,
                          "campaigns": campaigns, "friction": friction, "trials": trials,
                          "model": model, "robustness": robustness, "real_arms": arms,
                          "floor_cost": cost, "calibration": calibration})
    steps.end()
    stream.write(f"report: {folder / 'report.md'} (the run took {steps.elapsed():.0f} s)\n")
    return folder
