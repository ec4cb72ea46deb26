"""Described arms (UR5, Panda from example-robot-data) against Pinocchio itself.

The planar model read off the reduced URDF model must give Pinocchio's inverse dynamics
(RNEA), forward dynamics (ABA) and the tool frame's forward kinematics, in the robot's
own joint values, along planned throws and at random states (`test_real_arms` checks
plans against the URDF's limits and the floor).
"""

import numpy as np
import pinocchio
import pytest
from described_arms import CONFIG, ROBOTS, described, tool_state

from throw_cell.params import read_params_file
from throw_planner.model.description import ArmDescription, reduced_model
from throw_planner.search.planner import plan_throw


def states_of_a_plan(config):
    plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty)
    motion = plan.evaluation.motion
    return plan, motion.theta[:, 0], motion.theta_dot[:, 0], motion.theta_ddot[:, 0]


def random_states(count: int, seed: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-3, 3, (3, count)), rng.normal(0, 2, (3, count)),
            rng.normal(0, 10, (3, count)))


@pytest.mark.parametrize("robot", ROBOTS)
def test_planar_dynamics_equal_pinocchio(robot):
    config, model, _ = described(robot)
    arm = config.arm
    data = model.createData()
    _, theta, theta_dot, theta_ddot = states_of_a_plan(config)
    q_all, v_all, a_all = random_states(20, 7)
    theta = np.hstack([theta[:, ::10], arm.planar_angles(q_all)])
    theta_dot = np.hstack([theta_dot[:, ::10], arm.joint_rates(v_all)])
    theta_ddot = np.hstack([theta_ddot[:, ::10], arm.joint_rates(a_all)])
    torque = arm.inverse_dynamics(theta, theta_dot, theta_ddot)
    viscous = np.asarray(arm.viscous_friction)[:, None] * theta_dot
    for i in range(theta.shape[1]):
        q = arm.joint_positions(theta[:, i])
        v, a = arm.joint_rates(theta_dot[:, i]), arm.joint_rates(theta_ddot[:, i])
        expected = pinocchio.rnea(model, data, q, v, a) + arm.joint_rates(viscous[:, i])
        ours = arm.joint_rates(torque[:, i])
        assert np.max(np.abs(ours - expected)) <= 1e-9 * np.max(np.abs(expected)) + 1e-12
        tau = arm.joint_rates(torque[:, i]) - arm.joint_rates(viscous[:, i])
        acceleration = pinocchio.aba(model, data, q, v, tau)
        np.testing.assert_allclose(acceleration, a, rtol=1e-9, atol=1e-9)
        planar = arm.joint_rates(arm.forward_dynamics(theta[:, i:i + 1], theta_dot[:, i:i + 1],
                                                      torque[:, i:i + 1])[:, 0])
        np.testing.assert_allclose(planar, a, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("robot", ROBOTS)
def test_release_state_equals_pinocchio_kinematics(robot):
    config, model, tool = described(robot)
    arm = config.arm
    plan, theta, theta_dot, _ = states_of_a_plan(config)
    position, velocity = tool_state(model, tool, arm.joint_positions(theta[:, -1]),
                                    arm.joint_rates(theta_dot[:, -1]))
    release = plan.evaluation.motion.release
    np.testing.assert_allclose(position, release.position[:, 0], atol=1e-9)
    np.testing.assert_allclose(velocity, release.velocity[:, 0], atol=1e-8)
    data = model.createData()  # every joint axis and the tool, as the floor check takes them
    pinocchio.forwardKinematics(model, data, arm.joint_positions(theta[:, -1]))
    axes = [data.oMi[j].translation[[0, 2]] for j in (1, 2, 3)]
    np.testing.assert_allclose(arm.joint_points(theta[:, -1]).T, [*axes, position], atol=1e-12)
    np.testing.assert_allclose(arm.joint_heights(theta[:, -1]),
                               [axes[1][1], axes[2][1], position[1]], atol=1e-12)


def test_a_start_pose_outside_the_limits_is_refused_as_such():
    config, _, _ = described("panda")
    task = config.task.__class__(**{**config.task.__dict__, "start_position": (-0.2, 0.7),
                                    "start_orientation": 0.0})
    with pytest.raises(ValueError, match=r"start pose.*panda_joint2\) position outside its "
                                         r"\[-1.763, 1.763\] rad limits: -2.716 rad"):
        plan_throw(config.arm, task, config.planner, config.uncertainty)


def test_a_description_error_names_the_parameter(tmp_path):
    with pytest.raises(ValueError, match=r"arm\.description"):
        reduced_model(ArmDescription(str(tmp_path / "none.urdf"), ("a", "b", "c")))
    ur5 = described("ur5")[0]
    assert ur5.arm.joint_names == ("shoulder_lift_joint", "elbow_joint", "wrist_1_joint")
    values = read_params_file(CONFIG / "ur5.yaml")
    with pytest.raises(ValueError, match="missing: wrist_3_joint"):
        reduced_model(ArmDescription(values["arm.description"], tuple(values["arm.joints"]),
                                     ("shoulder_pan_joint", "wrist_2_joint"), (0.0, 0.0)))


def test_the_budget_names_its_sources_by_the_urdfs_links_and_joints():
    config, _, _ = described("ur5")
    plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty)
    labels = {row["source"]: row["label"] for row in plan.budget.rows()}
    assert config.arm.link_names == ("upper_arm_link", "forearm_link", "wrist_1_link")
    assert labels["link_mass_2"] == "mass of forearm_link"
    assert labels["viscous_friction_1"] == "viscous friction of shoulder_lift_joint"
    assert labels["initial_angle_3"] == "initial angle of wrist_1_joint"
    assert labels["release_delay"] == "release delay"
