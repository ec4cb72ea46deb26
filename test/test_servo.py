"""The joint servo: the plant's closed loop against a numpy reference, and the closed
loop's sensitivities (every source) against central differences of that plant."""

from dataclasses import replace

import numpy as np
import pytest
from described_arms import CONFIG

from throw_cell.messages import compact_program, compact_torques, servo_override
from throw_cell.params import load_config
from throw_planner.model.arm import ArmModel
from throw_planner.model.servo import JointServo, loop_gains, reference_state, with_gain_scale
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.motion.quintic import quintic_rest_to_state
from throw_planner.search.planner import PlannerConfig, PlanningError, plan_throw
from throw_planner.sensitivity.coulomb_pattern import coulomb_pattern
from throw_planner.sensitivity.linearization import (
    evaluate_motion,
    pattern_sensitivities,
    servo_hold_reason,
)
from throw_planner.sensitivity.uncertainty import PAPER_SOURCES, Uncertainty
from throw_sim.model_trials import plant_sensitivity
from throw_sim.plant import TorqueProgram, commanded_torque, integrate_numpy, simulate_throws

# The paper's arm under a PD servo of ~30 rad/s on each joint's inertia, about critically
# damped (its light link 3 gets a soft one: the hold bounds kd3 by its 0.0035 kg m^2)
PAPER_SERVO = JointServo((700.0, 500.0, 4.0), (47.0, 34.0, 0.26), 1000.0, 0.1)
SUBSTEPS = 4  # RK4 steps per sample: the plant's own error far below the differences
ANGLE_STEP, FRICTION_STEP = 1e-5, 1e-4  # [rad], [Nm]
FRICTION_SUBSTEPS = 64  # Coulomb's sign law converges at first order in the plant's step


@pytest.fixture(scope="module")
def paper_plan():
    """A free-flight plan to 5 m (raised bin, [100, 100, 20] Nm) of the paper's arm under
    PAPER_SERVO."""
    arm = ArmModel(servo=PAPER_SERVO)
    task = ThrowTask(landing_x=5.0, landing_height=0.3)
    config = PlannerConfig(flight="free", torque_limits=(90.0, 90.0, 18.0))
    return arm, task, plan_throw(arm, task, config, Uncertainty(0.005, 1.0), "combined")


@pytest.fixture(scope="module", params=["paper", "ur5", "panda"])
def closed_loop(request, paper_plan):
    """(arm, task, plan) of the paper's arm under PAPER_SERVO and of each shipped real-arm
    config (which ship pd), the plan of its own target."""
    if request.param == "paper":
        return paper_plan
    config = load_config(CONFIG / f"{request.param}.yaml")
    assert not config.arm.servo.open_loop
    return config.arm, config.task, plan_throw(config.arm, config.task, config.planner,
                                               config.uncertainty)


def test_the_closed_loop_plant_equals_a_numpy_rk4(paper_plan):
    """The kernel's held feedback, saturation and release equal the numpy reference's,
    with the servo updated every second step and a payload that leaves with the ball."""
    arm, _, plan = paper_plan
    arm = replace(arm, payload_mass=0.2, servo=replace(PAPER_SERVO, rate=500.0))
    program = TorqueProgram.of_plan(plan)
    offsets = np.array([[0.0, 0.0, 0.0], [0.01, -0.02, 0.005], [-0.004, 0.01, 0.02]])
    coulomb = np.array([[0.0, 0.0, 0.0], [0.7, 0.7, 0.7], [0.2, 0.9, 0.05]])
    for limits in (None, np.array([30.0, 30.0, 6.0])):  # the second saturates the command
        outcome = simulate_throws(arm, program, offsets, coulomb, 2, record=True,
                                  torque_limits=limits)
        theta, omega = integrate_numpy(arm, program, offsets, coulomb, 2, limits)
        np.testing.assert_allclose(outcome.joint_trajectory[-1, 0], theta, atol=1e-10)
        np.testing.assert_allclose(outcome.joint_trajectory[-1, 1], omega, atol=1e-8)
    commands = commanded_torque(arm, program, outcome.joint_trajectory[..., 1:2], limits)
    assert np.all(np.abs(commands) <= limits + 1e-12)
    assert np.abs(commands - program.torque).max() > 1.0  # the feedback works, and saturates


