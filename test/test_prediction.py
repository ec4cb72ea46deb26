"""The cell's landing prediction (`throw_sim.prediction`) against 2000 trials of an
independent plant: the numpy RK4 reference (`plant.integrate_numpy`, not the compiled
kernel the prediction throws its friction with) to the release, and the ballistic
flight computed here."""

from dataclasses import replace

import numpy as np
import pytest
from described_arms import CONFIG

from throw_cell.params import load_config
from throw_planner.model.arm import ArmModel
from throw_planner.model.servo import JointServo
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.plan_table import TableRange, build_plan_table, plan_from_table
from throw_planner.search.planner import PlannerConfig, Uncertainty, plan_throw
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, integrate_numpy
from throw_sim.prediction import landing_prediction

TRIALS = 2000
SIGMA, FRICTION = 0.005, (0.0, 1.0)
SUBSTEPS = 4
PAPER_SERVO = JointServo((700.0, 500.0, 4.0), (47.0, 34.0, 0.26), 1000.0, 0.1)


def independent_landings(arm: ArmModel, plan, offsets: np.ndarray,
                         frictions: np.ndarray) -> np.ndarray:
    """Each trial's landing: numpy RK4 to the release sample, then the parabola down
    through the landing height, x = x_r + vx t with y_r + vy t - g t^2 / 2 = y_l."""
    program = TorqueProgram.of_plan(plan)
    release = program.release_index
    to_release = replace(program, torque=program.torque[:release + 1],
                         reference=program.reference[:release + 1], release_index=release)
    theta, theta_dot = integrate_numpy(arm, to_release, offsets, frictions, SUBSTEPS)
    x, y = arm.tip_position(theta)
    vx, vy = np.einsum("ij...,j...->i...", arm.tip_jacobian(theta), theta_dot)
    drop = y - plan.flight.landing_height
    t = (vy + np.sqrt(vy * vy + 2.0 * arm.gravity * drop)) / arm.gravity
    return x + vx * t


def _paper(servo: JointServo):
    arm = ArmModel(servo=servo)
    task = ThrowTask(landing_x=5.0, landing_height=0.3)
    limits = servo.planning_limits((100.0, 100.0, 20.0))
    return arm, plan_throw(arm, task, PlannerConfig(flight="free", torque_limits=tuple(limits)),
                           Uncertainty(SIGMA, 1.0), "combined"), None


def _paper_on_the_floor():
    """The shipped config's arm at 2 m on its floor, from a table over 1.5-2.5 m (the
    robustness map's plan): the Coulomb friction turns the angles' slopes (d x_l / d
    theta_2 0.12 at mu_c = 0, -0.07 at 0.5), which the expansion's cross term, from the
    nominal friction pattern, does not (its theta(0) terms: 0.88 of the simulated std)."""
    config = load_config(CONFIG / "throw_cell.yaml")
    task = config.task.aimed_at(2.0, landing_height=0.0)
    limits = (100.0, 100.0, 20.0)
    planner = replace(config.planner, flight="free", objective="combined", torque_limits=limits)
    uncertainty = Uncertainty(SIGMA, 1.0)
    table = build_plan_table(config.arm, task, planner, uncertainty,
                             TableRange((1.5, 2.5), 0.5, split=False))
    return config.arm, plan_from_table(table, config.arm, task, planner, uncertainty), (
        np.asarray(limits))


def _robot(robot: str, landing_x: float, scale: float):
    config = load_config(CONFIG / f"{robot}.yaml")
    arm = replace(config.arm, servo=config.arm.servo.scaled(scale))
    return arm, plan_throw(arm, config.task.aimed_at(landing_x), config.planner,
                           config.uncertainty), np.asarray(config.drive_limits)


