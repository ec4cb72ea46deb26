"""Free flight: the planner chooses release point, flight and motion time.

Checked against the nonlinear plant: the chosen throws land on their target, stay
within the torque limits, and their simulated spread is what the second-order
prediction says (the first-order one is close to zero at these optima).
"""

import dataclasses
import functools

import numpy as np
import pytest

from throw_planner.motion.ballistics import (
    ThrowTask,
    flight_time,
    free_release_state,
    landing_gradient,
    landing_x,
)
from throw_planner.search import free_flight
from throw_planner.search.planner import (
    PlannerConfig,
    PlanningError,
    Uncertainty,
    free_flight_objective,
    free_flight_residuals,
    free_flight_values,
    objective_residuals,
    objective_value,
    plan_throw,
)
from throw_planner.sensitivity.linearization import evaluate
from throw_planner.sensitivity.second_order import (
    LandingExpansion,
    landing_expansion,
    landing_expansions,
)
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, simulate_throws

G = 9.81
LIMITS = (100.0, 100.0, 20.0)
TRIALS = 2000
SIGMA = 0.005


def free_config(limits=LIMITS) -> PlannerConfig:
    return PlannerConfig(flight="free", torque_limits=limits)


def test_free_release_state_flies_through_the_landing_point():
    position = np.array([[0.3, 1.2, -0.5], [1.0, 0.8, 1.5]])
    times = np.array([0.5, 0.9, 1.3])
    release = free_release_state((4.0, 0.5), position, times, 0.2, G)
    # closed form of the flight: where is the ball after T?
    x = position[0] + release.velocity[0] * times
    y = position[1] + release.velocity[1] * times - 0.5 * G * times**2
    np.testing.assert_allclose(x, 4.0, atol=1e-12)
    np.testing.assert_allclose(y, 0.5, atol=1e-12)
    # and it is descending there, so the landing functions find that crossing
    np.testing.assert_allclose(flight_time(release.position, release.velocity, G, 0.5), times,
                               atol=1e-12)
    np.testing.assert_allclose(landing_x(release.position, release.velocity, G, 0.5), 4.0,
                               atol=1e-12)


def test_landing_gradient_at_a_height_matches_finite_differences():
    state = np.array([0.4, 1.1, 3.0, 2.5])
    height, step = 0.7, 1e-6

    def land(s):
        return landing_x(s[:2, None], s[2:, None], G, height)[0]

    d_position, d_velocity = landing_gradient(state[:2, None], state[2:, None], G, height)
    numeric = [(land(state + step * e) - land(state - step * e)) / (2 * step)
               for e in np.eye(4)]
    np.testing.assert_allclose(np.concatenate([d_position[:, 0], d_velocity[:, 0]]), numeric,
                               rtol=1e-7)


def plant_angle_hessian(arm, program, step=1e-3) -> np.ndarray:
    """Central differences of the nonlinear plant's landing in theta(0)."""
    eye = np.eye(3) * step
    hessian = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            offsets = np.array([a * eye[i] + b * eye[j]
                                for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1))])
            pp, pm, mp, mm = simulate_throws(arm, program, offsets).landing_x
            hessian[i, j] = (pp - pm - mp + mm) / (4 * step * step)
    return hessian


def test_second_order_angle_terms_match_the_plant_at_the_papers_optimum(arm, task):
    evaluation = evaluate(arm, task, [0.264], 1e-3)
    expansion = landing_expansion(arm, evaluation)
    plant = plant_angle_hessian(arm, TorqueProgram.from_motion(evaluation.motion))
    np.testing.assert_allclose(expansion.hessian[:3, :3], plant,
                               atol=0.01 * np.linalg.norm(plant))


def test_moments_equal_those_of_the_quadratic_expansion_sampled():
    rng = np.random.default_rng(3)
    gradient = np.array([0.3, -0.2, 0.05, 0.01])
    square = rng.normal(size=(4, 4))
    expansion = LandingExpansion(gradient, 20.0 * (square + square.T))
    samples = 2_000_000
    p = np.column_stack([rng.normal(0, SIGMA, (samples, 3)), rng.uniform(0.2, 1.0, samples)])
    x = p @ gradient + 0.5 * np.einsum("ki,ij,kj->k", p, expansion.hessian, p)
    mean, variance = expansion.moments(SIGMA, (0.2, 1.0))
    assert mean == pytest.approx(np.mean(x), rel=5e-3)
    assert variance == pytest.approx(np.var(x), rel=5e-3)


