"""The planner: objectives, refinement, fixed release, infeasibility."""

import dataclasses
import re

import numpy as np
import pytest
from described_arms import CONFIG, ROBOTS

from throw_cell.params import load_config
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.planner import (
    PlannerConfig,
    PlanningError,
    Uncertainty,
    objective_value,
    plan_throw,
    robust_objective,
)
from throw_planner.sensitivity.linearization import evaluate


@pytest.fixture(scope="module")
def plans(arm, task, planner_config, uncertainty):
    return {objective: plan_throw(arm, task, planner_config, uncertainty, objective=objective)
            for objective in ("initial_angle", "coulomb", "combined")}


def test_initial_angle_plan_is_the_local_minimum(arm, task, planner_config, uncertainty, plans):
    plan = plans["initial_angle"]
    assert 0.25 <= plan.release_x <= 0.29
    index = plan.evaluation.initial_angle_index[0]
    assert index == pytest.approx(36.1, rel=0.02)
    around = evaluate(arm, task, plan.release_x + np.array([-2e-3, -5e-4, 5e-4, 2e-3]),
                      planner_config.sample_time)
    assert np.all(around.initial_angle_index >= index)
    assert index <= np.nanmin(plan.sweep.initial_angle_index)  # refinement never worsens


def test_coulomb_plan_sits_at_the_sign_change(plans):
    plan = plans["coulomb"]
    assert 0.27 <= plan.release_x <= 0.30
    assert plan.evaluation.coulomb_index[0] < 3.32e-3  # the paper's optimum, Table III
    assert plan.evaluation.coulomb_index[0] <= np.nanmin(np.abs(plan.sweep.coulomb_sensitivity))


def test_combined_plan_minimizes_predicted_variance(plans, uncertainty):
    values = {name: plan.predicted_landing_std for name, plan in plans.items()}
    assert values["combined"] <= min(values.values()) + 1e-12
    sigma, mu = uncertainty.initial_angle_std, uncertainty.coulomb_friction
    combined = plans["combined"].evaluation
    assert values["combined"] == pytest.approx(np.hypot(
        sigma * combined.initial_angle_index[0], mu * combined.coulomb_sensitivity[0]))


def test_combined_objective_weights_the_uncertainties(arm, task, planner_config):
    only_angles = plan_throw(arm, task, planner_config, Uncertainty(0.005, 0.0), "combined")
    only_friction = plan_throw(arm, task, planner_config, Uncertainty(0.0, 1.0), "combined")
    angle_plan = plan_throw(arm, task, planner_config, Uncertainty(), "initial_angle")
    assert only_angles.release_x == pytest.approx(angle_plan.release_x, abs=1e-5)
    assert only_friction.evaluation.coulomb_index[0] < 3.32e-3


def test_fixed_release_is_evaluated_not_optimized(arm, task, planner_config, uncertainty):
    plan = plan_throw(arm, task, planner_config, uncertainty, release_x=0.180)
    assert plan.objective == "fixed" and plan.sweep is None
    assert plan.release_x == 0.180
    summary = plan.summary()
    assert summary["initial_angle_index"] == pytest.approx(139.2, rel=0.02)
    assert summary["release_time"] == pytest.approx(0.090)
    assert summary["sample_count"] == 91


def test_objective_value_marks_infeasible_as_infinite(arm, task, uncertainty):
    evaluation = evaluate(arm, task, np.array([0.05, 0.264]), 1e-3)
    values = objective_value(evaluation, "initial_angle", uncertainty)
    assert values[0] == np.inf and np.isfinite(values[1])


def test_no_feasible_release_is_a_clear_error(arm, task, uncertainty):
    config = PlannerConfig(release_x_range=(0.0, 0.1))
    expected = ("no feasible release in [0.0, 0.1]: 50 release below the ground, "
                "1 release time not positive")
    with pytest.raises(PlanningError, match=re.escape(expected)):
        plan_throw(arm, task, config, uncertainty)
    with pytest.raises(PlanningError, match=r"release x = 0\.9 is infeasible: motion out of reach"):
        plan_throw(arm, task, PlannerConfig(), uncertainty, release_x=0.9)


