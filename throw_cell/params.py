"""The suite's parameters: one schema for the YAML file, the CLI and every node.

`config/throw_cell.yaml` is a ROS 2 parameter file (`/**:` -> `ros__parameters:`,
nested keys joined with dots). The CLI reads it here without ROS; the nodes declare
the same names with descriptors built from `PARAMETERS`. Types are as strict as
ROS's: a double must be written with a decimal point.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from throw_planner.model.arm import MASS_MODELS, ArmModel
from throw_planner.model.description import (
    ArmDescription,
    planar_arm,
    resolve_description,
)
from throw_planner.model.perturbation import PER_JOINT_SOURCES
from throw_planner.model.servo import CONTROLLER_TYPES, JointServo
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.free_flight import FreeFlightConfig
from throw_planner.search.plan_table import TableRange
from throw_planner.search.planner import FLIGHTS, OBJECTIVES, PlannerConfig, Uncertainty
from throw_sim.plant_error import PlantError
from throw_sim.prediction import PlantPrediction

PACKAGE = "throw_cell"


@dataclass(frozen=True)
class ParameterSpec:
    """A parameter: name, default (which fixes its type), meaning, and bounds."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    fixed_length: bool = True  # arrays: as many entries as the default

    @property
    def type_name(self) -> str:
        return _type_name(self.default)


PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("arm.link_lengths", [1.0, 1.0, 0.2], "link lengths l1..l3 [m] (Table I)"),
    ParameterSpec("arm.link_masses", [0.5, 0.5, 0.4], "link masses m1..m3 [kg] (Table I)"),
    ParameterSpec("arm.viscous_friction", [1.0, 1.0, 1.0],
                  "viscous friction per joint [Nms/rad] (Table I), compensated in the plan"),
    ParameterSpec("arm.gravity", 9.81, "gravity for arm and ball [m/s^2]", 0.0, 100.0),
    ParameterSpec("arm.mass_model", "uniform_rod",
                  "uniform_rod: centre of mass mid-link, inertia m l^2/12; point_mass: "
                  "mass at the link's end", choices=MASS_MODELS),
    ParameterSpec("arm.elbow_up", True, "inverse-kinematics branch theta2 > 0"),
    ParameterSpec("arm.joints", ["joint1", "joint2", "joint3"],
                  "the three planar joints, base to tool: names in JointState and "
                  "JointTrajectory; with arm.description, the URDF's joints",
                  fixed_length=True),
    ParameterSpec("arm.description", "",
                  "a robot description (URDF) whose arm.joints are the planar chain: a path "
                  "or package://<package>/<file in its share folder>; '' = the paper's arm "
                  "of arm.link_lengths, link_masses and mass_model"),
    ParameterSpec("arm.locked_joints", [""],
                  "with arm.description: every other joint of the URDF, held at "
                  "arm.locked_positions ([''] = none)", fixed_length=False),
    ParameterSpec("arm.locked_positions", [0.0],
                  "with arm.description: where each of arm.locked_joints is held [rad or m]",
                  fixed_length=False),
    ParameterSpec("arm.tool_frame", "tool0",
                  "with arm.description: the frame whose origin releases the ball"),
    ParameterSpec("arm.position_limits", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                  "[lower, upper] per joint, 6 values [rad]; a pair with lower == upper "
                  "takes the description's limits (none for the paper's arm)"),
    ParameterSpec("arm.velocity_limits", [0.0, 0.0, 0.0],
                  "|q_dot| limit per joint [rad/s]; 0 = the description's (none for the "
                  "paper's arm)", 0.0, 1000.0),
    ParameterSpec("arm.payload_mass", 0.0,
                  "point mass carried at the end-effector during the throw [kg]; the "
                  "model's ball is massless", 0.0, 100.0),
    ParameterSpec("arm.torque_gain", [0.0, 0.0, 0.0],
                  "the actuators' known gains k: a command tau applies (1 + k) tau + o; "
                  "plans compensate them (throw-cell identify finds them)", -0.9, 10.0),
    ParameterSpec("arm.torque_offset", [0.0, 0.0, 0.0],
                  "the actuators' known torque offsets o [Nm], in the robot's joint values",
                  -1000.0, 1000.0),
    ParameterSpec("arm.coulomb_friction", [0.0, 0.0, 0.0],
                  "the joints' known Coulomb friction [Nm] (eq. 50), compensated by plans; "
                  "uncertainty.coulomb_friction is the unknown rest", 0.0, 1000.0),
    ParameterSpec("cell.floor", True,
                  "the cell has a floor at cell.floor_height that every joint axis and the "
                  "tool stay above along the throw and its follow-through; a plan without "
                  "torque limits (the paper's mode) has none, as the paper"),
    ParameterSpec("cell.floor_height", 0.0,
                  "height of the floor [m] (z in the root frame), at most task.landing_height",
                  -10.0, 10.0),
    ParameterSpec("planner.floor_clearance", 0.02,
                  "margin every joint axis and the tool keep above the floor [m]", 0.0, 1.0),
    ParameterSpec("task.landing_x", 5.0, "target landing point x_l [m] (eq. 55)", -100.0, 100.0),
    ParameterSpec("task.landing_velocity", [2.0, -12.0],
                  "ball velocity at landing [vx > 0, vy < 0] [m/s] (eq. 55)"),
    ParameterSpec("task.landing_time", 2.5, "landing time t_l [s] (fixed flight)", 0.0, 100.0),
    ParameterSpec("task.landing_height", 0.0,
                  "landing height y_l [m]: the ball descends through (x_l, y_l); 0 = floor",
                  0.0, 10.0),
    ParameterSpec("task.start_position", [0.0, 0.5],
                  "end-effector start position x_e(0) [m] (eq. 56)"),
    ParameterSpec("task.start_orientation", 0.0,
                  "end-effector start angle from the vertical [rad]", -3.15, 3.15),
    ParameterSpec("planner.sample_time", 0.001,
                  "Delta T of the discretization [s]; adjusted so that t_r is a sample",
                  1e-5, 0.1),
    ParameterSpec("planner.sweep_sample_time", 0.0,
                  "Delta T of the fixed-flight sweep and its refine [s], whose best release "
                  "is then planned on planner.sample_time; 0 = planner.sample_time",
                  0.0, 0.1),
    ParameterSpec("planner.release_x_range", [0.104, 0.47],
                  "search range of the release x_r [m] (Sec. V-B)"),
    ParameterSpec("planner.sweep_step", 0.002, "candidate spacing of the sweep [m]", 1e-5, 1.0),
    ParameterSpec("planner.refine_tolerance", 1.0e-6,
                  "refinement stops when candidates are this close [m]", 1e-9, 0.1),
    ParameterSpec("planner.objective", "initial_angle",
                  "initial_angle: min I_init; coulomb: min |dx_l/dmu_c|; combined: min the "
                  "expected squared miss (the Coulomb shift squared plus the spread) over "
                  "every source with a std (uncertainty.*)", choices=OBJECTIVES),
    ParameterSpec("planner.torque_limits", [100.0, 100.0, 20.0],
                  "per-joint |tau| limits [Nm]; 0 = no limit (the paper has none); free "
                  "flight needs them"),
    ParameterSpec("planner.flight", "free",
                  "free: the planner chooses release point, flight and motion time; fixed: "
                  "release on the task's parabola (the paper's mode, with torque_limits 0)",
                  choices=FLIGHTS),
    ParameterSpec("planner.braking_time_range", [0.1, 1.5],
                  "follow-through: the arm brakes to rest after the release in the shortest "
                  "time of this range [s] within planner.torque_limits (without limits: "
                  "within the throw's own peak torques)"),
    ParameterSpec("planner.free.motion_time_range", [0.08, 0.6],
                  "free flight: bounds of the motion time t_r [s]"),
    ParameterSpec("planner.free.flight_time_range", [0.2, 2.0],
                  "free flight: bounds of the time from release to landing [s]"),
    ParameterSpec("planner.free.max_release_speed", 15.0,
                  "free flight: largest release speed [m/s]", 0.1, 100.0),
    ParameterSpec("planner.free.singularity_margin", 0.1,
                  "free flight: smallest |sin theta_2| along the motion", 0.0, 0.99),
    ParameterSpec("planner.free.refine_starts", 3,
                  "free flight: best grid throws refined with SLSQP", 1, 20),
    ParameterSpec("planner.free.prediction_evaluations", 100,
                  "free flight: the last refine's landing predictions (the plant thrown at "
                  "the quadrature nodes of theta(0) and mu_c; Nelder-Mead from the "
                  "expansion's optimum); 0 = none (the second-order optimum)", 0, 10000),
    ParameterSpec("planner.table.landing_x_range", [3.0, 7.0],
                  "targets x_l [m] of the planner node's plan table (node parameter "
                  "plan_table), at task.landing_height"),
    ParameterSpec("planner.table.step", 0.25, "spacing of the plan table's targets [m]",
                  0.01, 10.0),
    ParameterSpec("planner.table.split", True,
                  "add entries between the plan table's targets where a request would "
                  "refine (a branch's switch, a torque limit's edge): plans there in "
                  "milliseconds, for a longer build"),
    ParameterSpec("uncertainty.initial_angle_std", 0.005,
                  "sigma of the initial joint angles [rad] (eq. 59)", 0.0, 1.0),
    ParameterSpec("uncertainty.coulomb_friction", 1.0,
                  "Coulomb friction coefficient mu_c [Nm] (eq. 50; the paper varies 0..1)",
                  0.0, 100.0),
    ParameterSpec("uncertainty.link_mass_std", [0.01, 0.01, 0.008],
                  "std of the link masses [kg] (budget; default 2% of Table I)", 0.0, 100.0),
    ParameterSpec("uncertainty.link_length_std", [0.001, 0.001, 0.001],
                  "std of the link lengths [m] (budget)", 0.0, 1.0),
    ParameterSpec("uncertainty.viscous_friction_std", [0.1, 0.1, 0.1],
                  "std of the viscous friction coefficients [Nms/rad] (budget; 10%)",
                  0.0, 100.0),
    ParameterSpec("uncertainty.torque_gain_std", [0.01, 0.01, 0.01],
                  "std of the actuators' torque gains k, applied = (1 + k) commanded "
                  "(budget; 1%)", 0.0, 1.0),
    ParameterSpec("uncertainty.torque_offset_std", [0.05, 0.05, 0.05],
                  "std of the actuators' torque offsets [Nm] (budget)", 0.0, 100.0),
    ParameterSpec("uncertainty.payload_mass_std", 0.005,
                  "std of the mass carried at the end-effector [kg] (budget)", 0.0, 100.0),
    ParameterSpec("uncertainty.release_delay_std", 0.001,
                  "std of the moment the gripper lets go [s] (budget)", 0.0, 0.1),
    ParameterSpec("aim.from_landings", False,
                  "aim each target at itself less the mean landing error of the campaigns "
                  "thrown at it (the planner and the Monte-Carlo node; throw_planner.search."
                  "aim): what the model cannot explain"),
    ParameterSpec("aim.window", 1000, "the latest landings per target the bias is taken over",
                  1, 10_000_000),
    # The joint servo around the plan (throw_planner.model.servo): the planner's
    # sensitivities are the closed loop's, the simulators run it on every throw.
    ParameterSpec("controller.type", "open_loop",
                  "open_loop: the plan's torques alone (the paper's); pd: plus kp (q_d - q) "
                  "+ kd (q_dot_d - q_dot) per joint, as joint_trajectory_controller on an "
                  "effort interface", choices=CONTROLLER_TYPES),
    ParameterSpec("controller.kp", [0.0, 0.0, 0.0],
                  "pd: position gain per joint [Nm/rad]", 0.0, 1.0e6),
    ParameterSpec("controller.kd", [0.0, 0.0, 0.0],
                  "pd: velocity gain per joint [Nms/rad]", 0.0, 1.0e5),
    ParameterSpec("controller.rate", 1000.0,
                  "pd: command updates per second [Hz], the command held in between",
                  1.0, 1.0e6),
    ParameterSpec("controller.torque_reserve", 0.1,
                  "pd: the fraction of each torque limit the planner leaves to the feedback",
                  0.0, 0.9),
    ParameterSpec("simulation.substeps", 4, "RK4 steps per torque sample (at least one per "
                  "controller update)", 1, 1000),
    # The emulated robot: what the simulated arm has that the planner's model does not
    # (throw_sim.plant_error); every simulated throw, on top of its goal's perturbation.
    ParameterSpec("plant.link_mass_offset", [0.0, 0.0, 0.0],
                  "the simulated arm's link masses minus the model's [kg]", -100.0, 100.0),
    ParameterSpec("plant.link_length_offset", [0.0, 0.0, 0.0],
                  "the simulated arm's link lengths minus the model's [m]", -10.0, 10.0),
    ParameterSpec("plant.viscous_friction_offset", [0.0, 0.0, 0.0],
                  "the simulated arm's viscous friction minus the model's [Nms/rad]",
                  -100.0, 100.0),
    ParameterSpec("plant.torque_gain", [0.0, 0.0, 0.0],
                  "the simulated actuators' gains k: they apply (1 + k) commanded + offset",
                  -0.9, 10.0),
    ParameterSpec("plant.torque_offset", [0.0, 0.0, 0.0],
                  "the simulated actuators' torque offsets [Nm]", -1000.0, 1000.0),
    ParameterSpec("plant.payload_mass_offset", 0.0,
                  "the simulated payload's mass minus arm.payload_mass [kg]", -100.0, 100.0),
    ParameterSpec("plant.coulomb_friction", [0.0, 0.0, 0.0],
                  "the simulated arm's Coulomb friction per joint [Nm] (eq. 50), besides a "
                  "goal's mu_c", 0.0, 1000.0),
    ParameterSpec("plant.release_delay", 0.0,
                  "the simulated gripper's mean delay after the planned release [s]",
                  -1.0, 1.0),
    ParameterSpec("plant.release_delay_jitter", 0.0,
                  "std of the simulated gripper's delay from throw to throw [s]", 0.0, 1.0),
    ParameterSpec("plant.seed", 0, "seed of the release jitter's draws", 0, 2**31 - 1),
    ParameterSpec("montecarlo.trials", 2000, "Monte-Carlo trials per campaign", 1, 10_000_000),
    ParameterSpec("montecarlo.seed", 0, "seed of the Monte-Carlo perturbations", 0, 2**31 - 1),
)
SPECS = {spec.name: spec for spec in PARAMETERS}


