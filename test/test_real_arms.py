"""Acceptance for the shipped real arms: 50 random targets per config, every plan checked
with Pinocchio and the URDF's own limits, not with the planner's functions.

For each plan, on every sample of the motion and of the follow-through: the joints within
the URDF's position limits and under its velocity and effort limits, joint 2's and joint
3's axes and the tool frame (Pinocchio's forward kinematics) above the floor plus its
clearance; and the ball let go from Pinocchio's tool state at the release lands on the
target within 5 mm (the parabola in closed form).
"""

import dataclasses

import numpy as np
import pinocchio
import pytest
from described_arms import ROBOTS, described, tool_state

from throw_planner.search.planner import PlanningError, plan_throw

pytestmark = pytest.mark.slow  # 50 targets a robot, each checked with Pinocchio

TARGETS = 50
TARGET_SEED = 8_675_309  # not a seed of any planning code path
TARGET_BOX = ((0.4, 0.85), (0.0, 0.3))  # landing x and height [m] the configs reach
LANDING_TOLERANCE = 0.005  # [m]
SLACK = 1e-9  # rounding of the checks' own arithmetic


def targets() -> np.ndarray:
    rng = np.random.default_rng(TARGET_SEED)
    (x_low, x_high), (y_low, y_high) = TARGET_BOX
    return np.column_stack([rng.uniform(x_low, x_high, TARGETS),
                            rng.uniform(y_low, y_high, TARGETS)])


def landing(position: np.ndarray, velocity: np.ndarray, height: float, gravity: float) -> float:
    """Where a ball from (x, z) with velocity (vx, vz) descends through z = height."""
    rise = velocity[1] ** 2 + 2.0 * gravity * (position[1] - height)
    return float(position[0] + velocity[0] * (velocity[1] + np.sqrt(rise)) / gravity)


def violations(config, model, tool, plan) -> list[str]:
    """What the plan's samples break, by Pinocchio and the URDF (empty: nothing)."""
    arm, task = config.arm, config.task
    data = model.createData()
    motion, braking = plan.evaluation.motion, plan.follow_through
    theta = np.hstack([motion.theta[:, 0], braking.theta])
    theta_dot = np.hstack([motion.theta_dot[:, 0], braking.theta_dot])
    torque = np.hstack([motion.torque[:, 0], braking.torque])
    floor = task.floor_height + task.floor_clearance
    found = []
    for i in range(theta.shape[1]):
        q, v = arm.joint_positions(theta[:, i]), arm.joint_rates(theta_dot[:, i])
        effort = arm.joint_rates(torque[:, i])
        if np.any(q < model.lowerPositionLimit - SLACK) or np.any(
                q > model.upperPositionLimit + SLACK):
            found.append(f"sample {i}: q = {q} outside the URDF's limits")
        if np.any(np.abs(v) > model.velocityLimit + SLACK):
            found.append(f"sample {i}: q_dot = {v} over the URDF's limits")
        if np.any(np.abs(effort) > model.effortLimit + SLACK):
            found.append(f"sample {i}: effort {effort} over the URDF's limits")
        pinocchio.forwardKinematics(model, data, q)
        pinocchio.updateFramePlacements(model, data)
        heights = [data.oMi[2].translation[2], data.oMi[3].translation[2],
                   data.oMf[tool].translation[2]]
        if min(heights) < floor - SLACK:
            found.append(f"sample {i}: heights {np.round(heights, 4)} below {floor}")
    release = motion.sample_count[0] - 1
    position, velocity = tool_state(model, tool, arm.joint_positions(theta[:, release]),
                                    arm.joint_rates(theta_dot[:, release]))
    landed = landing(position, velocity, task.landing_height, arm.gravity)
    if abs(landed - task.landing_x) > LANDING_TOLERANCE:
        found.append(f"lands at {landed:.4f} m, not {task.landing_x:.4f} m")
    return found


@pytest.mark.parametrize("robot", ROBOTS)
def test_random_targets_keep_the_limits_and_land(robot):
    config, model, tool = described(robot)
    planned, refused, broken = 0, [], []
    for landing_x, landing_height in targets():
        task = config.task.aimed_at(float(landing_x), float(landing_height))
        try:
            plan = plan_throw(config.arm, task, config.planner, config.uncertainty)
        except PlanningError as error:
            refused.append(f"({landing_x:.3f}, {landing_height:.3f}): {error}")
            continue
        planned += 1
        broken += [f"({landing_x:.3f}, {landing_height:.3f}) {v}"
                   for v in violations(dataclasses.replace(config, task=task), model, tool,
                                       plan)]
    assert not broken, "\n".join(broken[:20])
    assert planned == TARGETS, "\n".join(refused)

