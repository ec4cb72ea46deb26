"""A real arm's planar chain from its robot description (URDF), read with Pinocchio.

The method needs three revolute joints with parallel horizontal axes under gravity:
a UR5's shoulder_lift, elbow and wrist_1, a Panda's joints 2, 4 and 6 with the others
held. `reduced_model` builds the URDF's model and locks every other joint
(`pinocchio.buildReducedModel`, which lumps the held bodies into the links);
`planar_arm` reads off the reduced model, at q = 0, what `ArmModel` needs: each link's
mass, centre of mass and inertia about its joint axis, the in-plane vectors between the
joint axes and to the tool frame, the joints' signs and offsets, and the URDF's limits.

The plane is the root frame's x-z plane: x the throwing direction, z up. The joint
axes must be along the root frame's y (either sign); a rotation q about +y turns a link
from +x towards -z, so its planar angle turns by -q (`ArmModel.joint_signs`).
"""

from __future__ import annotations

import os
import sysconfig
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel

PACKAGE_PREFIX = "package://"
AXIS_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ArmDescription:
    """Which URDF, which of its joints are planar, and where the others are held."""

    description: str  # a path, or package://<package>/<path in its share folder>
    joints: tuple[str, str, str]
    locked_joints: tuple[str, ...] = ()
    locked_positions: tuple[float, ...] = ()
    tool_frame: str = "tool0"

    def __post_init__(self) -> None:
        for name in ("joints", "locked_joints", "locked_positions"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if len(self.joints) != JOINT_COUNT or len(set(self.joints)) != JOINT_COUNT:
            raise ValueError(f"arm.joints must name {JOINT_COUNT} different joints, "
                             f"got {list(self.joints)}")
        if len(self.locked_joints) != len(self.locked_positions):
            raise ValueError(f"arm.locked_joints ({len(self.locked_joints)}) and "
                             f"arm.locked_positions ({len(self.locked_positions)}) must be "
                             "parallel lists")
        if set(self.locked_joints) & set(self.joints):
            raise ValueError(f"arm.locked_joints holds planar joints "
                             f"{sorted(set(self.locked_joints) & set(self.joints))}")


def resolve_description(description: str) -> Path:
    """The URDF file of a path or of package://<package>/<path>: the package's share
    folder under each prefix of AMENT_PREFIX_PATH, then under the Python environment's
    cmeel prefix (where PyPI's example-robot-data installs)."""
    if not description.startswith(PACKAGE_PREFIX):
        path = Path(description).expanduser()
        if not path.is_file():
            raise ValueError(f"arm.description {description!r}: no such file")
        return path
    package, _, relative = description[len(PACKAGE_PREFIX):].partition("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [str(Path(p) / "cmeel.prefix") for p in _site_packages()]
    for prefix in prefixes:
        path = Path(prefix) / "share" / package / relative
        if path.is_file():
            return path
    raise ValueError(f"arm.description {description!r}: package {package!r} has no file "
                     f"{relative!r} under {', '.join(prefixes) or 'any prefix'}")


def _site_packages() -> list[str]:
    return sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})


def reduced_model(arm: ArmDescription):
    """The Pinocchio model of the URDF with every joint but the three planar ones locked,
    and the tool frame's id in it."""
    import pinocchio

    model = pinocchio.buildModelFromUrdf(str(resolve_description(arm.description)))
    names = list(model.names)[1:]  # [0] is the universe
    for name in (*arm.joints, *arm.locked_joints):
        if name not in names:
            raise ValueError(f"arm: the description has no joint {name!r}; its joints: "
                             f"{', '.join(names)}")
    missing = [n for n in names if n not in arm.joints and n not in arm.locked_joints]
    if missing:
        raise ValueError(f"arm.locked_joints must list every joint but arm.joints; "
                         f"missing: {', '.join(missing)}")
    reference = pinocchio.neutral(model)
    locked = []
    for name, position in zip(arm.locked_joints, arm.locked_positions, strict=True):
        joint = model.getJointId(name)
        if model.joints[joint].nq != 1:
            raise ValueError(f"arm.locked_joints: {name!r} is not a one-axis joint")
        reference[model.joints[joint].idx_q] = position
        locked.append(joint)
    reduced = pinocchio.buildReducedModel(model, locked, reference)
    if list(reduced.names)[1:] != list(arm.joints):
        raise ValueError(f"arm.joints must run from the base to the tool, in the "
                         f"description's order {list(reduced.names)[1:]}")
    if not reduced.existFrame(arm.tool_frame):
        raise ValueError(f"arm.tool_frame: the description has no frame {arm.tool_frame!r}")
    return reduced, reduced.getFrameId(arm.tool_frame)