@dataclass(frozen=True)
class CellConfig:
    """Everything the core needs, built from validated parameter values."""

    arm: ArmModel
    task: ThrowTask
    planner: PlannerConfig
    uncertainty: Uncertainty
    substeps: int
    trials: int
    seed: int
    table: TableRange = field(default_factory=TableRange)
    description_file: str = ""  # arm.description's URDF file, '' for the paper's arm
    plant: PlantError = field(default_factory=PlantError)  # the simulators' arm's own errors
    # the drives' limits [Nm] (0: none), where the simulators saturate a command; the
    # planner plans within planner.torque_limits, less the servo's reserve
    drive_limits: tuple[float, float, float] = (0.0, 0.0, 0.0)


def default_params_file() -> Path:
    """The package's config/throw_cell.yaml, installed in share/throw_cell/config."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            return Path(get_package_share_directory(PACKAGE)) / "config" / "throw_cell.yaml"
        except (PackageNotFoundError, LookupError, ValueError, OSError):
            pass
    except ImportError:
        pass
    return Path(sys.prefix) / "share" / PACKAGE / "config" / "throw_cell.yaml"


def read_params_sections(path: Path | str) -> dict[str, dict[str, Any]]:
    """{section: flat {dotted name: value}} of a ROS 2 parameter file, checked.

    Every section must be a `ros__parameters:` mapping and every parameter must have
    a value: what rcl would refuse, said with the file, the section and the name.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"params file {path} does not exist") from None
    except yaml.YAMLError as error:
        raise ValueError(f"params file {path} is not valid YAML: {error}") from None
    if not isinstance(document, dict):
        raise ValueError(f"params file {path} must map node names to "
                         "'ros__parameters:' sections")
    sections = {}
    for name, section in document.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"),
                                                           dict):
            raise ValueError(f"params file {path}: section '{name}' needs a "
                             "'ros__parameters:' mapping")
        flat = flatten(section["ros__parameters"])
        for key, value in flat.items():
            if value is None or value == []:
                raise ValueError(f"params file {path}: parameter '{key}' (section "
                                 f"'{name}') has no value")
        sections[str(name)] = flat
    return sections