@pytest.fixture(scope="module")
def free_plans(arm):
    """Free-flight plans, each checked by its Monte-Carlo campaign (initial angles only)."""
    cases = {"5 m": (ThrowTask(landing_x=5.0), LIMITS),
             "5 m, 50 Nm": (ThrowTask(landing_x=5.0), (50.0, 50.0, 10.0)),
             "4 m, raised 0.5 m": (ThrowTask(landing_x=4.0, landing_height=0.5), LIMITS)}
    plans = {}
    for name, (task, limits) in cases.items():
        plan = plan_throw(arm, task, free_config(limits), Uncertainty(SIGMA, 0.0),
                          "initial_angle")
        program = TorqueProgram.from_motion(plan.evaluation.motion)
        perturbations = draw_perturbations(TRIALS, SIGMA, 0.0, seed=1)
        result = run_monte_carlo(arm, program, perturbations, landing_height=task.landing_height)
        nominal = simulate_throws(arm, program, np.zeros((1, 3)),
                                  landing_height=task.landing_height).landing_x[0]
        plans[name] = (task, limits, plan, result, nominal)
    return plans


@pytest.mark.parametrize("name", ["5 m", "5 m, 50 Nm", "4 m, raised 0.5 m"])
def test_a_free_throw_lands_on_target_within_its_limits(free_plans, name):
    task, limits, plan, _, nominal = free_plans[name]
    assert plan.flight.mode == "free"
    assert np.all(plan.evaluation.motion.peak_torque[0] <= np.array(limits))
    assert abs(nominal - task.landing_x) < 5e-3
    release = plan.evaluation.motion.release
    assert release.position[1, 0] > task.landing_height
    assert plan.flight.landing_velocity[1] < 0  # descending through the target
    assert plan.flight.landing_time == pytest.approx(release.time[0] + plan.flight.flight_time)


@pytest.mark.parametrize("name, at_most", [("5 m", 0.0047), ("5 m, 50 Nm", 0.0051),
                                           ("4 m, raised 0.5 m", 0.0047)])
def test_the_simulated_spread_is_the_second_order_prediction(free_plans, name, at_most):
    _, _, plan, result, _ = free_plans[name]
    _, variance = plan.expansion.moments(SIGMA, 0.0)
    assert result.landing_std == pytest.approx(np.sqrt(variance), rel=0.05)
    assert result.landing_std <= at_most
    # far below the paper's optimum (std 0.18 m): the free flight chooses its throw
    assert plan.search["refine_gain"] >= 1.0


def test_the_search_counts_the_grids_feasible_throws(arm, free_plans):
    """The plan's coarse_feasible is the grid's count of feasible throws, evaluated here
    on the grid's time step with the search's first objective."""
    task, limits, plan, _, _ = free_plans["5 m"]
    config = free_config(limits)
    grid = free_flight.coarse_grid(free_flight.search_box(arm, task, config.free))
    evaluation, why = free_flight.evaluate_flights(arm, task, grid, 4e-3, config.free, limits)
    values = objective_value(evaluation, "initial_angle", Uncertainty(SIGMA, 0.0))
    feasible = int(np.sum((why == "") & np.isfinite(values)))
    assert 1 < feasible < len(grid)
    assert plan.search["coarse_feasible"] == feasible
    assert plan.search["coarse_candidates"] == len(grid)


def test_the_paper_target_is_many_times_more_accurate_than_the_papers_optimum(
        arm, task, free_plans):
    paper = plan_throw(arm, task, PlannerConfig(), Uncertainty(SIGMA, 0.0), "initial_angle")
    result = free_plans["5 m"][3]
    assert paper.flight.mode == "fixed" and paper.release_x == pytest.approx(0.264, abs=2e-3)
    assert result.landing_std < paper.predicted_landing_std / 30


def test_free_flight_without_torque_limits_is_refused(arm):
    with pytest.raises(PlanningError, match=r"planner\.torque_limits"):
        plan_throw(arm, ThrowTask(), free_config((0.0, 0.0, 0.0)), Uncertainty())


def test_a_target_too_far_names_the_binding_constraint(arm):
    far = ThrowTask(landing_x=50.0)
    with pytest.raises(PlanningError, match="max_release_speed"):
        plan_throw(arm, far, free_config(), Uncertainty())
    faster = dataclasses.replace(free_config(), free=dataclasses.replace(
        free_config().free, max_release_speed=100.0))
    with pytest.raises(PlanningError, match=r"joint \d \(joint\d\) torque over its"):
        plan_throw(arm, far, faster, Uncertainty())