def test_torque_limits_make_candidates_infeasible(arm, task, uncertainty):
    free = plan_throw(arm, task, PlannerConfig(), uncertainty)
    peak = free.evaluation.motion.peak_torque[0]
    limited_config = PlannerConfig(torque_limits=(float(peak[0]) * 0.9, 0.0, 0.0))
    limited = plan_throw(arm, task, limited_config, uncertainty)
    assert limited.evaluation.motion.peak_torque[0, 0] <= peak[0] * 0.9
    assert not limited.sweep.feasible.all()
    assert any(reason.startswith("joint 1 (joint1) torque over its") for reason in
               limited.sweep.motion.reason)


def test_other_targets_are_planned(arm, planner_config, uncertainty):
    task = ThrowTask(landing_x=6.0, landing_velocity=(2.5, -12.0), landing_time=2.4)
    plan = plan_throw(arm, task, planner_config, uncertainty)
    motion = plan.evaluation.motion
    theta = motion.theta[:, :, -1]
    np.testing.assert_allclose(arm.tip_position(theta)[:, 0], motion.release.position[:, 0],
                               atol=1e-12)
    assert plan.evaluation.landing_x[0] == pytest.approx(6.0, abs=1e-9)
    assert 0.104 < plan.release_x < 0.47


@pytest.mark.parametrize(("changes", "message"), [
    ({"sample_time": 0.0}, "planner.sample_time must be positive"),
    ({"release_x_range": (0.3, 0.2)}, "min < max"),
    ({"release_x_range": (0.3,)}, r"must be \[min, max\]"),
    ({"objective": "fastest"}, "objective must be one of"),
    ({"torque_limits": (1.0, -1.0, 0.0)}, "planner.torque_limits"),
    ({"sweep_sample_time": 5e-4}, "planner.sweep_sample_time must be 0"),
])
def test_bad_planner_config_is_named(changes, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(PlannerConfig(), **changes)


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_coarse_sweep_finds_the_plan_of_the_fine_one(robot):
    """The shipped arms' sweep on planner.sweep_sample_time, its best release planned on
    the plan's step: the fine sweep's plan, on a free throw's parabola where the UR5's best
    release is bound by its elbow's velocity limit and the Panda's lies between limits."""
    config = load_config(CONFIG / f"{robot}.yaml")
    arm, uncertainty = config.arm, config.uncertainty
    planner = dataclasses.replace(config.planner, prediction=None)
    free = plan_throw(arm, config.task.aimed_at(0.5), planner, uncertainty)
    task = dataclasses.replace(config.task.aimed_at(0.5),
                               landing_velocity=tuple(free.flight.landing_velocity),
                               landing_time=free.flight.landing_time)
    release_x = free.release_x
    fixed = dataclasses.replace(planner, flight="fixed", sweep_step=0.1 / 183,
                                release_x_range=(release_x - 0.05, release_x + 0.05))
    assert fixed.sweep_sample_time >= 4 * fixed.sample_time
    coarse = plan_throw(arm, task, fixed, uncertainty, "initial_angle")
    fine = plan_throw(arm, task, dataclasses.replace(fixed, sweep_sample_time=0.0),
                      uncertainty, "initial_angle")
    np.testing.assert_allclose(coarse.sweep.motion.time_step[coarse.sweep.feasible],
                               fixed.sweep_sample_time, rtol=0.02)
    motion = coarse.evaluation.motion
    assert coarse.evaluation.feasible[0]
    assert motion.time_step[0] == pytest.approx(fixed.sample_time, rel=0.01)
    np.testing.assert_array_equal(motion.sample_count, fine.evaluation.motion.sample_count)

    def value(plan):
        return robust_objective(arm, plan.evaluation, "initial_angle", uncertainty,
                                task.landing_height)[0]
    assert value(fine) <= value(coarse) <= 1.005 * value(fine)
    around = evaluate(arm, task, fine.release_x + np.array([-1e-5, 1e-5]), fixed.sample_time,
                      fixed.torque_limits)
    if robot == "ur5":  # at the velocity limit: the same release
        assert not around.feasible[1] and "elbow_joint) velocity" in around.motion.reason[1]
        assert coarse.release_x == pytest.approx(fine.release_x, abs=fixed.refine_tolerance)
    else:
        assert around.feasible.all()
