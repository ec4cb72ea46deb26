"""Monte-Carlo of the nonlinear plant against the linearized prediction (Sec. VI-A, eq. 60)."""

import numpy as np
import pytest

from throw_planner.sensitivity.linearization import evaluate
from throw_sim.montecarlo import draw_perturbations, predicted_landing_spread, run_monte_carlo
from throw_sim.plant import TorqueProgram

SIGMA = 0.005


@pytest.fixture(scope="module")
def campaigns(arm, task):
    """2000 trials each at the optimal (0.264) and the non-optimal (0.180) release."""
    evaluation = evaluate(arm, task, np.array([0.264, 0.180]), 1e-3)
    perturbations = draw_perturbations(2000, SIGMA, 0.0, seed=0)
    results = [run_monte_carlo(arm, TorqueProgram.from_motion(evaluation.motion, k),
                               perturbations) for k in range(2)]
    return evaluation, results


def test_landing_std_matches_sigma_times_index(campaigns):
    evaluation, results = campaigns
    for k, result in enumerate(results):
        assert not result.outcome.failed.any()
        predicted = SIGMA * evaluation.initial_angle_index[k]
        assert result.landing_std == pytest.approx(predicted, rel=0.05)


def test_std_ratio_matches_index_ratio_eq60(campaigns):
    evaluation, results = campaigns
    index_ratio = evaluation.initial_angle_index[0] / evaluation.initial_angle_index[1]
    std_ratio = results[0].landing_std / results[1].landing_std
    assert std_ratio == pytest.approx(index_ratio, rel=0.10)
    assert std_ratio == pytest.approx(0.252, rel=0.10)  # the paper's measured ratio


def test_perturbations_are_seeded_and_shaped():
    a = draw_perturbations(500, 0.01, (0.2, 0.8), seed=7)
    b = draw_perturbations(500, 0.01, (0.2, 0.8), seed=7)
    np.testing.assert_array_equal(a.initial_offset, b.initial_offset)
    np.testing.assert_array_equal(a.coulomb_friction, b.coulomb_friction)
    assert a.initial_offset.std() == pytest.approx(0.01, rel=0.1)
    assert a.coulomb_friction.min() >= 0.2 and a.coulomb_friction.max() <= 0.8
    c = draw_perturbations(500, 0.01, (0.2, 0.8), seed=8)
    assert not np.array_equal(a.initial_offset, c.initial_offset)


def test_predicted_spread_of_a_friction_range():
    shift, std = predicted_landing_spread(36.0, 0.5, 0.0, (0.0, 1.0))
    assert shift == pytest.approx(0.25)
    assert std == pytest.approx(0.5 / np.sqrt(12))


@pytest.mark.parametrize(("args", "message"), [
    ((0, 0.005, 0.0), "trials must be positive"),
    ((10, -0.1, 0.0), "initial_angle_std must be non-negative"),
    ((10, 0.005, -1.0), "coulomb_friction must be"),
    ((10, 0.005, (1.0, 0.5)), "coulomb_friction must be"),
])
def test_bad_monte_carlo_input(args, message):
    with pytest.raises(ValueError, match=message):
        draw_perturbations(*args, seed=0)


def test_failed_trials_are_reported_not_raised(arm, task):
    evaluation = evaluate(arm, task, np.array([0.264]), 1e-3)
    program = TorqueProgram.from_motion(evaluation.motion)
    # a huge offset folds the arm so that the ball is released below the ground
    result = run_monte_carlo(arm, program, draw_perturbations(4, 0.0, 0.0, seed=0))
    assert not result.outcome.failed.any()
    wild = type(result.perturbations)(np.array([[0.0, 0.0, 0.0], [-2.5, 0.0, 0.0]]),
                                      np.zeros(2))
    outcome = run_monte_carlo(arm, program, wild).outcome
    assert list(outcome.failed) == [False, True]
    assert np.isnan(outcome.landing_x[1]) and np.isfinite(outcome.landing_x[0])