@pytest.mark.parametrize("height, why", [(-0.5, "task.landing_height"),
                                         (np.nan, "finite"), (50.0, "task.landing_height")])
def test_bad_landing_heights_are_refused(height, why):
    with pytest.raises(ValueError, match=why):
        dataclasses.replace(ThrowTask(), landing_height=height)


def test_a_target_behind_the_arm_or_above_its_reach_is_refused(arm):
    with pytest.raises(PlanningError, match="reach"):
        plan_throw(arm, ThrowTask(landing_x=-3.0), free_config(), Uncertainty())


def i_init(evaluation):
    """The paper's initial_angle objective (I_init, eq. 57), what the first refines rank by."""
    return objective_value(evaluation, "initial_angle", Uncertainty())


def test_a_refine_evaluating_ahead_takes_the_same_steps(arm):
    """Forward differences evaluated in one batch with their point give the same SLSQP
    run, to the last bit: a throw's numbers do not depend on its batch."""
    task = ThrowTask(landing_x=5.0)
    config = free_config()
    box = free_flight.search_box(arm, task, config.free)
    start = box.point(np.array([0.6, 0.7, 0.4, 0.5]))

    runs = [free_flight._refine(arm, task, start, 4e-3, LIMITS, config.free, i_init, box,
                                ahead=ahead) for ahead in (False, True)]
    (value, z, _, scale), (ahead_value, ahead_z, _, ahead_scale) = runs
    assert np.isfinite(value) and value < scale  # the refine went somewhere
    assert (ahead_value, ahead_scale) == (value, scale)
    np.testing.assert_array_equal(ahead_z, z)


def grid_starts(arm, task, config, objective, count=3):
    """The search's refine starts: the grid's best distinct throws on its time step after
    which the arm can brake."""
    box = free_flight.search_box(arm, task, config.free)
    grid = free_flight.coarse_grid(box)
    evaluation, why = free_flight.evaluate_flights(arm, task, grid, 4e-3, config.free, LIMITS)
    values = np.where(why == "", objective(evaluation), np.inf)
    starts, _ = free_flight._distinct_best(grid, values, box, count, functools.partial(
        free_flight.throw_braking_reason, arm, task, sample_time=4e-3, torque_limits=LIMITS,
        config=config.free))
    return box, starts


def counting(function, counts, kind):
    """function, adding the throws it is asked for to counts[kind]."""
    def counted(evaluation):
        counts[kind] += len(evaluation.feasible)
        return function(evaluation)
    return counted


def test_the_objective_residuals_are_what_its_norm_is(arm):
    evaluation = evaluate(arm, ThrowTask(), np.linspace(0.15, 0.45, 7), 1e-3)
    assert np.all(evaluation.feasible)
    residuals = objective_residuals("initial_angle")(evaluation)
    np.testing.assert_allclose(np.linalg.norm(residuals, axis=1), i_init(evaluation),
                               rtol=1e-14)
    assert objective_residuals("coulomb") is None and objective_residuals("combined") is None


def test_the_refine_residuals_are_the_first_order_of_the_refine_objective(arm):
    """|r|^2 = sigma^2 I_init^2, the first-order variance: the second-order mean square
    error less its second-order squares (under a percent of it at most of these throws)."""
    task = ThrowTask(landing_x=5.0)
    box = free_flight.search_box(arm, task, free_config().free)
    units = np.random.default_rng(7).uniform(0.2, 0.8, (40, 4))
    evaluation, _ = free_flight.evaluate_flights(arm, task, box.point(units), 1e-3, None)
    feasible = evaluation.feasible
    assert np.sum(feasible) >= 5
    uncertainty = Uncertainty(SIGMA, 0.3)
    residuals = free_flight_residuals(uncertainty, "initial_angle")(evaluation)[feasible]
    squares = np.sum(residuals**2, axis=1)
    np.testing.assert_allclose(squares, (SIGMA * i_init(evaluation)[feasible])**2, rtol=1e-13)
    full = free_flight_objective(arm, task, uncertainty, "initial_angle")(evaluation)[feasible]
    # the rest is the second order's: (sigma^4 / 2) |H|^2 and the squared mean shift
    hessians = np.array([expansion.hessian[:3, :3] for expansion in landing_expansions(
        arm, evaluation, task.landing_height)])[feasible]
    second = (0.5 * SIGMA**4 * np.sum(hessians**2, axis=(1, 2))
              + (0.5 * SIGMA**2 * np.trace(hessians, axis1=1, axis2=2))**2)
    np.testing.assert_allclose(full**2 - squares, second, rtol=1e-8)
    assert np.median(second / squares) < 0.01
    assert free_flight_residuals(uncertainty, "combined") is None


