"""The throw motion (eqs 11-16): boundary conditions, grid and consistency."""

import numpy as np
import pytest

from throw_planner.motion.quintic import quintic_rest_to_state
from throw_planner.motion.trajectory import throw_motion


def test_quintic_boundary_conditions():
    start, end, velocity, duration = 0.3, 1.7, -2.5, 0.4
    s = np.array([0.0, 1.0])
    position, rate, acceleration = quintic_rest_to_state(start, end, velocity, duration, s)
    np.testing.assert_allclose(position, [start, end])
    np.testing.assert_allclose(rate, [0.0, velocity], atol=1e-12)
    np.testing.assert_allclose(acceleration, [0.0, 0.0], atol=1e-12)


def test_quintic_derivatives_are_consistent():
    s = np.linspace(0, 1, 2001)
    duration = 0.25
    position, rate, acceleration = quintic_rest_to_state(0.0, 1.0, 3.0, duration, s)
    t = s * duration
    np.testing.assert_allclose(np.gradient(position, t)[5:-5], rate[5:-5], atol=1e-4)
    np.testing.assert_allclose(np.gradient(rate, t)[5:-5], acceleration[5:-5], atol=2e-2)


def test_motion_reaches_the_release_state(arm, task):
    motion = throw_motion(arm, task, np.array([0.2, 0.264, 0.4]), 1e-3)
    assert motion.feasible.all()
    theta, theta_dot = motion.theta[:, :, -1], motion.theta_dot[:, :, -1]
    np.testing.assert_allclose(arm.tip_position(theta), motion.release.position, atol=1e-12)
    velocity = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_dot)
    np.testing.assert_allclose(velocity, motion.release.velocity, atol=1e-10)
    # zero end-effector acceleration at release (eq. 12): J theta'' + dJ/dt theta' = 0
    theta_ddot = motion.theta_ddot[:, :, -1]
    acceleration = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_ddot) + (
        np.einsum("ij...,j...->i...", arm.tip_velocity_jacobian(theta, theta_dot), theta_dot))
    np.testing.assert_allclose(acceleration, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.sum(theta_ddot, axis=0), 0.0, atol=1e-9)  # phi_e'' = 0


def test_motion_starts_at_rest_in_the_start_pose(arm, task):
    motion = throw_motion(arm, task, np.array([0.264]), 1e-3)
    sample = motion.candidate(0)
    np.testing.assert_allclose(sample["theta"][0], [0.151, 2.840, -1.420], atol=1e-3)
    np.testing.assert_allclose(sample["theta_dot"][0], 0.0, atol=1e-14)
    np.testing.assert_allclose(sample["theta_ddot"][0], 0.0, atol=1e-12)
    # torques at rest hold the arm against gravity
    np.testing.assert_allclose(
        sample["torque"][0], arm.inverse_dynamics(sample["theta"][0][:, None],
                                                  np.zeros((3, 1)), np.zeros((3, 1)))[:, 0],
        atol=1e-12)  # joint 3's is zero up to rounding (its link points up)


def test_grid_puts_release_on_a_sample(arm, task):
    motion = throw_motion(arm, task, np.array([0.18, 0.264, 0.3301]), 1e-3)
    for k in range(3):
        sample = motion.candidate(k)
        assert sample["time"][-1] == pytest.approx(motion.release.time[k], abs=1e-14)
        np.testing.assert_allclose(np.diff(sample["time"]), motion.time_step[k], rtol=1e-9)
        assert abs(motion.time_step[k] - 1e-3) < 1e-3 / (len(sample["time"]) - 1)
    np.testing.assert_array_equal(motion.sample_count[:2], [91, 133])


def test_joint_rates_are_consistent_with_angles(arm, task):
    sample = throw_motion(arm, task, np.array([0.3]), 1e-4).candidate(0)
    t = sample["time"]
    np.testing.assert_allclose(np.gradient(sample["theta"], t, axis=0)[2:-2],
                               sample["theta_dot"][2:-2], atol=1e-4)
    np.testing.assert_allclose(np.gradient(sample["theta_dot"], t, axis=0)[2:-2],
                               sample["theta_ddot"][2:-2], atol=2e-2)
    torque = arm.inverse_dynamics(sample["theta"].T, sample["theta_dot"].T,
                                  sample["theta_ddot"].T)
    np.testing.assert_allclose(torque.T, sample["torque"], atol=1e-12)


def test_infeasible_candidates_say_why(arm, task):
    motion = throw_motion(arm, task, np.array([0.05, 0.264, 0.6]), 1e-3, (0.0, 0.0, 0.0))
    assert list(motion.feasible) == [False, True, False]
    assert motion.reason == ("release below the ground", "", "motion out of reach")
    limited = throw_motion(arm, task, np.array([0.264]), 1e-3, (100.0, 0.0, 0.0))
    assert limited.peak_torque[0, 0] > 100.0
    assert limited.reason == (f"joint 1 (joint1) torque over its 100 Nm limit: "
                              f"{limited.peak_torque[0, 0]:.4g} Nm",)
