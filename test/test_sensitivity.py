"""Landing sensitivities (eqs 20-58): the paper's tables and the nonlinear plant."""

import numpy as np
import pytest

from throw_planner.motion.trajectory import throw_motion
from throw_planner.search.planner import sweep_releases
from throw_planner.sensitivity.linearization import (
    chain,
    discretize,
    evaluate,
    friction_pattern,
    release_gradient,
)
from throw_sim.plant import TorqueProgram, simulate_throws

DT = 1e-3


def test_table2_initial_angle_index(arm, task):
    evaluation = evaluate(arm, task, np.array([0.264, 0.180]), DT)
    np.testing.assert_allclose(evaluation.initial_angle_index, [36.1, 139.2], rtol=0.02)


def test_table3_coulomb_sensitivity(arm, task):
    evaluation = evaluate(arm, task, np.array([0.27, 0.30, 0.330]), DT)
    low, high, comparison = evaluation.coulomb_sensitivity
    assert low * high < 0  # changes sign between 0.27 and 0.30
    assert abs(comparison) == pytest.approx(0.635, rel=0.2)


def test_sweep_minimum_of_initial_angle_index(arm, task, planner_config):
    sweep = sweep_releases(arm, task, planner_config)
    assert len(sweep.feasible) == 184
    best = sweep.motion.release_x[np.nanargmin(sweep.initial_angle_index)]
    assert 0.25 <= best <= 0.29
    # the parabola meets the ground at x = 0.1066: those releases are infeasible
    assert sweep.motion.reason[:2] == ("release below the ground",) * 2
    assert sweep.feasible[2:].all()


def test_simulated_coulomb_shift_at_comparison_point(arm, task):
    """mu_c from 0 to 1 at x_r = 0.330 moves the landing by -0.548 m (Sec. VI-B)."""
    motion = throw_motion(arm, task, np.array([0.330]), DT)
    outcome = simulate_throws(arm, TorqueProgram.from_motion(motion), np.zeros((2, 3)),
                              np.array([0.0, 1.0]))
    assert outcome.landing_x[1] - outcome.landing_x[0] == pytest.approx(-0.548, rel=0.05)


RELEASE_POINTS = np.linspace(0.22, 0.40, 5)


@pytest.fixture(scope="module")
def linearized(arm, task):
    return evaluate(arm, task, RELEASE_POINTS, DT)


@pytest.mark.parametrize("k", range(len(RELEASE_POINTS)))
def test_initial_angle_sensitivity_matches_finite_differences(arm, task, linearized, k):
    program = TorqueProgram.from_motion(linearized.motion, k)
    step = 1e-5
    offsets = np.concatenate([np.eye(3) * step, -np.eye(3) * step])
    landing = simulate_throws(arm, program, offsets, substeps=4).landing_x
    numeric = (landing[:3] - landing[3:]) / (2 * step)
    analytic = linearized.initial_angle_sensitivity[k]
    assert np.linalg.norm(analytic - numeric) < 0.005 * np.linalg.norm(numeric)
    np.testing.assert_allclose(analytic, numeric, rtol=0.005)


@pytest.mark.parametrize("k", range(len(RELEASE_POINTS)))
def test_coulomb_sensitivity_matches_finite_differences(arm, task, linearized, k):
    """Friction sign frozen to the nominal motion, as eq. 52 assumes: tau + mu delta."""
    nominal = TorqueProgram.from_motion(linearized.motion, k)
    delta = friction_pattern(linearized.motion)[k, linearized.motion.first_slot[k]:]
    step = 1e-4
    landing = [simulate_throws(arm, TorqueProgram(nominal.torque + mu * delta,
                                                  nominal.time_step, nominal.start_theta),
                               np.zeros((1, 3)), substeps=4).landing_x[0]
               for mu in (step, -step)]
    numeric = (landing[0] - landing[1]) / (2 * step)
    assert linearized.coulomb_sensitivity[k] == pytest.approx(numeric, rel=0.02)


def test_adjoint_equals_literal_chain_products(arm, task):
    """eqs 30-33 formed literally give the same sensitivities as the adjoint sweep."""
    motion = throw_motion(arm, task, np.array([0.18, 0.3]), DT)
    model = discretize(arm, motion)
    _, gradient = release_gradient(arm, motion)
    delta = friction_pattern(motion)
    fast = evaluate(arm, task, np.array([0.18, 0.3]), DT)
    for k in range(2):
        script_a, script_b, _ = chain(model, k)
        np.testing.assert_allclose(gradient[k] @ script_a[:, :3],
                                   fast.initial_angle_sensitivity[k], rtol=1e-10)  # eq. 49
        assert gradient[k] @ script_b @ delta[k].ravel() == pytest.approx(
            fast.coulomb_sensitivity[k], rel=1e-10)  # eq. 54


def test_chained_model_reproduces_the_nominal_release(arm, task):
    """q_N = A q_1 + B tau + C (eq. 30) along the motion it linearizes."""
    motion = throw_motion(arm, task, np.array([0.264]), DT)
    script_a, script_b, script_c = chain(discretize(arm, motion))
    q = np.concatenate([motion.theta, motion.theta_dot])[:, 0]
    predicted = script_a @ q[:, 0] + script_b @ motion.torque[:, 0].T.ravel() + script_c
    np.testing.assert_allclose(predicted[:3], q[:3, -1], atol=2e-3)
    np.testing.assert_allclose(predicted[3:], q[3:, -1], atol=5e-2 * np.abs(q[3:, -1]).max())


def test_padding_does_not_change_a_candidate(arm, task):
    alone = evaluate(arm, task, np.array([0.2]), DT)
    together = evaluate(arm, task, np.array([0.2, 0.45]), DT)
    np.testing.assert_allclose(together.initial_angle_sensitivity[0],
                               alone.initial_angle_sensitivity[0], rtol=1e-12)
    assert together.coulomb_sensitivity[0] == pytest.approx(alone.coulomb_sensitivity[0],
                                                            rel=1e-12)