def planar_arm(arm: ArmDescription,
               **model_choices) -> tuple[ArmModel, tuple[float, float, float]]:
    """The ArmModel of a described arm and the URDF's effort limits of its joints [Nm];
    model_choices are ArmModel's own (viscous friction, gravity, elbow branch, payload),
    and limits given there override the URDF's."""
    import pinocchio

    model, tool = reduced_model(arm)
    data = model.createData()
    zero = np.zeros(JOINT_COUNT)
    pinocchio.forwardKinematics(model, data, zero)
    pinocchio.updateFramePlacements(model, data)
    pinocchio.computeJointJacobians(model, data, zero)
    normal = np.array([0.0, 1.0, 0.0])
    signs, axes, bodies = [], [], []
    for j in range(1, JOINT_COUNT + 1):
        axis = pinocchio.getJointJacobian(model, data, j, pinocchio.WORLD)[3:, j - 1]
        if abs(abs(axis @ normal) - 1.0) > AXIS_TOLERANCE:
            raise ValueError(f"arm.joints: {model.names[j]}'s axis {np.round(axis, 6).tolist()} "
                             "is not along the root frame's y at the held joints' positions: "
                             "the three joints must turn in the x-z plane")
        signs.append(-float(np.sign(axis @ normal)))
        axes.append(data.oMi[j].translation)
        bodies.append(next(f.name for f in model.frames
                           if f.parentJoint == j and f.type == pinocchio.FrameType.BODY))
    points = [_in_plane(p) for p in (*axes, data.oMf[tool].translation)]
    bones = [points[j + 1] - points[j] for j in range(JOINT_COUNT)]
    lengths = [float(np.hypot(*b)) for b in bones]
    if min(lengths) < 1e-6:
        raise ValueError(f"arm: the in-plane distances between the joints and the tool "
                         f"{np.round(lengths, 6).tolist()} must be positive")
    directions = [float(np.arctan2(b[1], b[0])) for b in bones]  # psi_j at q = 0
    masses, coms, gyrations = [], [], []
    for j, psi in enumerate(directions, start=1):
        inertia, placement = model.inertias[j], data.oMi[j]
        offset = _in_plane(placement.act(inertia.lever)) - points[j - 1]
        along = np.array([np.cos(psi), np.sin(psi)])
        across = np.array([-np.sin(psi), np.cos(psi)])
        rotation = placement.rotation
        about_axis = normal @ rotation @ inertia.inertia @ rotation.T @ normal  # at the COM
        masses.append(float(inertia.mass))
        coms.append((float(offset @ along), float(offset @ across)))
        gyrations.append(float(about_axis / inertia.mass + offset @ offset))
    limits = {
        "position_limits": tuple(zip(model.lowerPositionLimit.tolist(),
                                     model.upperPositionLimit.tolist(), strict=True)),
        "velocity_limits": tuple(model.velocityLimit.tolist()),
    }
    planar = ArmModel(link_lengths=tuple(lengths), link_masses=tuple(masses),
                      joint_names=tuple(arm.joints), link_names=tuple(bodies),
                      link_com=tuple(coms), link_gyration=tuple(gyrations),
                      base_position=tuple(points[0].tolist()), joint_signs=tuple(signs),
                      joint_offsets=(directions[0], directions[1] - directions[0],
                                     directions[2] - directions[1]),
                      **{**limits, **model_choices})
    return planar, tuple(model.effortLimit.tolist())


def _in_plane(point: np.ndarray) -> np.ndarray:
    """(x, z) of a point in the root frame."""
    return np.array([point[0], point[2]])