def test_the_servo_tracks_the_plan_and_holds_nothing_on_it(paper_plan):
    """On the nominal throw the feedback is nearly zero (the plant under torques linear
    between samples leaves the plan by O(dT^2)); from a start 0.02 rad off it pulls the
    arm back onto the plan, the open loop does not."""
    arm, _, plan = paper_plan
    program = TorqueProgram.of_plan(plan)
    start = np.zeros((1, 3))
    closed = simulate_throws(arm, program, start, 0.0, SUBSTEPS, record=True)
    nominal = commanded_torque(arm, program, closed.joint_trajectory)
    assert np.abs(nominal - program.torque).max() < 1e-2  # [Nm] of up to 90
    off = np.array([[0.02, -0.02, 0.02]])
    release = program.release_index
    errors = {}
    for name, throw_arm in (("closed", arm), ("open", replace(arm, servo=JointServo()))):
        history = simulate_throws(throw_arm, program, off, 0.0, SUBSTEPS,
                                  record=True).joint_trajectory
        errors[name] = np.abs(history[release, 0, :, 0] - program.reference[release, 0])
    assert np.all(errors["closed"][:2] < 0.05 * errors["open"][:2])
    assert errors["closed"][2] < 0.5 * errors["open"][2]  # joint 3's servo is a soft one


def test_the_reference_between_samples_is_fourth_order():
    """The servo's Hermite reference between samples against a quintic (eq. 11) known in
    closed form: the midpoint error falls 16-fold when the step halves."""
    errors = []
    for samples in (51, 101):
        s = np.linspace(0.0, 1.0, samples)
        position, velocity, _ = quintic_rest_to_state(0.0, 1.0, 2.0, 1.0, s)
        middle, middle_velocity, _ = quintic_rest_to_state(0.0, 1.0, 2.0, 1.0,
                                                           0.5 * (s[:-1] + s[1:]))
        between = reference_state(position[:-1], velocity[:-1], position[1:], velocity[1:],
                                  s[1] - s[0], 0.5)
        errors.append((np.abs(between[0] - middle).max(),
                       np.abs(between[1] - middle_velocity).max()))
    (p1, v1), (p2, _) = errors
    assert 14.0 < p1 / p2 < 18.0 and p2 < 1e-8
    assert v1 < 1e-10  # at the midpoint the velocity's error terms cancel


def test_closed_loop_initial_angle_and_coulomb_sensitivities_match_the_plant(closed_loop):
    arm, task, plan = closed_loop
    evaluation = evaluate_motion(arm, plan.evaluation.motion, task.landing_height)
    program = TorqueProgram.of_plan(plan)
    offsets = np.zeros((6, 3))
    for j in range(3):
        offsets[2 * j, j], offsets[2 * j + 1, j] = ANGLE_STEP, -ANGLE_STEP
    landing = simulate_throws(arm, program, offsets[:6], 0.0, SUBSTEPS,
                              landing_height=task.landing_height).landing_x
    angle = (landing[0::2] - landing[1::2]) / (2 * ANGLE_STEP)
    landing = simulate_throws(arm, program, np.zeros((2, 3)), np.array([FRICTION_STEP, 0.0]),
                              FRICTION_SUBSTEPS, landing_height=task.landing_height).landing_x
    friction = (landing[0] - landing[1]) / FRICTION_STEP
    largest = np.abs(angle).max()
    np.testing.assert_allclose(evaluation.initial_angle_sensitivity[0], angle, rtol=0.01,
                               atol=1e-3 * largest)
    # A robust plan's d x_l / d mu_c is the residual of its joints' (a tenth of their sum
    # or less at the combined optimum): within 1% of the joints' sum,
    # where the plant's sign law (first order in its step) and its program of torques
    # linear between samples leave their own differences.
    pattern = coulomb_pattern(plan.evaluation.motion.theta_dot)
    joints = pattern_sensitivities(arm, plan.evaluation.motion, {
        j: np.where(np.arange(3)[:, None, None] == j, pattern, 0.0) for j in range(3)},
        task.landing_height)
    gross = sum(abs(float(value[0])) for value in joints.values())
    assert evaluation.coulomb_sensitivity[0] == pytest.approx(friction, abs=0.01 * gross)


