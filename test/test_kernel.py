"""The compiled plant kernel against the numpy arm model it must equal."""

from dataclasses import replace

import numpy as np
import pytest

from throw_planner.model.arm import ArmModel
from throw_planner.model.compiled import arm_arguments
from throw_planner.motion.follow_through import follow_through
from throw_planner.sensitivity.linearization import evaluate
from throw_sim.kernel import acceleration
from throw_sim.plant import TorqueProgram, arm_acceleration, integrate_numpy, simulate_throws


def test_acceleration_equals_forward_dynamics():
    arm = ArmModel(link_lengths=(0.9, 0.7, 0.3), link_masses=(1.2, 0.8, 0.3),
                   viscous_friction=(0.4, 0.2, 0.1))
    rng = np.random.default_rng(9)
    lanes = 37  # SIMD blocks of 4 and a remainder
    out = np.empty((3, lanes))
    for _ in range(5):
        theta = rng.normal(size=(3, lanes)) * 4.0  # several turns: every sincos quadrant
        omega = rng.normal(size=(3, lanes)) * 5.0
        omega[:, :3] = 0.0  # sign(0) = 0: no Coulomb force at rest
        torque = rng.normal(size=3) * 20.0
        mu = rng.uniform(0, 2, (3, lanes))  # each joint's own
        feedback = rng.normal(size=(3, lanes)) * 5.0  # each trial's servo's
        acceleration(theta, omega, torque, feedback, mu, *arm_arguments(arm), out)
        expected = arm_acceleration(arm, theta, omega, torque[:, None] + feedback, mu)
        np.testing.assert_allclose(out, expected, rtol=1e-11, atol=1e-11)


def test_integration_equals_a_numpy_rk4(arm, task):
    program = TorqueProgram.from_motion(evaluate(arm, task, np.array([0.3]), 1e-3).motion)
    offsets = np.array([[0.0, 0.0, 0.0], [0.01, -0.02, 0.005], [0.0, 0.01, 0.0]])
    coulomb = np.array([[0.0, 0.0, 0.0], [0.7, 0.7, 0.7], [0.2, 0.9, 0.05]])  # per joint
    outcome = simulate_throws(arm, program, offsets, coulomb, substeps=2, record=True)
    theta, omega = integrate_numpy(arm, program, offsets, coulomb, 2)
    np.testing.assert_allclose(outcome.joint_trajectory[-1, 0], theta, atol=1e-11)
    np.testing.assert_allclose(outcome.joint_trajectory[-1, 1], omega, atol=1e-9)
    np.testing.assert_allclose(outcome.joint_trajectory[0, 0].T,
                               program.start_theta + offsets, atol=0)
    same = simulate_throws(arm, program, offsets[:2], coulomb[:2, 0], substeps=2)
    np.testing.assert_array_equal(same.landing_x, outcome.landing_x[:2])  # mu_c on every joint
    assert abs(outcome.landing_x[2] - simulate_throws(arm, program, offsets[2:], 0.9,
                                                      substeps=2).landing_x[0]) > 1e-3


def test_batch_size_does_not_change_a_trial(arm, task):
    program = TorqueProgram.from_motion(evaluate(arm, task, np.array([0.264]), 1e-3).motion)
    offsets = np.random.default_rng(2).normal(0, 0.01, (64, 3))
    batch = simulate_throws(arm, program, offsets, 0.3).landing_x
    alone = [simulate_throws(arm, program, offsets[k:k + 1], 0.3).landing_x[0]
             for k in (0, 17, 63)]
    np.testing.assert_allclose(batch[[0, 17, 63]], alone, rtol=0, atol=1e-12)


