"""2000 plant trials with every model source perturbed against the uncertainty budget."""

import dataclasses

import numpy as np
import pytest
from ros_harness import CONFIG

from throw_cell.params import load_config
from throw_planner.model.arm import ArmModel
from throw_planner.model.servo import JointServo
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.planner import PlannerConfig, plan_throw
from throw_planner.sensitivity.uncertainty import Uncertainty
from throw_sim.model_trials import draw_model_perturbations, perturbed_arm
from throw_sim.montecarlo import (
    campaign_summary,
    draw_perturbations,
    run_monte_carlo,
    std_interval,
)
from throw_sim.plant import TorqueProgram, simulate_throws

TRIALS = 2000
FREE = PlannerConfig(flight="free", torque_limits=(100.0, 100.0, 20.0))


@pytest.fixture(scope="module")
def shipped():
    """The shipped stds without Coulomb friction (not a random draw in the budget), on an
    arm carrying 20 g, so that the payload's draws (std 5 g) stay positive."""
    config = load_config(CONFIG)
    arm = dataclasses.replace(config.arm, payload_mass=0.02)
    return arm, config.task, dataclasses.replace(config.uncertainty, coulomb_friction=0.0)


@pytest.fixture(scope="module")
def campaigns(shipped):
    arm, task, uncertainty = shipped
    perturbations = draw_perturbations(TRIALS, uncertainty.initial_angle_std, 0.0, 1,
                                       uncertainty)
    out = {}
    for name, config, objective in (("paper", PlannerConfig(), "initial_angle"),
                                    ("free", FREE, "initial_angle"),
                                    ("free combined", FREE, "combined")):
        plan = plan_throw(arm, task, config, uncertainty, objective)
        result = run_monte_carlo(arm, TorqueProgram.of_plan(plan), perturbations)
        out[name] = plan, result
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "free"])
def test_the_simulated_spread_is_the_budgets(campaigns, name):
    plan, result = campaigns[name]
    assert not np.any(result.outcome.failed)
    summary = campaign_summary(plan, result, plan.flight.landing_x)
    # no Coulomb friction: the campaign's prediction is the budget over every source
    assert summary["model_sources"]
    assert summary["predicted_landing_std"] == pytest.approx(plan.budget.landing_std, rel=1e-9)
    assert result.landing_std == pytest.approx(plan.budget.landing_std, rel=0.05)
    low, high = std_interval(result.landings)
    assert (summary["landing_std_low"], summary["landing_std_high"]) == (low, high)
    assert low <= plan.budget.landing_std <= high and summary["predicted_std_inside"]


def test_the_all_source_plan_is_the_most_robust(campaigns):
    spread = {name: result.landing_std for name, (_, result) in campaigns.items()}
    assert spread["free combined"] < spread["free"]
    assert spread["free combined"] * 3 < spread["paper"]


def test_draws_are_seeded_and_zero_where_a_std_is(shipped):
    _, _, uncertainty = shipped
    first = draw_model_perturbations(uncertainty, 10, seed=5)
    assert all(np.array_equal(first[s], v) for s, v in
               draw_model_perturbations(uncertainty, 10, seed=5).items())
    quiet = draw_model_perturbations(dataclasses.replace(uncertainty, torque_gain_std=(
        0.0, 0.0, 0.0)), 10, seed=5)
    assert not np.any(quiet["torque_gain_2"]) and np.any(quiet["torque_offset_2"])
    # the paper's draws of a campaign do not change when the model's are added
    paper = draw_perturbations(10, 0.005, (0.0, 1.0), 5)
    both = draw_perturbations(10, 0.005, (0.0, 1.0), 5, uncertainty)
    assert np.array_equal(paper.initial_offset, both.initial_offset)
    assert np.array_equal(paper.coulomb_friction, both.coulomb_friction)
    assert all(np.array_equal(first[s], v) for s, v in both.model.items())
    with pytest.raises(ValueError, match="trials must be positive"):
        draw_model_perturbations(uncertainty, 0, seed=5)


def test_a_trial_applies_its_gain_offset_and_arm_errors(shipped):
    arm = shipped[0]
    nominal_arm, delay = perturbed_arm(arm, {})
    assert nominal_arm == arm and delay == 0
    trial_arm, delay = perturbed_arm(arm, {
        "torque_gain_2": 0.1, "torque_offset_3": -0.5, "link_mass_1": 0.01,
        "link_length_3": 0.002, "payload_mass": 0.003, "release_delay": 0.001})
    assert trial_arm.torque_gain == pytest.approx((0.0, 0.1, 0.0))
    assert trial_arm.torque_offset == pytest.approx((0.0, 0.0, -0.5))
    assert trial_arm.link_masses[0] == pytest.approx(arm.link_masses[0] + 0.01)
    assert trial_arm.link_lengths[2] == pytest.approx(arm.link_lengths[2] + 0.002)
    assert trial_arm.payload_mass == pytest.approx(arm.payload_mass + 0.003)
    assert delay == 0.001


def test_a_gain_error_scales_the_servos_feedback_too():
    """A PD arm whose joint 2 applies 1.1 times its commands, thrown 0.01 rad off its
    start, lands where an exact arm lands under 1.1 times the plan's torque and 1.1 times
    joint 2's gains (the same applied torques, built independently)."""
    servo = JointServo((700.0, 500.0, 4.0), (47.0, 34.0, 0.26), 1000.0, 0.1)
    arm = dataclasses.replace(ArmModel(), servo=servo)
    plan = plan_throw(arm, ThrowTask(landing_x=5.0), PlannerConfig(
        flight="free", torque_limits=tuple(servo.planning_limits((100.0, 100.0, 20.0)))),
        Uncertainty(0.005, 0.0))
    program = TorqueProgram.of_plan(plan)
    trial_arm, _ = perturbed_arm(arm, {"torque_gain_2": 0.1})
    scale = np.array([1.0, 1.1, 1.0])
    scaled_servo = JointServo(tuple(scale * servo.kp), tuple(scale * servo.kd), servo.rate,
                              servo.torque_reserve)
    exact = dataclasses.replace(arm, servo=scaled_servo)
    offset = np.array([[0.01, -0.01, 0.01]])
    landed = simulate_throws(trial_arm, program, offset, 0.0, 2).landing_x[0]
    expected = simulate_throws(exact, dataclasses.replace(program, torque=program.torque * scale),
                               offset, 0.0, 2).landing_x[0]
    assert landed == pytest.approx(expected, abs=1e-9)
    feed_forward_only = simulate_throws(arm, dataclasses.replace(
        program, torque=program.torque * scale), offset, 0.0, 2).landing_x[0]
    assert abs(feed_forward_only - expected) > 1e-4  # the feedback's share is visible


def test_a_std_interval_covers_the_true_std():
    samples = np.random.default_rng(2).normal(0.0, 3.0, 2000)
    low, high = std_interval(samples)
    assert low < 3.0 < high and high - low < 0.3


def test_a_payload_draw_below_zero_is_refused_with_the_reason(shipped):
    arm, _, uncertainty = shipped
    perturbations = draw_perturbations(50, 0.0, 0.0, 3, uncertainty)
    program = TorqueProgram(np.zeros((3, 3)), 1e-3, np.zeros(3))
    with pytest.raises(ValueError, match=r"nominal arm\.payload_mass"):
        run_monte_carlo(dataclasses.replace(arm, payload_mass=0.0), program, perturbations)
