"""Recorded throws read back from bags as the cell writes them, and `throw-cell identify`'s
refusals: a folder that is no bag, a bag without throws, another arm's joints."""

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from throw_cell.bag import cell_typestore
from throw_cell.calibration import recorded_throws
from throw_cell.cli import main
from throw_planner.model.identification import ReleaseDelay
from throw_planner.motion.follow_through import follow_through
from throw_planner.sensitivity.linearization import evaluate
from throw_sim.plant import TorqueProgram, simulate_throws

STATE, BALL = "sensor_msgs/msg/JointState", "geometry_msgs/msg/PointStamped"
LANDING = "throw_interfaces/msg/Landing"
DELAYS = (0.0004, 0.0007)  # [s] of the two throws' gripper


def write_bag(path, states, balls=(), names=("joint1", "joint2", "joint3"),
              landings=()) -> None:
    """A bag of joint_states rows (stamp, position, velocity, effort), ball points
    (stamp, x, y) and landings (release x, y, planned release time)."""
    typestore = cell_typestore()
    JointState, PointStamped = typestore.types[STATE], typestore.types[BALL]
    Landing = typestore.types[LANDING]
    Model = typestore.types["throw_interfaces/msg/ModelPerturbation"]
    Vector3 = typestore.types["geometry_msgs/msg/Vector3"]
    Header, Time = typestore.types["std_msgs/msg/Header"], typestore.types[
        "builtin_interfaces/msg/Time"]
    Point = typestore.types["geometry_msgs/msg/Point"]

    def header(t: float):
        sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
        return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id="base_link")

    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    joints = writer.add_connection("/joint_states", STATE, typestore=typestore)
    ball = writer.add_connection("/ball", BALL, typestore=typestore)
    landing = writer.add_connection("/landing", LANDING, typestore=typestore)
    for n, (t, position, velocity, effort) in enumerate(states):
        message = JointState(header=header(t), name=list(names),
                             position=np.asarray(position, float),
                             velocity=np.asarray(velocity, float),
                             effort=np.asarray(effort, float))
        writer.write(joints, n, typestore.serialize_cdr(message, STATE))
    for n, (t, x, y) in enumerate(balls):
        message = PointStamped(header=header(t), point=Point(x=x, y=y, z=0.0))
        writer.write(ball, 10_000 + n, typestore.serialize_cdr(message, BALL))
    for n, (x, y, planned) in enumerate(landings):
        message = Landing(
            header=header(0.0), trial_id=n, success=True, message="", landing_x=5.0,
            landing_height=0.0, flight_time=1.0, release_position=Point(x=x, y=y, z=0.0),
            release_velocity=Vector3(x=0.0, y=0.0, z=0.0), initial_offset=np.zeros(3),
            coulomb_friction=0.3, model=Model(*([np.zeros(3)] * 5), 0.0, 0.0),
            planned_release_time=planned)
        writer.write(landing, 20_000 + n, typestore.serialize_cdr(message, LANDING))
    writer.close()


def simulated_throws(arm, task, count: int):
    """Throws back to back as one simulator publishes them: each sample's state and
    commanded effort, the next throw starting one step after the last one's end, the
    ball's first point at the delayed release, the landings with the commanded release;
    (rows, balls, landings, programs, histories)."""
    rows, balls, landings, histories, start = [], [], [], [], 0.0
    programs = [TorqueProgram.from_motion(
        evaluate(arm, task, np.array([x]), 1e-3).motion, 0,
        follow_through(arm, evaluate(arm, task, np.array([x]), 1e-3).motion))
        for x in (0.26, 0.3)[:count]]
    for program, delay in zip(programs, DELAYS, strict=False):
        outcome = simulate_throws(arm, program, np.zeros((1, 3)), 0.3, record=True,
                                  release_delay=delay)
        history = outcome.joint_trajectory[..., 0]
        times = start + program.time_step * np.arange(len(program.torque))
        rows += [(t, history[i, 0], history[i, 1], program.torque[i])
                 for i, t in enumerate(times)]
        x, y = outcome.release_position[0]
        balls.append((start + program.release_time + delay, x, y))
        landings.append((x, y, program.release_time))
        histories.append(history)
        start = times[-1] + program.time_step
    return rows, balls, landings, programs, histories


def test_a_bag_gives_back_each_throw_and_its_release(tmp_path, arm, task):
    rows, balls, landings, programs, histories = simulated_throws(arm, task, 2)
    write_bag(tmp_path / "bag", rows, balls, landings=landings)
    throws = recorded_throws(arm, [tmp_path / "bag"])
    assert len(throws) == 2  # back to back: each begins at rest
    for throw, program, history, delay in zip(throws, programs, histories, DELAYS,
                                              strict=True):
        np.testing.assert_array_equal(throw.theta, history[:, 0])
        np.testing.assert_array_equal(throw.torque, program.torque)
        assert throw.time_step == pytest.approx(program.time_step, abs=1e-9)
        assert throw.release_time == pytest.approx(program.release_time + delay, abs=1e-9)
        assert throw.planned_release_time == program.release_time
    delay = ReleaseDelay.of(throws)
    assert delay.mean == pytest.approx(np.mean(DELAYS), abs=1e-9)
    assert delay.jitter == pytest.approx(np.std(DELAYS, ddof=1), abs=1e-9)


def test_identify_refuses_what_it_cannot_use(tmp_path, arm, task, capsys):
    (tmp_path / "not_a_bag").mkdir()
    assert main(["identify", str(tmp_path / "not_a_bag")]) == 1
    assert "cannot read bag" in capsys.readouterr().err
    resting = [(0.5 * k, [0.1, 1.2, 0.3], [0.0] * 3, [0.0] * 3) for k in range(10)]
    write_bag(tmp_path / "idle", resting)
    assert main(["identify", str(tmp_path / "idle")]) == 1
    assert "holds no throw" in capsys.readouterr().err
    rows, balls, _, _, _ = simulated_throws(arm, task, 1)
    write_bag(tmp_path / "ur5", rows, balls, names=("shoulder_lift_joint", "elbow_joint",
                                                     "wrist_1_joint"))
    assert main(["identify", str(tmp_path / "ur5")]) == 1
    assert "not the arm's ['joint1', 'joint2', 'joint3']" in capsys.readouterr().err
