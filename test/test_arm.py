"""The arm model against independent derivations: Newton-Euler, energy, IK round trip."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from throw_planner.model.arm import ArmModel, effective_inertias, inverse3, solve3
from throw_planner.sensitivity.model_sensitivity import torque_patterns
from throw_sim.plant import TorqueProgram, simulate_throws


def cross2(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def newton_euler_torque(arm: ArmModel, theta, theta_dot, theta_ddot) -> np.ndarray:
    """Recursive Newton-Euler for the planar chain, one configuration, plain loops."""
    lengths = arm.lengths
    masses = np.asarray(arm.link_masses)
    if arm.mass_model == "uniform_rod":
        com, inertia = lengths / 2, masses * lengths**2 / 12
    else:
        com, inertia = lengths, np.zeros(3)
    alpha = np.cumsum(theta)
    omega = np.cumsum(theta_dot)
    omega_dot = np.cumsum(theta_ddot)
    joint_acc = np.zeros(2)
    com_acc = []
    for i in range(3):
        e = np.array([np.cos(alpha[i]), np.sin(alpha[i])])
        e_perp = np.array([-e[1], e[0]])
        lever = omega_dot[i] * e_perp - omega[i] ** 2 * e
        com_acc.append(joint_acc + com[i] * lever)
        joint_acc = joint_acc + lengths[i] * lever
    force_next, moment_next = np.zeros(2), 0.0
    torque = np.zeros(3)
    for i in (2, 1, 0):
        e = np.array([np.cos(alpha[i]), np.sin(alpha[i])])
        inertial = masses[i] * (com_acc[i] + np.array([0.0, arm.gravity]))
        force = inertial + force_next
        moment = (inertia[i] * omega_dot[i] + moment_next + cross2(com[i] * e, inertial)
                  + cross2(lengths[i] * e, force_next))
        torque[i] = moment + arm.viscous_friction[i] * theta_dot[i]
        force_next, moment_next = force, moment
    return torque


@pytest.mark.parametrize("mass_model", ["uniform_rod", "point_mass"])
def test_inverse_dynamics_matches_newton_euler(mass_model):
    arm = ArmModel(link_lengths=(0.9, 0.7, 0.3), link_masses=(1.2, 0.8, 0.3),
                   viscous_friction=(0.4, 0.2, 0.1), mass_model=mass_model)
    rng = np.random.default_rng(3)
    states = rng.normal(size=(3, 3, 20)) * np.array([2.0, 3.0, 10.0])[:, None, None]
    batch = arm.inverse_dynamics(*states)
    for k in range(20):
        expected = newton_euler_torque(arm, *states[:, :, k])
        np.testing.assert_allclose(batch[:, k], expected, rtol=1e-12, atol=1e-10)


def test_dynamics_derivatives_match_central_differences(arm):
    rng = np.random.default_rng(4)
    theta, theta_dot, theta_ddot = rng.normal(size=(3, 3, 8))
    d_theta, d_theta_dot = arm.inverse_dynamics_derivatives(theta, theta_dot, theta_ddot)
    step = 1e-6
    for j in range(3):
        e = np.zeros((3, 1))
        e[j] = step
        fd_theta = (arm.inverse_dynamics(theta + e, theta_dot, theta_ddot)
                    - arm.inverse_dynamics(theta - e, theta_dot, theta_ddot)) / (2 * step)
        fd_rate = (arm.inverse_dynamics(theta, theta_dot + e, theta_ddot)
                   - arm.inverse_dynamics(theta, theta_dot - e, theta_ddot)) / (2 * step)
        np.testing.assert_allclose(d_theta[:, j], fd_theta, atol=1e-7)
        np.testing.assert_allclose(d_theta_dot[:, j], fd_rate, atol=1e-7)


def moved(arm: ArmModel, name: str, joint: int, delta: float) -> ArmModel:
    values = list(getattr(arm, name))
    values[joint] += delta
    return dataclasses.replace(arm, **{name: tuple(values)})


@pytest.mark.parametrize("mass_model", ["uniform_rod", "point_mass"])
def test_mass_and_length_patterns_are_newton_euler_differences(mass_model):
    """-d tau / dp of the model-source patterns against central differences of the
    Newton-Euler torque in each link mass and length."""
    arm = ArmModel(link_lengths=(0.9, 0.7, 0.3), link_masses=(1.2, 0.8, 0.3),
                   viscous_friction=(0.4, 0.2, 0.1), mass_model=mass_model)
    states = np.random.default_rng(6).normal(size=(3, 3, 2, 4)) * np.array(
        [2.0, 3.0, 10.0])[:, None, None, None]
    motion = SimpleNamespace(theta=states[0], theta_dot=states[1], theta_ddot=states[2],
                             torque=np.zeros_like(states[0]))
    sources = [f"{kind}_{j + 1}" for kind in ("link_mass", "link_length") for j in range(3)]
    patterns = torque_patterns(arm, SimpleNamespace(motion=motion), tuple(sources))
    step = 1e-6
    for source in sources:
        name = "link_masses" if source.startswith("link_mass") else "link_lengths"
        up, down = (moved(arm, name, int(source[-1]) - 1, delta) for delta in (step, -step))
        expected = np.empty_like(states[0])
        for index in np.ndindex(states.shape[2:]):
            state = states[(slice(None), slice(None), *index)]
            expected[(slice(None), *index)] = (newton_euler_torque(up, *state)
                                               - newton_euler_torque(down, *state)) / (2 * step)
        np.testing.assert_allclose(-patterns[source], expected, atol=1e-7, err_msg=source)


def test_forward_dynamics_inverts_inverse_dynamics(arm):
    rng = np.random.default_rng(5)
    theta, theta_dot, theta_ddot = rng.normal(size=(3, 3, 50))
    torque = arm.inverse_dynamics(theta, theta_dot, theta_ddot)
    np.testing.assert_allclose(arm.forward_dynamics(theta, theta_dot, torque), theta_ddot,
                               atol=1e-10)


def test_mass_matrix_is_symmetric_positive_definite(arm):
    theta = np.random.default_rng(6).normal(size=(3, 100)) * 3
    mass = arm.mass_matrix(theta)
    np.testing.assert_allclose(mass, np.swapaxes(mass, 0, 1), atol=1e-14)
    assert np.all(np.linalg.eigvalsh(np.moveaxis(mass, (0, 1), (-2, -1))) > 0)
    identity = np.einsum("ij...,jk...->ik...", mass, inverse3(mass))
    np.testing.assert_allclose(identity, np.broadcast_to(np.eye(3)[..., None], identity.shape),
                               atol=1e-12)
    inverse = np.linalg.inv(np.moveaxis(mass, (0, 1), (-2, -1)))
    np.testing.assert_allclose(effective_inertias(mass),
                               1.0 / np.diagonal(inverse, axis1=1, axis2=2).T, rtol=1e-10)


def test_solve3_matches_numpy():
    rng = np.random.default_rng(7)
    matrix, rhs = rng.normal(size=(3, 3, 10)), rng.normal(size=(3, 10))
    expected = np.linalg.solve(np.moveaxis(matrix, (0, 1), (-2, -1)), rhs.T[..., None])[..., 0]
    np.testing.assert_allclose(solve3(matrix, rhs), expected.T, rtol=1e-10)


def test_energy_is_conserved_without_torque_or_friction():
    arm = ArmModel(viscous_friction=(0.0, 0.0, 0.0))
    gravity_free_fall = TorqueProgram(np.zeros((401, 3)), 1e-3, np.array([0.3, 1.0, -0.5]))
    outcome = simulate_throws(arm, gravity_free_fall, np.array([[0.0, 0.0, 0.0],
                                                                [0.1, -0.2, 0.3]]),
                              substeps=4, record=True)
    theta, theta_dot = outcome.joint_trajectory[:, 0], outcome.joint_trajectory[:, 1]
    energy = arm.energy(np.moveaxis(theta, 0, 1), np.moveaxis(theta_dot, 0, 1))
    swing = np.max(np.abs(theta_dot))
    assert swing > 3.0  # the arm really falls
    drift = np.abs(energy - energy[:1]).max()
    assert drift < 1e-9 * np.abs(energy[0]).max()


def test_inverse_kinematics_round_trips_forward_kinematics(arm):
    rng = np.random.default_rng(8)
    theta = np.stack([rng.uniform(-3, 3, 200), rng.uniform(0.05, 3.1, 200),
                      rng.uniform(-3, 3, 200)])
    pose = arm.pose(theta)
    recovered = arm.inverse_kinematics(pose)
    np.testing.assert_allclose(arm.pose(recovered), pose, atol=1e-10)
    wrapped = np.angle(np.exp(1j * (recovered - theta)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-8)


def test_inverse_kinematics_reports_out_of_reach(arm):
    assert np.all(np.isnan(arm.inverse_kinematics(np.array([3.0, 0.0, 0.0]))))


def test_paper_start_pose(arm):
    theta = arm.inverse_kinematics(np.array([0.0, 0.5, 0.0]))
    np.testing.assert_allclose(theta, [0.151, 2.840, -1.420], atol=1e-3)
    assert theta[1] > 0  # elbow branch


@pytest.mark.parametrize(("field", "value", "message"), [
    ("link_lengths", (1.0, -1.0, 0.2), "arm.link_lengths must be positive"),
    ("link_masses", (0.5, 0.0, 0.4), "arm.link_masses must be positive"),
    ("viscous_friction", (1.0, -1.0, 1.0), "arm.viscous_friction must be non-negative"),
    ("gravity", 0.0, "arm.gravity must be positive"),
    ("mass_model", "blob", "arm.mass_model must be one of"),
    ("link_lengths", (1.0, 1.0), "arm.link_lengths must have 3 entries"),
])
def test_bad_arm_parameters_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        ArmModel(**{field: value})