def test_the_preconditioner_has_the_full_objectives_steep_curvatures(arm):
    """At a Gauss-Newton optimum of the 5 m search (where its last refine starts), along
    each of the two steepest axes of the residuals' Gauss-Newton Hessian, the
    finite-difference curvature of the scaled second-order objective is what that
    Hessian says (to 2%); from there the preconditioned SLSQP reaches the same throw as
    the plain one with fewer evaluations."""
    task = ThrowTask(landing_x=5.0)
    config = free_config()
    uncertainty = Uncertainty(SIGMA, 0.0)
    box, starts = grid_starts(arm, task, config, i_init)
    start = free_flight._least_squares_refine(
        arm, task, starts[0], 4e-3, LIMITS, config.free, i_init,
        objective_residuals("initial_angle"), box)[1]
    objective = free_flight_objective(arm, task, uncertainty, "initial_angle")
    residuals = free_flight_residuals(uncertainty, "initial_angle")
    refinement = free_flight._Refinement.of(arm, task, box, start, 1e-3, LIMITS, config.free)
    scale = float(objective(refinement.evaluate(start))[0])
    unit = box.unit(start)
    axes = free_flight._preconditioner(refinement, unit, residuals, scale)
    step = 1e-4
    for axis in axes.T[-2:]:  # eigh's order: the steepest last; axis^T H axis = 1
        direction = axis / np.linalg.norm(axis)
        values, _, _ = refinement.measure(unit + step * np.outer([-1, 0, 1], direction),
                                          objective)
        curvature = np.diff(values**2 / scale**2, 2)[0] / step**2
        assert curvature == pytest.approx(1 / np.linalg.norm(axis)**2, rel=0.02)

    counts = {"plain": 0, "preconditioned": 0}
    runs = [free_flight._refine(arm, task, start, 1e-3, LIMITS, config.free,
                                counting(objective, counts, kind), box,
                                precondition=precondition)
            for kind, precondition in (("plain", None), ("preconditioned", residuals))]
    (value, z, _, _), (preconditioned, preconditioned_z, _, _) = runs
    assert preconditioned == pytest.approx(value, rel=1e-4)
    np.testing.assert_allclose(preconditioned_z, z, rtol=1e-3)
    assert counts["preconditioned"] < 0.8 * counts["plain"]


def test_gauss_newton_reaches_the_curve_where_i_init_vanishes_in_fewer_throws(arm):
    """From the 3 m search's starts, Gauss-Newton drives I_init to ~0 (SLSQP's BFGS stops
    at 1e-4 of the start), feasible, with fewer throws evaluated."""
    task = ThrowTask(landing_x=3.0)
    config = free_config()

    box, starts = grid_starts(arm, task, config, i_init)
    counts = {"slsqp": 0, "gauss_newton": 0}
    for start in starts:
        value, _, _, scale = free_flight._refine(
            arm, task, start, 4e-3, LIMITS, config.free,
            counting(i_init, counts, "slsqp"), box, ahead=True)
        newton, z, evaluation, newton_scale = free_flight._least_squares_refine(
            arm, task, start, 4e-3, LIMITS, config.free, i_init,
            counting(objective_residuals("initial_angle"), counts, "gauss_newton"), box)
        assert newton_scale == scale and value < 1e-2 * scale
        assert newton < 1e-8 * scale and newton < value
        _, why = free_flight.evaluate_flights(arm, task, z[None], 4e-3, config.free, LIMITS)
        assert why[0] == "" and i_init(evaluation)[0] == newton
    assert counts["gauss_newton"] < 0.6 * counts["slsqp"]


def test_gauss_newton_stalls_after_evaluations_without_progress():
    """_Progress keeps the best point and raises once STALL_EVALUATIONS evaluations in a
    row have not gone STALL_GAIN below the last that did (infeasible ones included)."""
    window, gain = free_flight.STALL_EVALUATIONS, free_flight.STALL_GAIN
    progress = free_flight._Progress()
    for k in range(40):  # steady progress a little over STALL_GAIN never stalls
        progress.record(np.full(4, k), (1 - 1.5 * gain) ** k)
    assert progress.unit[0] == 39
    slow = [1.0] + [1.0 - 0.5 * gain * k / window for k in range(1, window)] + [np.inf]
    progress = free_flight._Progress()
    for k, cost in enumerate(slow[:-1]):
        progress.record(np.full(4, k), cost)
    with pytest.raises(free_flight._StalledError):
        progress.record(np.full(4, window), slow[-1])
    assert progress.unit[0] == window - 1  # the least cost, though less than gain below 1