def test_closed_loop_sensitivity_of_every_model_source_matches_the_plant(closed_loop):
    """Every source of the budget, the release delay's included, against central
    differences of the closed-loop plant (`plant_sensitivity`)."""
    arm, task, plan = closed_loop
    program = TorqueProgram.of_plan(plan)
    budget = {entry.source: entry.sensitivity for entry in plan.budget.entries}
    for source, sensitivity in budget.items():
        if source in PAPER_SOURCES:  # the test above
            continue
        expected = plant_sensitivity(arm, program, source, SUBSTEPS, task.landing_height)
        kind = source.rstrip("0123456789").rstrip("_")
        largest = max(abs(v) for name, v in budget.items() if name.startswith(kind))
        assert sensitivity == pytest.approx(expected, rel=0.01, abs=1e-3 * largest), source


def test_the_feedback_makes_the_throw_robust(paper_plan):
    """The same plan, thrown open and closed loop under the same perturbations: the
    servo shrinks the spread the planner predicts, and the plant agrees."""
    arm, task, plan = paper_plan
    program = TorqueProgram.of_plan(plan)
    rng = np.random.default_rng(3)
    offsets = rng.normal(0.0, 0.005, (256, 3))
    coulomb = rng.uniform(0.0, 1.0, 256)
    stds = {}
    for name, throw_arm in (("closed", arm), ("open", replace(arm, servo=JointServo()))):
        landing = simulate_throws(throw_arm, program, offsets, coulomb, SUBSTEPS,
                                  landing_height=task.landing_height).landing_x
        stds[name] = float(np.std(landing))
        evaluation = evaluate_motion(throw_arm, plan.evaluation.motion, task.landing_height)
        predicted = 0.005 * evaluation.initial_angle_index[0]
        assert predicted < 2.0 * np.std(landing) + 1e-3, name
    assert stds["closed"] < 0.1 * stds["open"]


def test_loop_gains_and_the_hold(paper_plan):
    servo = JointServo((100.0, 50.0, 10.0), (10.0, 4.0, 1.0), 500.0)
    stiffness, damping, inertia = loop_gains(servo, (0.1, 0.0, -0.5))
    np.testing.assert_allclose(stiffness, [110.0, 50.0, 5.0])
    np.testing.assert_allclose(damping, [11.0 - 110.0 / 1000, 4.0 - 0.05, 0.5 - 0.005])
    np.testing.assert_allclose(inertia, [0.011, 0.004, 0.0005])
    assert not loop_gains(JointServo(), (0.0, 0.0, 0.0)).any()
    arm, task, _ = paper_plan
    too_damped = replace(arm, servo=JointServo((700.0, 500.0, 4.0), (47.0, 34.0, 5.0), 1000.0))
    with pytest.raises(PlanningError, match=r"controller\.kd .* too high for joint 3"):
        plan_throw(too_damped, task, PlannerConfig(flight="free",
                                                   torque_limits=(90.0, 90.0, 18.0)),
                   Uncertainty(0.005, 1.0), "initial_angle")


def test_the_hold_is_checked_where_the_inertia_is_least():
    """A damping whose hold D T reaches joint 2's effective inertia on part of a UR5 throw
    (between the least and the greatest 1 / (M^-1)_22 along it) is refused; just under the
    least, it is not."""
    config = load_config(CONFIG / "ur5.yaml")
    arm = config.arm
    plan = plan_throw(arm, config.task.aimed_at(0.5), replace(config.planner, prediction=None),
                      config.uncertainty)
    theta = plan.evaluation.motion.candidate(0)["theta"].T
    inverse = np.linalg.inv(np.moveaxis(arm.mass_matrix(theta), (0, 1), (-2, -1)))
    effective = 1.0 / inverse[:, 1, 1]
    assert effective.max() > 2 * effective.min()

    def held_at(hold: float) -> str:  # D T = hold on joint 2, the shipped gains elsewhere
        kd = list(arm.servo.kd)
        kd[1] = hold * arm.servo.rate / (1.0 + arm.torque_gain[1])
        return servo_hold_reason(replace(arm, servo=replace(arm.servo, kd=tuple(kd))), theta)
    assert "too high for joint 2" in held_at(0.5 * (effective.min() + effective.max()))
    assert held_at(0.99 * effective.min()) == ""