CASES = {
    "paper open loop": lambda: _paper(JointServo()),
    "paper pd": lambda: _paper(PAPER_SERVO),
    "paper open loop 2 m floor": _paper_on_the_floor,
    "ur5 pd 0.5 m": lambda: _robot("ur5", 0.5, 1.0),
    "ur5 quarter gains 0.7 m": lambda: _robot("ur5", 0.7, 0.25),
    "ur5 open loop 0.7 m": lambda: _robot("ur5", 0.7, 0.0),
    "panda pd 0.6 m": lambda: _robot("panda", 0.6, 1.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_the_prediction_is_the_simulated_spread(case):
    """Within 10% of the simulated std (2000 trials: 1.6% of sampling error) and its mean
    within a tenth of a std of the simulated mean, open and closed loop, where the
    second-order expansion alone misses by up to 16x (a UR5 under a quarter of its
    gains)."""
    arm, plan, limits = CASES[case]()
    rng = np.random.default_rng(11)
    offsets = rng.normal(0.0, SIGMA, (TRIALS, 3))
    frictions = rng.uniform(*FRICTION, TRIALS)
    if limits is not None:  # the plant saturates nothing here: the prediction's own limits
        assert plan.evaluation.motion.peak_torque[0].max() < limits.max()
    landings = independent_landings(arm, plan, offsets, frictions)
    prediction = landing_prediction(arm, plan, SIGMA, FRICTION, limits)
    simulated = float(np.std(landings))
    assert 0.9 <= simulated / prediction.std <= 1.1, (simulated, prediction.std)
    nominal = independent_landings(arm, plan, np.zeros((1, 3)), np.zeros(1))[0]
    shift = float(np.mean(landings) - nominal)
    assert abs(shift - prediction.shift) <= 0.1 * simulated + 1e-5, (shift, prediction.shift)


def test_a_fixed_friction_is_a_shift_and_no_spread():
    arm, plan, _ = _paper(JointServo())
    fixed = landing_prediction(arm, plan, 0.0, 1.0)
    assert fixed.std == pytest.approx(0.0, abs=1e-12)
    landed = independent_landings(arm, plan, np.zeros((2, 3)), np.array([0.0, 1.0]))
    assert fixed.shift == pytest.approx(landed[1] - landed[0], rel=1e-3)
    assert fixed.rms_error == pytest.approx(abs(fixed.shift))


@pytest.mark.slow
def test_the_model_sources_curvature_is_in_the_prediction():
    """The paper's arm under PD at 5 m planned against every model source (the shipped
    stds; its ball massless): the combined optimum cancels the wrist's viscous-friction
    slope, and the landing's curvature in it is most of that source's spread. 2000
    trials, each with its own arm, within 10% of the prediction, whose model part comes
    from the plant at each source's Gauss-Hermite nodes; the linear budget's misses."""
    config = load_config(CONFIG / "throw_cell.yaml")
    uncertainty = replace(config.uncertainty, payload_mass_std=0.0)
    arm = ArmModel(servo=PAPER_SERVO)
    limits = tuple(PAPER_SERVO.planning_limits((100.0, 100.0, 20.0)))
    plan = plan_throw(arm, ThrowTask(landing_x=5.0), PlannerConfig(
        flight="free", torque_limits=limits), uncertainty, "combined")
    drives = np.array([100.0, 100.0, 20.0])
    perturbations = draw_perturbations(TRIALS, SIGMA, FRICTION, 5, uncertainty)
    simulated = run_monte_carlo(arm, TorqueProgram.of_plan(plan), perturbations, SUBSTEPS,
                                torque_limits=drives).landing_std
    prediction = landing_prediction(arm, plan, SIGMA, FRICTION, drives, uncertainty)
    assert 0.9 <= simulated / prediction.std <= 1.1, (simulated, prediction.std)
    slope = landing_prediction(arm, plan, SIGMA, FRICTION, drives).std ** 2 + (
        plan.budget.variance_of(MODEL_SOURCES))
    assert simulated / np.sqrt(slope) > 1.1, (simulated, np.sqrt(slope))
