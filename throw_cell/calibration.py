"""Recorded throws from bags, and the identified arm as a parameter file.

A bag of the cell holds each simulator's `joint_states` (position, velocity and the
commanded effort, in the robot's own joint values, a message per sample during a
throw) and `ball` (the ball's path from the moment it left the gripper). A throw is a
run of joint states at one equal step; the ball's first point after the run began is
its release, and the landing that starts where that ball does says when the release was
commanded. `throw-cell identify` fits the arm to them (`model.identification`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from throw_planner.model.arm import JOINT_COUNT, ArmModel
from throw_planner.model.identification import (
    PARAMETERS,
    Z95,
    Identification,
    RecordedThrow,
    ReleaseDelay,
    identify,
    unit,
)

STATE_TYPE = "sensor_msgs/msg/JointState"
BALL_TYPE = "geometry_msgs/msg/PointStamped"
LANDING_TYPE = "throw_interfaces/msg/Landing"
STEP_TOLERANCE = 1e-7  # [s]: stamps carry nanoseconds
MIN_SAMPLES = 5  # a shorter run of equal steps is not a throw


class BagError(ValueError):
    """A bag that cannot be read, or holds nothing to identify from."""


@dataclass
class StateStream:
    """One simulator's joint states and ball points, in stamp order."""

    names: list[str] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)
    rows: list[np.ndarray] = field(default_factory=list)  # position, velocity, effort (9,)
    balls: list[tuple[float, float, float]] = field(default_factory=list)  # stamp, x, y
    # a landing's planned release by its release point (each simulator's landings share
    # one topic; a throw's ball starts at its landing's release point, bit for bit)
    planned_releases: dict[tuple[float, float], float] = field(default_factory=dict)


def read_bag_streams(bag: Path) -> dict[str, StateStream]:
    """Each namespace's joint states and ball points of a bag, with the landings' planned
    releases; BagError if it cannot be read."""
    from rosbags.rosbag2 import Reader

    from throw_cell.bag import cell_typestore

    streams: dict[str, StateStream] = {}
    planned: dict[tuple[float, float], float] = {}
    typestore = cell_typestore()
    kinds = {STATE_TYPE: "joint_states", BALL_TYPE: "ball", LANDING_TYPE: "landing"}
    try:
        with Reader(bag) as reader:
            wanted = [c for c in reader.connections if kinds.get(c.msgtype) == c.topic.rsplit(
                "/", 1)[-1]]
            for connection, _, raw in reader.messages(connections=wanted):
                message = typestore.deserialize_cdr(raw, connection.msgtype)
                if connection.msgtype == LANDING_TYPE:
                    if message.planned_release_time > 0:
                        point = message.release_position
                        planned[(point.x, point.y)] = message.planned_release_time
                    continue
                stream = streams.setdefault(connection.topic.rsplit("/", 1)[0], StateStream())
                stamp = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
                if connection.msgtype == BALL_TYPE:
                    stream.balls.append((stamp, message.point.x, message.point.y))
                    continue
                if len(message.position) != JOINT_COUNT or len(message.velocity) != (
                        JOINT_COUNT) or len(message.effort) != JOINT_COUNT:
                    continue  # not a throwing arm's state
                stream.names = list(message.name)
                stream.stamps.append(stamp)
                stream.rows.append(np.concatenate([message.position, message.velocity,
                                                   message.effort]))
    except Exception as error:  # rosbags' errors, a damaged file, a folder that is no bag
        raise BagError(f"cannot read bag {bag}: {error}") from None
    for stream in streams.values():
        stream.planned_releases = planned
    return streams


def identify_bags(arm: ArmModel, bags: Sequence[Path],
                  progress: Callable[[int, int], None] = lambda read, total: None
                  ) -> Identification:
    """The arm identified from the throws of the bags (`model.identification.identify`);
    progress(bags read, bags) after each bag. ValueError says why not."""
    return identify(arm, recorded_throws(arm, bags, progress))


def recorded_throws(arm: ArmModel, bags: Sequence[Path],
                    progress: Callable[[int, int], None] = lambda read, total: None
                    ) -> list[RecordedThrow]:
    """Every throw of the bags in the arm's planar angles; BagError for a bag that cannot
    be read, holds another arm's joints, or holds no throw."""
    throws = []
    for read, bag in enumerate(bags, 1):
        found = []
        for namespace, stream in read_bag_streams(Path(bag)).items():
            if not stream.rows:
                continue
            if stream.names != list(arm.joint_names):
                raise BagError(f"bag {bag}: {namespace or '/'}joint_states are of joints "
                               f"{stream.names}, not the arm's {list(arm.joint_names)}")
            found += stream_throws(arm, stream)
        if not found:
            raise BagError(f"bag {bag} holds no throw: no run of {MIN_SAMPLES} or more "
                           "joint states at equal steps (record a campaign or a throw)")
        throws += found
        progress(read, len(bags))
    return throws