def read_params_file(path: Path | str) -> dict[str, Any]:
    """Flat {dotted name: value} of the `/**` section of a ROS 2 parameter file."""
    sections = read_params_sections(path)
    if "/**" not in sections:
        raise ValueError(f"params file {path} needs a '/**: ros__parameters:' mapping")
    return sections["/**"]


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def check_value(name: str, value: Any, specs: Mapping[str, ParameterSpec] = SPECS) -> Any:
    """Check one value against its spec (type, bounds, choices); return it unchanged."""
    spec = specs.get(name)
    if spec is None:
        raise ValueError(f"unknown parameter '{name}'")
    if _type_name(value) != spec.type_name:
        hint = (" (write doubles with a decimal point, e.g. 1.0)"
                if spec.type_name.startswith("double") and "integer" in _type_name(value)
                else "")
        raise ValueError(f"parameter '{name}' must be {spec.type_name}, got "
                         f"{_type_name(value)} {value!r}{hint}")
    if isinstance(spec.default, list) and spec.fixed_length and len(value) != len(spec.default):
        raise ValueError(f"parameter '{name}' must have {len(spec.default)} entries, "
                         f"got {len(value)}")
    numbers = value if isinstance(value, list) else [value]
    for number in numbers:
        if isinstance(number, float) and number != number:
            raise ValueError(f"parameter '{name}' must not be NaN")
        if spec.minimum is not None and not isinstance(number, str) and not (
                spec.minimum <= number <= spec.maximum):
            raise ValueError(f"parameter '{name}' = {number} is outside "
                             f"[{spec.minimum}, {spec.maximum}]")
    if spec.choices and value not in spec.choices:
        raise ValueError(f"parameter '{name}' must be one of {', '.join(spec.choices)}; "
                         f"got {value!r}")
    return value