def test_the_payload_leaves_with_the_ball(task):
    """After the release the plant carries on without the payload: the recorded
    follow-through equals a numpy RK4 that drops it at the release sample, and the arm
    brakes to rest as its (payload-free) follow-through was planned to."""
    arm = ArmModel(payload_mass=0.4)
    motion = evaluate(arm, task, np.array([0.3]), 1e-3).motion
    program = TorqueProgram.from_motion(motion, 0, follow_through(arm, motion))
    offsets = np.array([[0.0, 0.0, 0.0], [0.004, -0.003, 0.002]])
    coulomb = np.array([0.0, 0.5])
    outcome = simulate_throws(arm, program, offsets, coulomb, substeps=2, record=True)
    theta, omega = integrate_numpy(arm, program, offsets, coulomb, 2)
    np.testing.assert_allclose(outcome.joint_trajectory[-1, 0], theta, atol=1e-10)
    np.testing.assert_allclose(outcome.joint_trajectory[-1, 1], omega, atol=1e-8)
    assert np.abs(outcome.joint_trajectory[-1, 1, :, 0]).max() < 1e-2  # at rest as planned
    kept = integrate_numpy(arm, replace(program, release_index=len(program.torque) - 1),
                           offsets[:1], coulomb[:1], 2)[1]
    assert np.abs(kept).max() > 1.0  # braked with the payload still on, it would not stop


def test_a_late_release_switches_arms_within_its_interval(task):
    """A release delay between samples: the history up to it is the loaded arm's, and the
    release state the same whether or not the run is recorded."""
    arm = ArmModel(payload_mass=0.4)
    motion = evaluate(arm, task, np.array([0.3]), 1e-3).motion
    program = TorqueProgram.from_motion(motion, 0, follow_through(arm, motion))
    delays = np.array([0.0, 0.4e-3, 1.7e-3])
    offsets = np.zeros((3, 3))
    recorded = simulate_throws(arm, program, offsets, 0.2, record=True, release_delay=delays)
    plain = simulate_throws(arm, program, offsets, 0.2, release_delay=delays)
    np.testing.assert_allclose(recorded.release_velocity, plain.release_velocity, atol=1e-13)
    history = recorded.joint_trajectory
    r = program.release_index
    np.testing.assert_allclose(history[:r + 1, :, :, 1], history[:r + 1, :, :, 0], atol=0)
    np.testing.assert_allclose(history[:r + 1, :, :, 2], history[:r + 1, :, :, 0], atol=0)
    # later releases move the follow-through a little; had a lane kept its payload it would
    # end ~4.7 rad/s away from the others (the test above)
    assert np.abs(history[r + 3, 1, :, 1] - history[r + 3, 1, :, 0]).max() > 0
    assert np.abs(history[-1, 1, :, 1:] - history[-1, 1, :, :1]).max() < 0.01


def test_the_landing_converges_over_substeps_at_rk4s_order_or_coulombs(arm, task):
    """Against 256 substeps: without Coulomb friction RK4's fourth order; with mu_c > 0
    the sign switches inside steps leave about first order (a slope fitted over 1, 2,
    4, 8, 16 substeps of 0.85 at 1 Nm, 1.5 at 0.5 Nm), the paper's 1 substep 2-3 mm from
    the converged landing at 5 m."""
    from throw_planner.search.planner import PlannerConfig, Uncertainty, plan_throw

    program = TorqueProgram.of_plan(plan_throw(arm, task, PlannerConfig(), Uncertainty(),
                                               release_x=0.264))
    substeps = np.array([1, 2, 4, 8, 16])

    def errors(mu: float) -> np.ndarray:
        reference = simulate_throws(arm, program, np.zeros((1, 3)), mu, 256).landing_x[0]
        return np.array([abs(simulate_throws(arm, program, np.zeros((1, 3)), mu,
                                             int(n)).landing_x[0] - reference)
                         for n in substeps])

    def order(values: np.ndarray) -> float:
        return -float(np.polyfit(np.log2(substeps), np.log2(values), 1)[0])

    assert order(errors(0.0)) == pytest.approx(4.0, abs=0.15)
    for mu in (0.5, 1.0):
        found = errors(mu)
        assert 0.75 <= order(found) <= 2.0
        assert 1e-3 <= found[0] <= 5e-3 and found[-1] < found[0] / 5