def stream_throws(arm: ArmModel, stream: StateStream) -> list[RecordedThrow]:
    """The throws of a stream: runs of joint states at one equal step, each begun at
    rest (a throw's first sample has zero velocities, a resting state too), with the
    release at the first ball point stamped within the run."""
    order = np.argsort(stream.stamps, kind="stable")
    stamps, rows = np.asarray(stream.stamps)[order], np.asarray(stream.rows)[order]
    balls = sorted(stream.balls)
    ball_stamps = np.array([ball[0] for ball in balls])
    at_rest = np.all(rows[:, 3:6] == 0.0, axis=1)
    runs, start = [], 0
    for i in range(1, len(stamps) + 1):
        if i < len(stamps) and not at_rest[i] and stamps[i] > stamps[i - 1] and (
                i - start < 2 or abs((stamps[i] - stamps[i - 1])
                                     - (stamps[start + 1] - stamps[start])) <= STEP_TOLERANCE):
            continue
        if i - start >= MIN_SAMPLES:
            runs.append((start, i))
        start = i
    throws = []
    for first, end in runs:
        run, step = rows[first:end], float(stamps[first + 1] - stamps[first])
        within = np.flatnonzero((ball_stamps >= stamps[first])
                                & (ball_stamps <= stamps[end - 1]))
        release, planned = float("inf"), float("nan")
        if len(within):
            stamp, x, y = balls[within[0]]
            release = stamp - stamps[first]
            planned = stream.planned_releases.get((x, y), float("nan"))
        throws.append(RecordedThrow(step, arm.planar_angles(run[:, :3].T).T,
                                    arm.joint_rates(run[:, 3:6].T).T,
                                    arm.joint_rates(run[:, 6:].T).T, release, planned))
    return throws


def identified_parameters(identification: Identification) -> dict:
    """The `/**` parameters of the identified arm (arm.*: masses, payload, viscous and
    Coulomb friction, actuators) and their posterior stds (uncertainty.*; the unknown
    Coulomb friction uncertainty.coulomb_friction the largest joint's). Joint 1's torque
    gain is the unit of the rest and keeps its value (its std 0); a one-way joint's
    Coulomb friction keeps its nominal value, its offset holding the rest, and
    uncertainty.coulomb_friction its prior."""
    arm, delay = identification.arm(), identification.release_delay
    stds = dict(zip(PARAMETERS, identification.std.tolist(), strict=True))
    stds["torque_gain_1"] = 0.0

    def per_joint(kind: str) -> list[float]:
        return [round(stds[f"{kind}_{j + 1}"], 9) for j in range(JOINT_COUNT)]

    return {"arm.link_masses": rounded(arm.link_masses),
            "arm.payload_mass": round(arm.payload_mass, 9),
            "arm.viscous_friction": rounded(arm.viscous_friction),
            "arm.torque_gain": rounded(arm.torque_gain),
            "arm.torque_offset": rounded(arm.joint_rates(np.asarray(arm.torque_offset))),
            "arm.coulomb_friction": rounded(arm.coulomb_friction),
            "uncertainty.link_mass_std": per_joint("link_mass"),
            "uncertainty.payload_mass_std": round(stds["payload_mass"], 9),
            "uncertainty.viscous_friction_std": per_joint("viscous_friction"),
            "uncertainty.torque_gain_std": per_joint("torque_gain"),
            "uncertainty.torque_offset_std": per_joint("torque_offset"),
            **({} if identification.one_way else {  # the unknown rest of Coulomb's
                "uncertainty.coulomb_friction": max(per_joint("coulomb_friction"))}),
            **({} if delay is None else {  # its rms: the planner does not shift the release
                "uncertainty.release_delay_std": round(float(np.hypot(delay.mean,
                                                                      delay.jitter)), 9)})}


def rounded(values) -> list[float]:
    return [round(float(v), 9) for v in values]


def parameter_file_text(identification: Identification, bags: list[Path]) -> str:
    """A ROS 2 parameter file of `identified_parameters`, nested as config/throw_cell.yaml
    is, its header saying where it comes from and what the data left out."""
    tree: dict = {}
    for name, value in identified_parameters(identification).items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    one_way = "".join(f"#   {name}: joint {name[-1]} moved one way only; its torque offset "
                      "holds o - mu sign(theta_dot)\n" for name in identification.one_way)
    header = (f"# The arm identified by throw-cell identify from {identification.throws} "
              f"throws ({identification.samples} samples) of\n"
              + "".join(f"#   {bag}\n" for bag in bags)
              + "# Load it after the cell's own file:\n"
              "#   throw-cell up --params-file config/throw_cell.yaml --params-file THIS\n"
              "# Masses, frictions and offsets are in units of joint 1's actuator (its gain "
              "is not in\n# the data); uncertainty.* are the posterior stds. In an emulated "
              "cell (plant.*),\n# set them on the planner only: the simulators' arm is the "
              "model's plus plant.*.\n" + one_way)
    return header + yaml.safe_dump({"/**": {"ros__parameters": tree}}, sort_keys=False)


def identification_summary(identification: Identification) -> dict:
    """What `throw-cell identify` prints: each parameter with its interval, the fit."""
    values, intervals = identification.values(), identification.intervals()
    return {"throws": identification.throws, "samples": identification.samples,
            "condition": identification.condition,
            "residual_rms": identification.residual_rms.tolist(),
            "nominal_residual_rms": identification.nominal_residual_rms.tolist(),
            "one_way": list(identification.one_way),
            "parameters": [{"name": name, "value": values[name], "std": float(std),
                            "interval_95": list(intervals[name]), "unit": unit(name)}
                           for name, std in zip(values, identification.std, strict=True)
                           if name not in identification.one_way] + delay_rows(
                               identification.release_delay)}


def delay_rows(delay: ReleaseDelay | None) -> list[dict]:
    """The release delay's mean and jitter as rows of `identification_summary`."""
    if delay is None:
        return []
    return [{"name": name, "value": value, "std": std,
             "interval_95": [value - Z95 * std, value + Z95 * std], "unit": "s"}
            for name, value, std in (("release_delay", delay.mean, delay.mean_std),
                                     ("release_delay_jitter", delay.jitter, delay.jitter_std))]
