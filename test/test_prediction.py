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
from throw_planner.search.plan_table import (
    TableRange,
    build_plan_table,
    plan_from_table,
    table_key,
)
from throw_planner.search.planner import PlannerConfig, Uncertainty, plan_throw
from throw_planner.search.prediction_refine import refine_on_samples
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, integrate_numpy
from throw_sim.prediction import PlantPrediction, landing_prediction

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


def test_nelder_mead_on_samples_finds_a_minimum_and_keeps_out_of_the_infeasible():
    """A quadratic bowl whose minimum lies 1 cm from the start, with the half-space
    z_0 > start_0 + 5 mm infeasible (inf): the constrained minimum on its edge."""
    start = np.array([0.5, 1.5, 0.5, 0.4])
    minimum = start + np.array([0.01, -0.015, 0.005, 0.01])
    calls = []

    def bowl(z):
        calls.append(z)
        return np.inf if z[0] > start[0] + 0.005 else float(np.sum((z - minimum) ** 2))

    z, value, count = refine_on_samples(start, bowl, 400)
    assert count == len(calls) <= 400
    assert z[0] <= start[0] + 0.005
    np.testing.assert_allclose(z[1:], minimum[1:], atol=2e-3)
    assert z[0] == pytest.approx(start[0] + 0.005, abs=2e-3)
    assert value == bowl(z) < bowl(start)
    _, _, capped = refine_on_samples(start, bowl, 20)
    assert capped <= 21  # scipy's budget: one over at most, within its last step


@pytest.mark.slow
def test_the_plan_refined_on_the_prediction_lands_tighter():
    """The shipped config's arm at 2.2 m on its floor, 100 Nm (the issue's worst ratio):
    the last refine on the plant's prediction against the expansion's optimum, both
    thrown 2000 times by the independent plant: its RMS error far lower, as predicted."""
    config = load_config(CONFIG / "throw_cell.yaml")
    task = config.task.aimed_at(2.2, landing_height=0.0)
    limits = (100.0, 100.0, 20.0)
    planner = replace(config.planner, flight="free", objective="combined", torque_limits=limits)
    assert planner.prediction is not None and planner.free.prediction_evaluations > 0
    uncertainty = Uncertainty(SIGMA, 1.0)
    expansions = plan_throw(config.arm, task, replace(planner, prediction=None), uncertainty)
    refined = plan_throw(config.arm, task, planner, uncertainty)
    rng = np.random.default_rng(12)
    offsets, frictions = rng.normal(0.0, SIGMA, (TRIALS, 3)), rng.uniform(*FRICTION, TRIALS)

    def rms_error(plan) -> float:
        landings = independent_landings(config.arm, plan, offsets, frictions)
        return float(np.sqrt(np.mean((landings - task.landing_x) ** 2)))

    search = refined.search
    assert search["prediction_refined"] < search["prediction_start"]
    assert 0 < search["prediction_evaluations"] <= planner.free.prediction_evaluations + 1
    prediction = landing_prediction(config.arm, refined, SIGMA, FRICTION, np.asarray(limits))
    assert search["prediction_refined"] == pytest.approx(prediction.rms_error, rel=1e-9)
    simulated = rms_error(refined)
    assert 0.9 <= simulated / prediction.rms_error <= 1.1, (simulated, prediction.rms_error)
    assert simulated < 0.7 * rms_error(expansions), (simulated, rms_error(expansions))


def test_the_prediction_is_part_of_a_plan_tables_key():
    config = load_config(CONFIG / "throw_cell.yaml")
    table_range = TableRange((3.0, 4.0), 0.5)

    def key(planner):
        return table_key(config.arm, config.task, planner, config.uncertainty, table_range)

    planner = config.planner
    assert isinstance(planner.prediction, PlantPrediction)
    keys = {key(planner), key(replace(planner, prediction=None)),
            key(replace(planner, prediction=PlantPrediction("another plant"))),
            key(replace(planner, free=replace(planner.free, prediction_evaluations=50)))}
    assert len(keys) == 4
    with pytest.raises(ValueError, match="prediction_evaluations"):
        replace(planner.free, prediction_evaluations=-1)