@pytest.mark.parametrize(("changes", "name"), [
    ({"kp": (1.0, -1.0, 0.0)}, "controller.kp"), ({"kd": (1.0, 2.0)}, "controller.kd"),
    ({"rate": 0.0}, "controller.rate"), ({"torque_reserve": 1.0}, "controller.torque_reserve")])
def test_bad_servos_are_refused_by_name(changes, name):
    with pytest.raises(ValueError, match=name):
        JointServo(**changes)


def test_a_closed_loop_needs_the_plans_positions(paper_plan):
    arm, _, plan = paper_plan
    bare = replace(TorqueProgram.of_plan(plan), reference=None)
    with pytest.raises(ValueError, match="needs the plan's joint positions and velocities"):
        simulate_throws(arm, bare, np.zeros((1, 3)))
    simulate_throws(replace(arm, servo=JointServo()), bare, np.zeros((1, 3)))  # open loop


def test_goal_fields_carry_the_reference_and_the_gains(paper_plan):
    """compact_torques and compact_program round-trip a program's reference; a goal's
    gains replace the arm's, a campaign's gain scale scales them."""
    arm, _, plan = paper_plan
    program = TorqueProgram.of_plan(plan)

    class Goal:
        positions = velocities = ()

    goal = Goal()
    for field, value in compact_torques(program).items():
        setattr(goal, field, value)
    back = compact_program(goal)
    np.testing.assert_array_equal(back.reference, program.reference)
    goal.velocities = goal.velocities[:-3]
    with pytest.raises(ValueError, match="as long as efforts"):
        compact_program(goal)
    assert servo_override(arm, [], []) is arm
    assert servo_override(arm, [0.0] * 3, [0.0] * 3).servo.open_loop
    assert servo_override(arm, [1.0, 2.0, 3.0], [0.1] * 3).servo.kp == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match="controller_kp and controller_kd"):
        servo_override(arm, [1.0], [])
    assert with_gain_scale(arm, 0.5).servo.kp == tuple(0.5 * v for v in PAPER_SERVO.kp)
    assert with_gain_scale(arm, None) is arm
    with pytest.raises(ValueError, match=r"controller\.type is open_loop"):
        with_gain_scale(replace(arm, servo=JointServo()), 1.0)


@pytest.mark.slow
def test_a_gain_sweep_from_the_command_line(tmp_path, capsys):
    """`throw-cell gains` on the paper's arm with a servo of its own: the open loop's
    spread, the servo's far smaller one (predicted and simulated alike), a scale whose
    damping the hold cannot take refused by name, and the figure."""
    import json

    from throw_cell.cli import main

    figure = tmp_path / "gains.png"
    assert main(["gains", "--kp", *map(str, PAPER_SERVO.kp), "--kd", *map(str, PAPER_SERVO.kd),
                 "--landing-x", "5.0", "--landing-height", "0.3", "--trials", "200",
                 "--scales", "0", "1", "30", "--plot", str(figure), "--json"]) == 0
    rows = {row["gain_scale"]: row for row in json.loads(capsys.readouterr().out)["rows"]}
    assert rows[1.0]["simulated_std"] < 0.05 * rows[0.0]["simulated_std"]
    for row in (rows[0.0], rows[1.0]):
        assert 0.5 < row["ratio"] < 2.0
        assert row["peak_command_fraction"] < 1.0
    assert "controller.kd [1410, 1020, 7.8] at controller.rate 1000 Hz is too high for joint" in (
        rows[30.0]["reason"])
    assert figure.stat().st_size > 10_000
    assert main(["gains", "--kp", "1", "2", "3"]) == 2  # --kd missing
    assert "--kp and --kd go together" in capsys.readouterr().err
