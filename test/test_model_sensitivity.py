"""Sensitivities to every model parameter, against central differences of the plant,
and the uncertainty budget built from them."""

import dataclasses

import numpy as np
import pytest

from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.planner import PlannerConfig, plan_throw
from throw_planner.sensitivity.linearization import evaluate
from throw_planner.sensitivity.model_sensitivity import SOURCES, parameter_sensitivities
from throw_planner.sensitivity.uncertainty import (
    BUDGET_SOURCES,
    PAPER_SOURCES,
    Uncertainty,
    UncertaintyBudget,
)
from throw_sim.model_trials import plant_sensitivity
from throw_sim.plant import TorqueProgram

DT = 1e-3
RELEASE_POINTS = np.linspace(0.22, 0.40, 5)
SUBSTEPS = 4  # RK4 steps per sample: the plant's own error far below the differences


@pytest.fixture(scope="module")
def paper_points(arm, task):
    evaluation = evaluate(arm, task, RELEASE_POINTS, DT)
    return evaluation, parameter_sensitivities(arm, evaluation)


@pytest.mark.parametrize("source", SOURCES)
def test_every_source_matches_the_plant_at_five_release_points(arm, paper_points, source):
    evaluation, sensitivities = paper_points
    for k in range(len(RELEASE_POINTS)):
        program = TorqueProgram.from_motion(evaluation.motion, k)
        expected = plant_sensitivity(arm, program, source, SUBSTEPS)
        assert sensitivities[source][k] == pytest.approx(expected, rel=0.01), k


@pytest.fixture(scope="module")
def free_optimum(arm):
    """The free-flight optimum for the paper's target under [100, 100, 20] Nm, raised bin."""
    task = ThrowTask(landing_x=5.0, landing_height=0.3)
    plan = plan_throw(arm, task, PlannerConfig(flight="free", torque_limits=(100.0, 100.0, 20.0)),
                      Uncertainty(0.005, 0.0), "initial_angle")
    return task, plan


@pytest.mark.parametrize("source", SOURCES)
def test_every_source_matches_the_plant_at_the_free_flight_optimum(arm, free_optimum, source):
    task, plan = free_optimum
    program = TorqueProgram.from_motion(plan.evaluation.motion)
    expected = plant_sensitivity(arm, program, source, SUBSTEPS, task.landing_height)
    budget = {entry.source: entry.sensitivity for entry in plan.budget.entries}
    # A sensitivity a hundred times smaller than its kind's largest (viscous_friction_3
    # here: -0.0148 against -1.41) is a residual of larger terms, and the trapezoidal
    # model's O(dT^2) difference from the plant shows in it: 1% of it, or 0.1% of the
    # largest of its kind.
    kind = source.rstrip("0123456789")
    largest = max(abs(value) for name, value in budget.items() if name.startswith(kind))
    assert budget[source] == pytest.approx(expected, rel=0.01, abs=1e-3 * largest)


def test_compiled_and_numpy_sensitivities_agree(arm, paper_points):
    evaluation, compiled = paper_points
    reference = parameter_sensitivities(arm, evaluation, compiled=False)
    for source in SOURCES:
        np.testing.assert_allclose(compiled[source], reference[source], rtol=1e-10)


