"""The report's "Real arms" section, free of ROS: the shipped UR5 and Panda configs
planned over the targets their limits reach and thrown in batch Monte-Carlo campaigns
(theta(0) ~ N(0, sigma^2) per joint and mu_c uniform in [0, mu_c], both the config's
uncertainty.*), and what the floor costs the paper's arm."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from throw_cell.params import CellConfig, load_config
from throw_planner.motion.limits import VELOCITY_RESERVE
from throw_planner.search.free_flight import (
    COARSE_SAMPLE_TIME,
    coarse_grid,
    evaluate_flights,
    search_box,
)
from throw_planner.search.planner import PlanningError, ThrowPlan, plan_throw
from throw_planner.sensitivity.uncertainty import Uncertainty
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo, std_interval
from throw_sim.plant import TorqueProgram
from throw_sim.prediction import landing_prediction

ROBOTS = ("ur5", "panda")
# a floor row and a bin row of targets [m]; each row's last target is beyond the reach,
# so that the report names the constraint that binds there
ROWS = ((0.0, (0.45, 0.55, 0.65, 0.75, 0.85, 1.0)), (0.3, (0.45, 0.55, 0.65, 0.75, 0.9)))
QUICK_ROWS = ((0.0, (0.55, 0.75, 1.0)), (0.3, (0.6,)))
PAPER_TARGETS = (2.0, 3.0, 5.0, 7.0)  # [m], the paper's arm with and without the floor


def real_arms(config_dir: Path, trials: int, seed: int, quick: bool = False) -> dict:
    """Every robot's rows (plan, prediction, Monte-Carlo, peaks as fractions of the
    limits) and its motions for the figure, in plain Python types."""
    robots = {}
    for robot in ROBOTS:
        config = load_config(config_dir / f"{robot}.yaml")
        uncertainty = Uncertainty(config.uncertainty.initial_angle_std,
                                  config.uncertainty.coulomb_friction)  # the two drawn
        config = dataclasses.replace(config, uncertainty=uncertainty)
        perturbations = draw_perturbations(trials, uncertainty.initial_angle_std,
                                           uncertainty.friction_range, seed)
        points, motions = [], []
        for height, targets in QUICK_ROWS if quick else ROWS:
            for landing_x in targets:
                point, plan = _thrown(config, landing_x, height, perturbations)
                points.append(point)
                if plan is not None:
                    motions.append(_motion(config, plan))
        arm = config.arm
        robots[robot] = {"joints": list(arm.joint_names), "points": points,
                         "motions": motions, "floor": config.task.floor_height,
                         "sigma": uncertainty.initial_angle_std,
                         "coulomb_friction": uncertainty.coulomb_friction,
                         "velocity_limits": list(arm.velocity_limits),
                         "torque_limits": list(config.planner.torque_limits)}
    return {"trials": trials, "robots": robots}


def floor_cost(config: CellConfig, quick: bool = False) -> list[dict]:
    """The paper's arm's free-flight initial_angle plans with the floor at y = 0 and
    without it: I_init and the second-order std of theta(0) alone, per target."""
    sigma = config.uncertainty.initial_angle_std
    rows = []
    for landing_x in PAPER_TARGETS[1:3] if quick else PAPER_TARGETS:
        row = {"landing_x": landing_x}
        for name, floor in (("floor", config.task.floor_height or 0.0), ("no_floor", None)):
            task = dataclasses.replace(config.task, floor_height=floor).aimed_at(landing_x)
            try:
                plan = plan_throw(config.arm, task, config.planner, config.uncertainty,
                                  "initial_angle", flight="free")
            except PlanningError as error:
                row[name] = {"reason": str(error)}
                continue
            _, variance = plan.expansion.moments(sigma, (0.0, 0.0))
            row[name] = {"initial_angle_index": float(plan.evaluation.initial_angle_index[0]),
                         "second_order_std": float(np.sqrt(variance))}
        rows.append(row)
    return rows


def _thrown(config: CellConfig, landing_x: float, height: float,
            perturbations) -> tuple[dict, ThrowPlan | None]:
    point = {"landing_x": landing_x, "landing_height": height}
    try:
        plan = plan_throw(config.arm, config.task.aimed_at(landing_x, height), config.planner,
                          config.uncertainty)
    except PlanningError as error:
        point["reason"] = str(error)
        point["binding"] = binding_limit(config, config.task.aimed_at(landing_x, height))
        return point, None
    result = run_monte_carlo(config.arm, TorqueProgram.of_plan(plan), perturbations,
                             config.substeps, height, torque_limits=config.drive_limits)
    low, high = std_interval(result.succeeded)
    motion, braking = plan.evaluation.motion, plan.follow_through
    speeds = np.max(np.abs(np.hstack([motion.theta_dot[:, 0], braking.theta_dot])), axis=1)
    torques = np.maximum(motion.peak_torque[0], braking.peak_torque)
    prediction = landing_prediction(config.arm, plan, config.uncertainty.initial_angle_std,
                                    config.uncertainty.friction_range, config.drive_limits)
    point.update({"planning_time": plan.planning_time, "predicted_std": prediction.std,
                  "second_order_std": plan.second_order_landing_std,
                  "simulated_std": result.landing_std, "std_low": low, "std_high": high,
                  "landing_mean": result.landing_mean,
                  "speed_fraction": (speeds / np.array(config.arm.velocity_limits)).tolist(),
                  "torque_fraction": (torques / np.array(config.planner.torque_limits)).tolist()})
    return point, plan


def binding_limit(config: CellConfig, task) -> str:
    """What binds at a target beyond the reach: over the free flight's grid, the throw
    within the position limits and above the floor whose peak joint speed and torque are
    the smallest fractions of their limits, and the larger of those two."""
    arm, planner = config.arm, config.planner
    box = search_box(arm, task, planner.free)
    evaluation, why = evaluate_flights(arm, task, coarse_grid(box),
                                       max(planner.sample_time, COARSE_SAMPLE_TIME), None)
    motion = evaluation.motion
    kept = np.array([not w or w.startswith("joint") for w in why]) & (
        motion.limit_margins[:, 0] >= 0) & (motion.limit_margins[:, 2] >= 0)
    if not np.any(kept):
        return "the position limits or the floor (no grid throw keeps both)"
    usable = (1.0 - VELOCITY_RESERVE) * np.asarray(arm.velocity_limits)
    speed = np.max(np.abs(motion.theta_dot[:, kept]), axis=2).T / usable  # (K, 3)
    torque = motion.peak_torque[kept] / np.asarray(planner.torque_limits)
    best = int(np.argmin(np.maximum(speed.max(axis=1), torque.max(axis=1))))
    kind, ratios = (("velocity", speed[best]) if speed[best].max() >= torque[best].max()
                    else ("torque", torque[best]))
    j = int(np.argmax(ratios))
    limit = "limit less the follow-through's reserve" if kind == "velocity" else "limit"
    return (f"joint {j + 1} ({arm.joint_names[j]}) {kind}: the nearest grid throw needs "
            f"{ratios[j]:.2f} of its {limit}")


def _motion(config: CellConfig, plan: ThrowPlan) -> dict:
    """Joint 1, 2, 3 axes and the tool in the plane along the motion and follow-through,
    every 20th sample, for the figure."""
    theta = np.hstack([plan.evaluation.motion.theta[:, 0], plan.follow_through.theta])
    points = config.arm.joint_points(theta[:, ::20])  # (2, 4, N)
    return {"landing_x": plan.flight.landing_x, "landing_height": plan.flight.landing_height,
            "points": points.transpose(2, 1, 0).tolist(),  # (N, 4, 2)
            "release": plan.evaluation.motion.release.position[:, 0].tolist(),
            "velocity": plan.evaluation.motion.release.velocity[:, 0].tolist()}
