"""2000 plant trials with every model source perturbed against the uncertainty budget."""

import dataclasses

import numpy as np
import pytest
from ros_harness import CONFIG

from throw_cell.params import load_config
from throw_planner.planner import PlannerConfig, plan_throw
from throw_sim.model_trials import (
    draw_model_perturbations,
    simulate_model_trials,
    std_interval,
)
from throw_sim.plant import TorqueProgram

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
    draws = draw_model_perturbations(uncertainty, TRIALS, seed=1)
    out = {}
    for name, config, objective in (("paper", PlannerConfig(), "initial_angle"),
                                    ("free", FREE, "initial_angle"),
                                    ("free combined", FREE, "combined")):
        plan = plan_throw(arm, task, config, uncertainty, objective)
        program = TorqueProgram.from_motion(plan.evaluation.motion, 0, plan.follow_through)
        out[name] = plan, simulate_model_trials(arm, program, draws)
    return out


@pytest.mark.parametrize("name", ["paper", "free"])
def test_the_simulated_spread_is_the_budgets(campaigns, name):
    plan, landings = campaigns[name]
    assert not np.any(np.isnan(landings))
    simulated = np.std(landings, ddof=1)
    assert simulated == pytest.approx(plan.budget.landing_std, rel=0.05)
    low, high = std_interval(landings)
    assert low <= plan.budget.landing_std <= high


def test_the_all_source_plan_is_the_most_robust(campaigns):
    spread = {name: np.std(landings, ddof=1) for name, (_, landings) in campaigns.items()}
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
    with pytest.raises(ValueError, match="trials must be positive"):
        draw_model_perturbations(uncertainty, 0, seed=5)


def test_a_std_interval_covers_the_true_std():
    samples = np.random.default_rng(2).normal(0.0, 3.0, 2000)
    low, high = std_interval(samples)
    assert low < 3.0 < high and high - low < 0.3


def test_a_payload_draw_below_zero_is_refused_with_the_reason(shipped):
    arm, _, uncertainty = shipped
    draws = draw_model_perturbations(uncertainty, 50, seed=3)
    program = TorqueProgram(np.zeros((3, 3)), 1e-3, np.zeros(3))
    with pytest.raises(ValueError, match=r"nominal arm\.payload_mass"):
        simulate_model_trials(dataclasses.replace(arm, payload_mass=0.0), program, draws)