def resolve(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults updated with checked overrides."""
    values = {spec.name: spec.default for spec in PARAMETERS}
    for name, value in overrides.items():
        values[name] = check_value(name, value)
    return values


def build_config(values: Mapping[str, Any]) -> CellConfig:
    """The core's dataclasses from a full set of parameter values."""
    v = values
    arm, effort = build_arm(v)
    drive_limits = tuple(limit or described for limit, described in
                         zip(v["planner.torque_limits"], effort, strict=True))
    torque_limits = tuple(arm.servo.planning_limits(drive_limits).tolist())
    task = ThrowTask(v["task.landing_x"], tuple(v["task.landing_velocity"]),
                     v["task.landing_time"], tuple(v["task.start_position"]),
                     v["task.start_orientation"], v["task.landing_height"],
                     v["cell.floor_height"] if v["cell.floor"] else None,
                     v["planner.floor_clearance"])
    free = FreeFlightConfig(tuple(v["planner.free.motion_time_range"]),
                            tuple(v["planner.free.flight_time_range"]),
                            v["planner.free.max_release_speed"],
                            v["planner.free.singularity_margin"], v["planner.free.refine_starts"],
                            v["planner.free.prediction_evaluations"])
    planner = PlannerConfig(v["planner.sample_time"], tuple(v["planner.release_x_range"]),
                            v["planner.sweep_step"], v["planner.refine_tolerance"],
                            v["planner.objective"], torque_limits,
                            v["planner.flight"], free, tuple(v["planner.braking_time_range"]),
                            PlantPrediction() if v["planner.free.prediction_evaluations"]
                            else None, v["planner.sweep_sample_time"])
    uncertainty = Uncertainty(
        v["uncertainty.initial_angle_std"], v["uncertainty.coulomb_friction"],
        *(tuple(v[f"uncertainty.{kind}_std"]) for kind in PER_JOINT_SOURCES),
        v["uncertainty.payload_mass_std"], v["uncertainty.release_delay_std"])
    table = TableRange(tuple(v["planner.table.landing_x_range"]), v["planner.table.step"],
                       v["planner.table.split"])
    description = (str(resolve_description(v["arm.description"])) if v["arm.description"]
                   else "")
    plant = build_plant_error(v)
    plant.check(arm)
    return CellConfig(arm, task, planner, uncertainty, v["simulation.substeps"],
                      v["montecarlo.trials"], v["montecarlo.seed"], table, description, plant,
                      drive_limits)


PLANT_FIELDS = {"link_mass": "plant.link_mass_offset", "link_length": "plant.link_length_offset",
                "viscous_friction": "plant.viscous_friction_offset",
                "torque_gain": "plant.torque_gain", "torque_offset": "plant.torque_offset"}
"""The plant.* per-joint parameters by the budget's source kinds."""


def plant_parameters(plant: PlantError) -> dict[str, Any]:
    """The plant.* parameter values of a PlantError (`build_plant_error`'s inverse)."""
    errors = plant.errors
    values: dict[str, Any] = {name: [float(errors.get(f"{kind}_{j + 1}", 0.0)) for j in range(3)]
                              for kind, name in PLANT_FIELDS.items()}
    values.update({"plant.payload_mass_offset": float(errors.get("payload_mass", 0.0)),
                   "plant.release_delay": float(errors.get("release_delay", 0.0)),
                   "plant.coulomb_friction": [float(v) for v in plant.coulomb_friction],
                   "plant.release_delay_jitter": float(plant.release_delay_jitter),
                   "plant.seed": int(plant.seed)})
    return values


def build_plant_error(values: Mapping[str, Any]) -> PlantError:
    """The simulated arm's own errors of the plant.* parameters."""
    model = {f"{kind}_{j + 1}": value for kind, name in PLANT_FIELDS.items()
             for j, value in enumerate(values[name])}
    model["payload_mass"] = values["plant.payload_mass_offset"]
    model["release_delay"] = values["plant.release_delay"]
    return PlantError(model, tuple(values["plant.coulomb_friction"]),
                      values["plant.release_delay_jitter"], values["plant.seed"])


def build_servo(values: Mapping[str, Any]) -> JointServo:
    """The joint servo of the controller.* parameters (open loop: no gains, no reserve)."""
    if values["controller.type"] == "open_loop":
        return JointServo(rate=values["controller.rate"])
    return JointServo(tuple(values["controller.kp"]), tuple(values["controller.kd"]),
                      values["controller.rate"], values["controller.torque_reserve"])


def build_arm(values: Mapping[str, Any]) -> tuple[ArmModel, tuple[float, ...]]:
    """The arm of the parameters (the paper's, or arm.description's reduced to arm.joints)
    and the description's effort limits (zeros for the paper's arm)."""
    v = values
    lower, upper = v["arm.position_limits"][0::2], v["arm.position_limits"][1::2]
    choices = {"viscous_friction": tuple(v["arm.viscous_friction"]), "gravity": v["arm.gravity"],
               "elbow_up": v["arm.elbow_up"], "payload_mass": v["arm.payload_mass"],
               "torque_gain": tuple(v["arm.torque_gain"]),
               "coulomb_friction": tuple(v["arm.coulomb_friction"]),
               "servo": build_servo(v)}
    if not v["arm.description"]:
        arm = ArmModel(tuple(v["arm.link_lengths"]), tuple(v["arm.link_masses"]),
                       mass_model=v["arm.mass_model"], joint_names=tuple(v["arm.joints"]),
                       **choices)
        effort = (0.0,) * 3
    else:
        locked = [(n, p) for n, p in zip(v["arm.locked_joints"], v["arm.locked_positions"],
                                         strict=False) if n]
        if len([n for n in v["arm.locked_joints"] if n]) != len(locked) or len(
                v["arm.locked_joints"]) != len(v["arm.locked_positions"]):
            raise ValueError("parameters 'arm.locked_joints' and 'arm.locked_positions' must "
                             "be parallel lists")
        description = ArmDescription(v["arm.description"], tuple(v["arm.joints"]),
                                     tuple(n for n, _ in locked), tuple(p for _, p in locked),
                                     v["arm.tool_frame"])
        arm, effort = planar_arm(description, **choices)
    position = tuple(pair if pair[0] < pair[1] else described for pair, described in
                     zip(zip(lower, upper, strict=True), arm.position_limits, strict=True))
    velocity = tuple(limit or described for limit, described in
                     zip(v["arm.velocity_limits"], arm.velocity_limits, strict=True))
    offset = tuple(arm.joint_rates(np.asarray(v["arm.torque_offset"], dtype=float)).tolist())
    return replace(arm, position_limits=position, velocity_limits=velocity,
                   torque_offset=offset), effort


def load_config(paths: Path | str | Sequence[Path | str] | None = None) -> CellConfig:
    """Read, check and build the configuration of a params file (default: the package's),
    or of several in order, a later file's values replacing an earlier's (as rcl reads
    several --params-file)."""
    if paths is None:
        paths = [default_params_file()]
    elif isinstance(paths, str | Path):
        paths = [paths]
    values: dict[str, Any] = {}
    for path in paths:
        values.update(read_params_file(path))
    return build_config(resolve(values))


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list) and value:
        kinds = {_type_name(item) for item in value}
        if len(kinds) == 1 and kinds <= {"bool", "integer", "double", "string"}:
            return f"{kinds.pop()}_array"
    return type(value).__name__
