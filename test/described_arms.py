"""The shipped real-arm configs and their Pinocchio models, for the tests that hold the
planar model and its plans to Pinocchio (not to the planner's own functions)."""

from pathlib import Path

import numpy as np
import pinocchio

from throw_cell.params import CellConfig, load_config, read_params_file
from throw_planner.model.description import ArmDescription, reduced_model

CONFIG = Path(__file__).resolve().parents[1] / "config"
ROBOTS = ("ur5", "panda")


def described(robot: str) -> tuple[CellConfig, object, int]:
    """The config of config/<robot>.yaml, the reduced Pinocchio model (under the config's
    gravity) and its tool frame's id."""
    config = load_config(CONFIG / f"{robot}.yaml")
    values = read_params_file(CONFIG / f"{robot}.yaml")
    description = ArmDescription(values["arm.description"], tuple(values["arm.joints"]),
                                 tuple(values["arm.locked_joints"]),
                                 tuple(values["arm.locked_positions"]), values["arm.tool_frame"])
    model, tool = reduced_model(description)
    model.gravity.linear = np.array([0.0, 0.0, -config.arm.gravity])
    return config, model, tool


def tool_state(model, tool: int, q: np.ndarray,
               v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The tool frame's (x, z) position and velocity by Pinocchio's kinematics."""
    data = model.createData()
    pinocchio.forwardKinematics(model, data, q, np.zeros(len(q)) if v is None else v)
    pinocchio.updateFramePlacements(model, data)
    velocity = pinocchio.getFrameVelocity(model, data, tool, pinocchio.LOCAL_WORLD_ALIGNED)
    return data.oMf[tool].translation[[0, 2]], velocity.linear[[0, 2]]