def test_the_budget_adds_up_and_holds_the_papers_prediction(arm, task):
    uncertainty = Uncertainty(0.005, 1.0, link_mass_std=(0.01, 0.01, 0.008),
                              torque_gain_std=(0.01, 0.02, 0.0), payload_mass_std=0.005)
    plan = plan_throw(arm, task, PlannerConfig(), uncertainty)
    rows = {row["source"]: row for row in plan.budget.rows()}
    assert tuple(rows) == BUDGET_SOURCES
    # eq. 59: the initial angles' spread and the nominal Coulomb friction's shift
    paper = sum(rows[source]["variance"] + rows[source]["shift"] ** 2
                for source in PAPER_SOURCES)
    assert np.sqrt(paper) == pytest.approx(plan.predicted_landing_std, rel=1e-12)
    coulomb = rows["coulomb_friction"]
    assert coulomb["variance"] == 0.0
    assert coulomb["shift"] == pytest.approx(1.0 * coulomb["sensitivity"], rel=1e-12)
    assert plan.budget.landing_shift == coulomb["shift"]
    assert sum(row["share"] for row in rows.values()) == pytest.approx(1.0)
    assert plan.budget.landing_std == pytest.approx(
        np.sqrt(sum(row["variance"] for row in rows.values())))
    assert plan.budget.rms_error == pytest.approx(
        np.hypot(plan.budget.landing_std, plan.budget.landing_shift), rel=1e-12)
    assert rows["torque_gain_3"]["variance"] == 0.0 and rows["link_length_1"]["std"] == 0.0
    gain = rows["torque_gain_2"]
    assert gain["variance"] == pytest.approx((0.02 * gain["sensitivity"]) ** 2)
    # the paper's optimum (x_r = 0.264): 8 g on link 3 moves the landing ~0.38 m
    assert rows["link_mass_3"]["sensitivity"] == pytest.approx(-47.4, rel=0.02)


@pytest.mark.parametrize(("changes", "name"), [
    ({"link_mass_std": (0.01, -0.01, 0.0)}, "link_mass_std"),
    ({"torque_gain_std": (0.01, 0.01)}, "torque_gain_std"),
    ({"payload_mass_std": float("nan")}, "payload_mass_std"),
    ({"viscous_friction_std": (0.1, float("inf"), 0.1)}, "viscous_friction_std"),
])
def test_bad_uncertainties_are_refused_by_name(changes, name):
    with pytest.raises(ValueError, match=f"uncertainty.{name}"):
        Uncertainty(**changes)


def test_a_payload_is_a_point_mass_at_the_end_effector(arm):
    """Its torques are J^T m (a_tip + g e_y) for any motion."""
    carrying = dataclasses.replace(arm, payload_mass=0.2)
    rng = np.random.default_rng(3)
    theta, theta_dot, theta_ddot = rng.normal(size=(3, 3, 6))
    extra = (carrying.inverse_dynamics(theta, theta_dot, theta_ddot)
             - arm.inverse_dynamics(theta, theta_dot, theta_ddot))
    jacobian = arm.tip_jacobian(theta)
    tip_acceleration = (np.einsum("ij...,j...->i...", jacobian, theta_ddot)
                        + np.einsum("ij...,j...->i...",
                                    arm.tip_velocity_jacobian(theta, theta_dot), theta_dot))
    tip_acceleration[1] += arm.gravity
    np.testing.assert_allclose(extra, 0.2 * np.einsum("ij...,i...->j...", jacobian,
                                                       tip_acceleration), rtol=1e-10)


def test_combined_weighs_every_source_with_a_std(arm, task):
    """With the model stds, `combined` minimizes the budget's variance over all sources
    (on the sweep, to the refine's tolerance); without them it is the paper's."""
    everything = Uncertainty(0.005, 1.0, link_mass_std=(0.01, 0.01, 0.008),
                             viscous_friction_std=(0.1, 0.1, 0.1),
                             torque_gain_std=(0.01, 0.01, 0.01), payload_mass_std=0.005)
    robust = plan_throw(arm, task, PlannerConfig(), everything, "combined")
    paper = plan_throw(arm, task, PlannerConfig(), Uncertainty(0.005, 1.0), "combined")
    assert robust.release_x != pytest.approx(paper.release_x, abs=0.01)
    assert robust.budget.rms_error < 0.9 * UncertaintyBudget.of(
        arm, paper.evaluation, everything, paper.follow_through).rms_error
    sweep = robust.sweep
    total = everything.landing_variance(sweep) + (
        everything.model_variance(arm, sweep))
    assert robust.budget.mean_square_error <= np.nanmin(total[sweep.feasible]) * (1 + 1e-9)