def test_gauss_newton_held_short_of_the_curve_hands_over_to_slsqp(arm, monkeypatch):
    """At 5 m a torque limit holds one start's Gauss-Newton steps up short of where
    I_init vanishes: it stalls (`_Progress`) before the evaluation cap, and SLSQP
    goes on from its best point; the others converge alone."""
    task = ThrowTask(landing_x=5.0)
    config = free_config()

    box, starts = grid_starts(arm, task, config, i_init)
    evaluations, handovers = [], []
    least_squares, refine = free_flight.least_squares, free_flight._refine

    def recorded_least_squares(fun, x0, **kwargs):
        def recorded(unit):
            residual = fun(unit)
            evaluations.append((unit.copy(), float(residual @ residual)))
            return residual
        return least_squares(recorded, x0, **kwargs)

    def recorded_refine(arm, task, start, *args, **kwargs):
        handovers.append(start.copy())
        return refine(arm, task, start, *args, **kwargs)

    monkeypatch.setattr(free_flight, "least_squares", recorded_least_squares)
    monkeypatch.setattr(free_flight, "_refine", recorded_refine)
    held = 0
    for start in starts:
        evaluations.clear()
        handovers.clear()
        value, z, _, scale = free_flight._least_squares_refine(
            arm, task, start, 4e-3, LIMITS, config.free, i_init,
            objective_residuals("initial_angle"), box)
        costs = np.array([cost for _, cost in evaluations])
        best = int(np.argmin(costs))
        if costs[best] > free_flight.REFINE_TOLERANCE:
            held += 1
            assert len(costs) < free_flight.LEAST_SQUARES_EVALUATIONS
            (handover,) = handovers
            np.testing.assert_array_equal(handover, box.point(evaluations[best][0].copy()))
            assert value <= np.sqrt(costs[best]) * scale * (1 + 1e-12)
        else:
            assert handovers == [] and value < 1e-3 * scale
        _, why = free_flight.evaluate_flights(arm, task, z[None], 4e-3, config.free, LIMITS)
        assert why[0] == ""
    assert held == 1


def test_gauss_newton_from_a_start_outside_the_constraints_leaves_it_to_slsqp(arm):
    task = ThrowTask(landing_x=5.0)
    config = free_config()
    box = free_flight.search_box(arm, task, config.free)
    start = box.point(np.array([0.6, 0.7, 0.4, 0.5]))
    _, why = free_flight.evaluate_flights(arm, task, start[None], 4e-3, config.free, LIMITS)
    assert why[0] != ""

    value, z, _, scale = free_flight._refine(arm, task, start, 4e-3, LIMITS, config.free,
                                             i_init, box, ahead=True)
    newton, newton_z, _, newton_scale = free_flight._least_squares_refine(
        arm, task, start, 4e-3, LIMITS, config.free, i_init,
        objective_residuals("initial_angle"), box)
    assert np.isfinite(value) and (newton, newton_scale) == (value, scale)
    np.testing.assert_array_equal(newton_z, z)


@pytest.mark.parametrize("objective", ["initial_angle", "coulomb", "combined"])
def test_the_refine_objective_leaves_out_only_what_it_weighs_by_zero(arm, objective):
    """free_flight_objective forms the second order of theta(0) or mu_c only where the
    objective weighs it; its values equal those from the full expansions, bit for bit."""
    task = ThrowTask(landing_x=5.0)
    config = free_config()
    box = free_flight.search_box(arm, task, config.free)
    units = np.random.default_rng(5).uniform(0.2, 0.8, (40, 4))
    evaluation, _ = free_flight.evaluate_flights(arm, task, box.point(units), 1e-3, None)
    assert np.sum(evaluation.feasible) >= 5
    uncertainty = Uncertainty(link_mass_std=(0.01, 0.01, 0.008), release_delay_std=0.001)
    values = free_flight_objective(arm, task, uncertainty, objective)(evaluation)
    full = free_flight_values(arm, task, uncertainty, objective, evaluation,
                              landing_expansions(arm, evaluation, task.landing_height))
    np.testing.assert_array_equal(values, full)
    assert np.sum(np.isfinite(values)) >= 5
