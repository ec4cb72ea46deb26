"""Follow-through after the release, and the release delay through it."""

import dataclasses

import numpy as np
import pytest

from throw_planner.motion.ballistics import ThrowTask, landing_x
from throw_planner.motion.follow_through import (
    FollowThroughError,
    braking_path,
    follow_through,
    nominal_release_state,
)
from throw_planner.search.planner import PlannerConfig, PlanningError, plan_throw
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.linearization import evaluate
from throw_planner.sensitivity.uncertainty import (
    Uncertainty,
    release_delay_entry,
    release_delay_slope,
)
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, simulate_throws

LIMITS = (100.0, 100.0, 20.0)
SUBSTEPS = 4


@pytest.fixture(scope="module")
def plans(arm, task):
    """The paper's optimum (no limits) and a free-flight optimum under LIMITS."""
    uncertainty = Uncertainty(0.005, 0.0, release_delay_std=0.001)
    free = PlannerConfig(flight="free", torque_limits=LIMITS)
    return {"paper": (plan_throw(arm, task, PlannerConfig(), uncertainty), None),
            "free": (plan_throw(arm, ThrowTask(landing_x=6.0), free, uncertainty,
                                "initial_angle"), LIMITS)}


def test_the_braking_path_continues_the_release_state_and_ends_at_rest():
    theta, rate, acceleration = np.array([0.3, 1.0, -0.2]), np.array([4.0, -7.0, 2.5]), (
        np.array([30.0, -5.0, 80.0]))
    s = np.array([0.0, 1.0])
    position, velocity, accel = braking_path(theta, rate, acceleration, 0.25, s)
    np.testing.assert_allclose(position[:, 0], theta)
    np.testing.assert_allclose(velocity[:, 0], rate)
    np.testing.assert_allclose(accel[:, 0], acceleration)
    np.testing.assert_allclose(velocity[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(accel[:, 1], 0.0, atol=1e-12)
    # the velocity is the derivative of the position (central differences in s)
    step = 1e-6
    ahead, behind = (braking_path(theta, rate, acceleration, 0.25, np.array([0.4 + d]))[0]
                     for d in (step, -step))
    middle = braking_path(theta, rate, acceleration, 0.25, np.array([0.4]))[1]
    np.testing.assert_allclose((ahead - behind)[:, 0] / (2 * step * 0.25), middle[:, 0],
                               rtol=1e-6)


@pytest.mark.parametrize("name", ["paper", "free"])
def test_the_follow_through_is_the_shortest_braking_within_the_limits(arm, plans, name):
    plan, limits = plans[name]
    braking = plan.follow_through
    motion = plan.evaluation.motion
    bound = np.asarray(limits) if limits else motion.peak_torque[0]
    assert np.all(braking.peak_torque <= bound * (1 + 1e-9))
    np.testing.assert_allclose(braking.theta_dot[:, -1], 0.0, atol=1e-9)
    assert braking.duration == pytest.approx(braking.time_step * braking.theta.shape[1])
    low = PlannerConfig().braking_time_range[0]
    if braking.duration > low + braking.time_step:  # else the range's shortest
        with pytest.raises(FollowThroughError):
            follow_through(arm, motion, limits, (0.9 * braking.duration,) * 2)
    assert plan.summary()["braking_time"] == braking.duration


@pytest.mark.parametrize("name", ["paper", "free"])
def test_the_follow_through_leaves_the_unperturbed_landing_unchanged(arm, plans, name):
    plan, _ = plans[name]
    motion = plan.evaluation.motion
    alone = simulate_throws(arm, TorqueProgram.from_motion(motion), np.zeros((1, 3)),
                            substeps=SUBSTEPS).landing_x[0]
    followed = TorqueProgram.from_motion(motion, 0, plan.follow_through)
    assert followed.release_time == pytest.approx(float(motion.release.time[0]), abs=1e-12)
    landing = simulate_throws(arm, followed, np.zeros((1, 3)), substeps=SUBSTEPS).landing_x[0]
    assert abs(landing - alone) < 1e-9


@pytest.mark.parametrize("name", ["paper", "free"])
def test_a_release_delay_moves_the_landing_as_the_planned_motion_predicts(arm, plans, name):
    plan, _ = plans[name]
    motion = plan.evaluation.motion
    program = TorqueProgram.from_motion(motion, 0, plan.follow_through)
    delays = np.array([-2e-3, 0.0, 2e-3])
    simulated = simulate_throws(arm, program, np.zeros((3, 3)), substeps=SUBSTEPS,
                                release_delay=delays).landing_x
    predicted = landing_x(*nominal_release_state(arm, motion, plan.follow_through, delays),
                          arm.gravity)
    for k in (0, 2):
        moved, expected = simulated[k] - simulated[1], predicted[k] - predicted[1]
        assert abs(moved) > 1e-3
        assert moved == pytest.approx(expected, rel=0.02)
    # the budget's sensitivity is the slope at 0: the plant's central difference (small:
    # the end-effector's jerk jumps at the release, which a wider difference would see)
    step = 2e-7
    near = simulate_throws(arm, program, np.zeros((2, 3)), substeps=SUBSTEPS,
                           release_delay=np.array([-step, step])).landing_x
    delay = next(e for e in plan.budget.entries if e.source == "release_delay")
    assert delay.sensitivity == pytest.approx((near[1] - near[0]) / (2 * step), rel=0.01)


def test_the_release_delay_variance_is_the_plants(arm, plans):
    """2000 trials of the plant let go N(0, 1 ms^2) late: the budget's std within 5%."""
    plan, _ = plans["free"]
    program = TorqueProgram.of_plan(plan)
    delays = np.random.default_rng(4).normal(0.0, 0.001, 2000)
    landing = simulate_throws(arm, program, np.zeros((2000, 3)), substeps=1,
                              release_delay=delays).landing_x
    delay = next(e for e in plan.budget.entries if e.source == "release_delay")
    assert np.std(landing) == pytest.approx(np.sqrt(delay.variance), rel=0.05)
    assert np.sqrt(delay.variance) != pytest.approx(abs(delay.sensitivity) * 0.001, rel=0.05)


def test_a_release_between_samples_is_integrated_to_it(arm, task):
    """Half a sample late equals the release at a sample of the same torques sampled twice
    as finely (linear in time, so the same input)."""
    motion = plan_throw(arm, task, PlannerConfig(), Uncertainty()).evaluation.motion
    coarse = TorqueProgram.from_motion(motion)
    fine_torque = np.empty((2 * len(coarse.torque) - 1, 3))
    fine_torque[::2] = coarse.torque
    fine_torque[1::2] = 0.5 * (coarse.torque[1:] + coarse.torque[:-1])
    fine = TorqueProgram(fine_torque, 0.5 * coarse.time_step, coarse.start_theta,
                         len(fine_torque) - 2)
    late = simulate_throws(arm, coarse, np.zeros((1, 3)), substeps=16,
                           release_delay=-0.5 * coarse.time_step)
    sampled = simulate_throws(arm, fine, np.zeros((1, 3)), substeps=8)
    np.testing.assert_allclose(late.release_position, sampled.release_position, atol=1e-10)
    np.testing.assert_allclose(late.release_velocity, sampled.release_velocity, atol=1e-8)


def test_delays_outside_the_program_and_impossible_braking_are_refused(arm, task, plans):
    plan, _ = plans["paper"]
    program = TorqueProgram.of_plan(plan)
    with pytest.raises(ValueError, match="release_delay must keep the release within"):
        simulate_throws(arm, program, np.zeros((1, 3)), release_delay=1.0)
    hurried = dataclasses.replace(PlannerConfig(), braking_time_range=(0.01, 0.02),
                                  torque_limits=(200.0, 200.0, 20.0))
    with pytest.raises(PlanningError, match=r"cannot brake to rest within 0\.02 s"):
        plan_throw(arm, task, hurried, Uncertainty())
    with pytest.raises(ValueError, match=r"planner\.braking_time_range"):
        PlannerConfig(braking_time_range=(0.5, 0.1))
    # a release delay std whose 4-std delays would let go after the braking (0.1 s)
    with pytest.raises(PlanningError, match=r"uncertainty\.release_delay_std 0\.03 s is too "):
        plan_throw(arm, task, PlannerConfig(), Uncertainty(release_delay_std=0.03))
    # and a campaign's draws that would
    draws = draw_perturbations(20, 0.0, 0.0, 1, Uncertainty(release_delay_std=0.2))
    with pytest.raises(ValueError, match=r"uncertainty\.release_delay_std is too long"):
        run_monte_carlo(arm, program, draws)


@pytest.mark.parametrize("name", ["paper", "free"])
def test_the_delay_slope_is_the_planned_landings(arm, plans, name):
    """d x_l/d delay at 0, d x_l/d x_r . x_r_dot, against the planned end-effector's own
    central differences (steps small enough for the jump of its jerk at the release)."""
    plan, _ = plans[name]
    step = 1e-8
    position, velocity = nominal_release_state(arm, plan.evaluation.motion, plan.follow_through,
                                               np.array([-step, step]))
    landings = landing_x(position, velocity, arm.gravity, plan.flight.landing_height)
    delay = next(e for e in plan.budget.entries if e.source == "release_delay")
    assert delay.sensitivity == pytest.approx((landings[1] - landings[0]) / (2 * step),
                                              rel=1e-4)


@pytest.mark.parametrize("name", ["paper", "free"])
@pytest.mark.parametrize("height", [0.0, 0.4])
def test_compiled_delayed_landings_equal_numpy(arm, plans, name, height):
    """Early and late delays, 0 and the ends of the range, on both sides of the release."""
    plan, _ = plans[name]
    motion, braking = plan.evaluation.motion, plan.follow_through
    release_time = float(motion.release.time[0])
    delays = np.concatenate([np.linspace(-release_time, braking.duration, 41), [0.0, 1e-9]])
    reference = landing_x(*nominal_release_state(arm, motion, braking, delays), arm.gravity,
                          height)
    compiled = sensitivity_kernel.delayed_landings(arm, motion, braking, delays, height)
    np.testing.assert_allclose(compiled, reference, rtol=1e-12, atol=1e-12)
    fast, slow = (release_delay_entry(arm, plan.evaluation, braking, 0.001, height, compiled=c)
                  for c in (True, False))
    assert slow.variance > 0
    assert fast.variance == pytest.approx(slow.variance, rel=1e-10)
    with pytest.raises(ValueError, match="release delays must be within"):
        sensitivity_kernel.delayed_landings(arm, motion, braking, [braking.duration + 0.01],
                                            height)


@pytest.mark.parametrize("height", [0.0, 3.0, 8.0])
def test_compiled_delay_slopes_equal_numpy(arm, task, height):
    """Over the paper's sweep; its flight peaks 7.3 m above the floor, so at 8 m no
    release comes down through the height: NaN in both."""
    sweep = evaluate(arm, task, np.linspace(0.104, 0.47, 60), 1e-3)
    compiled = release_delay_slope(arm, sweep, height)
    reference = release_delay_slope(arm, sweep, height, compiled=False)
    np.testing.assert_array_equal(np.isnan(compiled), np.isnan(reference))
    assert np.all(np.isnan(reference)) == (height == 8.0)
    np.testing.assert_allclose(compiled, reference, rtol=1e-12, atol=0.0)


def test_combined_weighs_the_release_delay(arm, task):
    """The objective's delay term is (std d x_l/d delay)^2; with the delay the only
    source, the fixed-flight combined optimum is where the landing moves least with it."""
    late = Uncertainty(0.0, 0.0, release_delay_std=0.02)
    plan = plan_throw(arm, task, PlannerConfig(), late, "combined")
    delay = next(e for e in plan.budget.entries if e.source == "release_delay")
    assert late.model_variance(arm, plan.evaluation)[0] == pytest.approx(
        (0.02 * delay.sensitivity) ** 2, rel=1e-12)
    assert np.isfinite(plan.budget.landing_std)
    sweep = plan.sweep
    slopes = np.abs(release_delay_slope(arm, sweep))[sweep.feasible]
    assert abs(delay.sensitivity) == pytest.approx(np.min(slopes), rel=1e-3)
    paper = plan_throw(arm, task, PlannerConfig(), late, "initial_angle")
    assert abs(delay.sensitivity) < abs(next(e for e in paper.budget.entries
                                             if e.source == "release_delay").sensitivity)
