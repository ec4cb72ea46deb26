"""Identification of the arm from recorded throws, against arms whose truth is known.

The true arms are drawn at three times the budget's default stds (seeds of their own);
their throws are the nonlinear plant's (`throw_sim`), which integrates what the
identification only differentiates.
"""

from dataclasses import replace

import numpy as np
import pytest

from throw_planner.model.arm import ArmModel
from throw_planner.model.identification import (
    PARAMETERS,
    RecordedThrow,
    identifiable_truth,
    identify,
)
from throw_planner.model.perturbation import SOURCES
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.planner import PlannerConfig, Uncertainty, plan_throw
from throw_sim.montecarlo import Perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, simulate_throws
from throw_sim.plant_error import PlantError

TARGETS = (3.0, 5.0, 7.0)  # [m]: the excitation, the planner's own throws
THROWS_PER_TARGET = 7
TRUE_ARM_SEEDS = (101, 102, 103, 104, 105)
DEFAULT_STDS = Uncertainty(link_mass_std=(0.01, 0.01, 0.008), link_length_std=(0.001,) * 3,
                           viscous_friction_std=(0.1,) * 3, torque_gain_std=(0.01,) * 3,
                           torque_offset_std=(0.05,) * 3, payload_mass_std=0.005,
                           release_delay_std=0.001)  # config/throw_cell.yaml's uncertainty.*


@pytest.fixture(scope="module")
def programs(arm):
    free = PlannerConfig(flight="free", torque_limits=(100.0, 100.0, 20.0))
    return [TorqueProgram.of_plan(plan_throw(arm, ThrowTask(landing_x=x), free,
                                             Uncertainty(0.005, 0.0), "initial_angle"))
            for x in TARGETS]


def true_arm(seed: int) -> PlantError:
    """An arm off the model by three times the default stds, with Coulomb friction."""
    rng = np.random.default_rng(seed)
    stds = DEFAULT_STDS.source_stds()
    model = {source: 3 * rng.normal(0.0, stds[source]) for source in SOURCES
             if not source.startswith("link_length") and source != "payload_mass"}
    model["payload_mass"] = abs(3 * rng.normal(0.0, stds["payload_mass"]))
    return PlantError(model, tuple(rng.uniform(0.2, 1.0, 3)))


def recorded(arm: ArmModel, programs, plant: PlantError, seed: int) -> list[RecordedThrow]:
    """The throws of the programs on the true arm, from slightly different starts, as a
    bag records them: the commanded torques and the states at every sample."""
    rng = np.random.default_rng(seed)
    throws = []
    for program in programs:
        arm_true, delay = plant.true_arm(arm)
        for _ in range(THROWS_PER_TARGET):
            outcome = simulate_throws(arm_true, program, rng.normal(0, 0.005, (1, 3)),
                                      plant.coulomb(0.0), record=True, release_delay=delay)
            history = outcome.joint_trajectory[:, :, :, 0]
            throws.append(RecordedThrow(program.time_step, history[:, 0], history[:, 1],
                                        program.torque, program.release_time + delay))
    return throws


def truth_of(arm: ArmModel, plant: PlantError) -> np.ndarray:
    values = {**plant.errors, **{f"coulomb_friction_{j + 1}": mu
                                for j, mu in enumerate(plant.coulomb_friction)}}
    truth = identifiable_truth(arm, values)
    return np.array([truth[name] for name in PARAMETERS])


def test_five_true_arms_lie_within_their_intervals(arm, programs):
    """At least 90% of the 95% intervals hold the truth, over five arms; the estimates
    are a hundred times closer to it than the prior's std."""
    inside, total = 0, 0
    for seed in TRUE_ARM_SEEDS:
        plant = true_arm(seed)
        identification = identify(arm, recorded(arm, programs, plant, seed))
        truth = truth_of(arm, plant)
        low, high = np.array(list(identification.intervals().values())).T
        inside += int(np.sum((low <= truth) & (truth <= high)))
        total += len(truth)
        values = np.array(list(identification.values().values()))
        masses = [PARAMETERS.index(f"link_mass_{j + 1}") for j in range(3)]
        stds = DEFAULT_STDS.link_mass_std
        assert np.all(np.abs(values[masses] - truth[masses]) < 0.01 * 3 * np.array(stds))
        assert identification.throws == len(TARGETS) * THROWS_PER_TARGET
        assert np.all(identification.residual_rms < 0.01 * identification.nominal_residual_rms)
    assert inside >= 0.9 * total, f"{inside} of {total} intervals hold the truth"


def test_the_nominal_arm_is_identified_as_nominal(arm, programs):
    """No error in the plant: every parameter's interval holds its nominal value."""
    identification = identify(arm, recorded(arm, programs, PlantError(), 7))
    truth = truth_of(arm, PlantError())
    low, high = np.array(list(identification.intervals().values())).T
    assert np.all((low <= truth) & (truth <= high))
    identified = identification.arm()  # the nominal arm but for what was identified
    assert replace(identified, **{name: getattr(arm, name) for name in (
        "link_masses", "payload_mass", "viscous_friction", "torque_gain", "torque_offset",
        "coulomb_friction")}) == arm


def test_an_arm_that_never_moved_determines_nothing(arm):
    still = RecordedThrow(1e-3, np.tile([0.1, 1.2, 0.3], (50, 1)), np.zeros((50, 3)),
                          np.ones((50, 3)))
    with pytest.raises(ValueError, match="none of the 2 recorded throws has a usable sample"):
        identify(arm, [still, still])
    with pytest.raises(ValueError, match="no recorded throws"):
        identify(arm, [])


def test_a_throw_released_at_its_start_determines_no_payload(arm, programs):
    """Without a sample carrying the payload, its mass is not in the data: the error
    names it instead of inventing a value."""
    throws = [replace(t, release_time=0.0) for t in recorded(arm, programs[:1], PlantError(), 3)]
    with pytest.raises(ValueError, match="do not determine payload_mass"):
        identify(arm, throws)


def test_the_simulated_arm_is_the_model_with_plant_errors_and_a_goals_on_top(arm, programs):
    """run_monte_carlo on a PlantError throws what an independent composition says: the
    true arm's masses and actuators, then a goal's (gain on the true actuators' torques),
    each joint's Coulomb friction plus the goal's mu_c, the mean delay plus a jitter that
    depends on the trial id only."""
    program = programs[1]
    plant = PlantError({"link_mass_2": 0.03, "torque_gain_1": 0.02, "torque_offset_3": -0.1,
                        "release_delay": 0.0005}, (0.3, 0.1, 0.05), 0.0003, seed=4)
    goal = {"torque_gain_1": 0.01, "link_mass_1": -0.02}
    offsets = np.array([[0.001, 0.0, -0.002], [0.0, 0.003, 0.0]])
    mu = np.array([0.2, 0.6])
    result = run_monte_carlo(arm, program, Perturbations(
        offsets, mu, model={s: np.full(2, goal.get(s, 0.0)) for s in (*SOURCES, "release_delay")}),
        plant=plant, trial_ids=np.array([5, 9]))
    jitter = np.random.default_rng([4, 2]).normal(0.0, 0.0003, 10)[[5, 9]]
    for k in range(2):
        trial_arm = replace(arm, link_masses=(arm.link_masses[0] - 0.02,
                                              arm.link_masses[1] + 0.03, arm.link_masses[2]))
        torque = program.torque.copy()
        torque[:, 0] *= 1.02
        torque[:, 2] -= 0.1
        torque[:, 0] *= 1.01
        expected = simulate_throws(trial_arm, replace(program, torque=torque), offsets[k:k + 1],
                                   (mu[k] + np.array([0.3, 0.1, 0.05]))[None],
                                   release_delay=0.0005 + jitter[k])
        assert result.landings[k] == pytest.approx(expected.landing_x[0], abs=1e-12)
    nominal = run_monte_carlo(arm, program, Perturbations(offsets, mu))
    assert np.all(np.abs(nominal.landings - result.landings) > 1e-3)


def test_a_plant_error_that_makes_no_arm_is_refused(arm):
    with pytest.raises(ValueError, match=r"plant\.\* makes an impossible arm.*link_masses"):
        PlantError({"link_mass_1": -1.0}).check(arm)
    with pytest.raises(ValueError, match=r"plant\.coulomb_friction must be 3 non-negative"):
        PlantError(coulomb_friction=(0.1, -0.2, 0.0))


def test_a_joint_that_moved_one_way_folds_its_friction_into_its_offset(arm, programs):
    """One target alone: joints 2 and 3 never reverse in the samples used, so their
    Coulomb torque is a constant the offset takes: o_j - mu_j s_j, with s_j the sign
    they moved with (mostly: the samples slower than min_speed are not used), is what
    the fit finds."""
    plant = true_arm(101)
    throws = recorded(arm, programs[1:2], plant, 101)
    identification = identify(arm, throws)
    assert identification.one_way == ("coulomb_friction_2", "coulomb_friction_3")
    truth = dict(zip(PARAMETERS, truth_of(arm, plant), strict=True))
    values, intervals = identification.values(), identification.intervals()
    for j in (2, 3):
        speeds = np.concatenate([t.theta_dot[:, j - 1] for t in throws])
        sign = np.sign(np.sum(speeds))  # the way it moved (wrong, the offset is 2 mu off)
        folded = truth[f"torque_offset_{j}"] - sign * truth[f"coulomb_friction_{j}"]
        low, high = intervals[f"torque_offset_{j}"]
        assert low <= folded <= high
        assert np.isnan(values[f"coulomb_friction_{j}"])


def test_a_plan_for_known_actuators_moves_the_arm_as_the_ideal_arms_plan(arm, task):
    """arm.torque_gain, torque_offset and coulomb_friction (what identification finds):
    the plan commands (tau + mu sign(theta_dot) - o) / (1 + k) for the same motion and
    follow-through, and on that arm it lands where the ideal arm's plan lands."""
    actuated = replace(arm, torque_gain=(0.03, -0.02, 0.05), torque_offset=(0.1, -0.2, 0.05),
                       coulomb_friction=(0.4, 0.3, 0.1))
    ideal, known = (plan_throw(a, task, PlannerConfig(), Uncertainty(), release_x=0.264)
                    for a in (arm, actuated))
    for planned, commanded in ((ideal.evaluation.motion, known.evaluation.motion),
                               (ideal.follow_through, known.follow_through)):
        np.testing.assert_array_equal(planned.theta, commanded.theta)
        np.testing.assert_allclose(
            commanded.torque, actuated.commanded_torque(planned.torque, planned.theta_dot),
            rtol=0, atol=1e-12)
        np.testing.assert_allclose(actuated.applied_torque(commanded.torque,
                                                           commanded.theta_dot),
                                   planned.torque, rtol=0, atol=1e-12)
    def landing(a: ArmModel, p) -> float:
        return simulate_throws(a, TorqueProgram.of_plan(p), np.zeros((1, 3)),
                               substeps=4).landing_x[0]

    gains = replace(actuated, coulomb_friction=(0.0, 0.0, 0.0))
    exact = plan_throw(gains, task, PlannerConfig(), Uncertainty(), release_x=0.264)
    assert landing(gains, exact) == pytest.approx(landing(arm, ideal), abs=1e-9)
    # Coulomb's sign switches between samples, where the command is interpolated: a few
    # mm, against 119 mm with the friction not compensated
    assert landing(actuated, known) == pytest.approx(landing(arm, ideal), abs=5e-3)
    assert known.evaluation.initial_angle_index[0] == pytest.approx(
        ideal.evaluation.initial_angle_index[0], rel=1e-9)


@pytest.mark.slow
def test_the_arm_identified_from_its_throws_lands_the_replanned_throw(arm):
    """Five true arms: the shipped planner's 5 m throw, planned on the model, lands 0.2-1
    m short; identified from 20 of the planner's own throws (3-7 m), the re-planned throw
    lands within 5 mm on average (200 trials, sigma = 0.005 rad) with no more spread."""
    from throw_cell.params import load_config

    config = load_config()
    rng = np.random.default_rng(0)

    def campaign(plan_arm: ArmModel, plant: PlantError):
        plan = plan_throw(plan_arm, config.task.aimed_at(5.0), config.planner,
                          config.uncertainty)
        perturbations = Perturbations(rng.normal(0.0, 0.005, (200, 3)), np.zeros(200))
        return run_monte_carlo(arm, TorqueProgram.of_plan(plan), perturbations, plant=plant)

    for seed in TRUE_ARM_SEEDS:
        plant = true_arm(seed)
        programs = [TorqueProgram.of_plan(plan_throw(arm, config.task.aimed_at(x),
                                                     config.planner, config.uncertainty))
                    for x in (3.0, 4.0, 5.0, 6.0, 7.0)]
        throws = [throw for program in programs
                  for throw in recorded(arm, [program], plant, seed)[:4]]
        before = campaign(arm, plant)
        after = campaign(identify(arm, throws).arm(), plant)
        assert abs(before.landing_mean - 5.0) > 0.1
        assert abs(after.landing_mean - 5.0) <= 0.005
        assert after.landing_std <= before.landing_std


def test_the_excitation_reverses_every_joint_from_rest_to_rest_within_the_limits(arm, task):
    """Throws alone leave Coulomb frictions out (joints that move one way); the
    excitation swings every joint both ways, starts and ends at rest at the start pose,
    keeps the torque limits and the floor, and with it every friction is in the data."""
    from throw_planner.motion.excitation import excitation_motion
    from throw_planner.motion.limits import limit_margins

    limits = np.array([100.0, 100.0, 20.0])
    floor = replace(task, floor_height=0.0)
    motion = excitation_motion(arm, floor, 1.0, 1e-3, 0.4, limits)
    np.testing.assert_allclose(motion.theta[:, [0, -1]].T, [motion.theta[:, 0]] * 2, atol=1e-12)
    np.testing.assert_allclose(motion.theta_dot[:, [0, -1]], 0.0, atol=1e-12)
    assert np.all(np.max(motion.theta_dot, axis=1) > 0.2)
    assert np.all(np.min(motion.theta_dot, axis=1) < -0.2)
    assert np.all(np.max(np.abs(motion.torque), axis=1) <= limits)
    time = motion.time_step * np.arange(motion.theta.shape[1])[None]
    assert not limit_margins(arm, floor, motion.theta[:, None], motion.theta_dot[:, None],
                             time).reasons[0]
    np.testing.assert_allclose(  # theta_dot is theta's derivative
        np.gradient(motion.theta, motion.time_step, axis=1)[:, 1:-1],
        motion.theta_dot[:, 1:-1], atol=1e-3)
    plant = true_arm(101)
    program = TorqueProgram.of_samples(motion.time_step, motion.theta, motion.theta_dot,
                                       motion.torque)
    arm_true, _ = plant.true_arm(arm)
    history = simulate_throws(arm_true, program, np.zeros((1, 3)), plant.coulomb(0.0),
                              record=True).joint_trajectory[..., 0]
    excitation = RecordedThrow(program.time_step, history[:, 0], history[:, 1],
                               program.torque, program.release_time)
    one_target = recorded(arm, [TorqueProgram.of_plan(plan_throw(
        arm, ThrowTask(landing_x=5.0), PlannerConfig(flight="free", torque_limits=limits),
        Uncertainty(0.005, 0.0), "initial_angle"))], plant, 3)
    assert identify(arm, one_target).one_way
    assert identify(arm, [*one_target, excitation]).one_way == ()
    with pytest.raises(ValueError, match=r"no excitation of 0\.01 rad or more"):
        excitation_motion(arm, floor, 1.0, 1e-3, 0.4, np.array([0.5, 0.5, 0.1]))


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_a_real_arm_identified_from_excitations_lands_the_replanned_throw(robot):
    """The UR5 and the Panda from their URDFs, off by three times their configs' stds:
    four recorded excitations identify every parameter within its interval, and the
    re-planned 0.65 m throw lands within 5 mm on average where the model's did not (open
    loop, where a model's errors show: the configs' servos hide most of them)."""
    from throw_cell.params import default_params_file, load_config
    from throw_planner.model.servo import JointServo
    from throw_planner.motion.excitation import excitation_motion
    from throw_sim.plant_error import draw_plant_error

    config = load_config(default_params_file().parent / f"{robot}.yaml")
    model_arm = replace(config.arm, servo=JointServo())
    plant = draw_plant_error(model_arm, config.uncertainty.source_stds(), seed=104,
                             coulomb_range=(0.1, 0.5))
    motion = excitation_motion(model_arm, config.task, 4.0, config.planner.sample_time, 0.4,
                               np.asarray(config.planner.torque_limits))
    program = TorqueProgram.of_samples(motion.time_step, motion.theta, motion.theta_dot,
                                       motion.torque)
    arm_true, _ = plant.true_arm(model_arm)
    rng = np.random.default_rng(5)
    throws = []
    for _ in range(4):
        history = simulate_throws(arm_true, program, rng.normal(0, 0.005, (1, 3)),
                                  plant.coulomb(0.0), record=True).joint_trajectory[..., 0]
        throws.append(RecordedThrow(program.time_step, history[:, 0], history[:, 1],
                                    program.torque, program.release_time))
    identification = identify(model_arm, throws)
    assert identification.one_way == ()
    truth = truth_of(model_arm, plant)
    low, high = np.array(list(identification.intervals().values())).T
    assert np.sum((low <= truth) & (truth <= high)) >= 0.9 * len(truth)

    def bias(plan_arm: ArmModel) -> float:
        plan = plan_throw(plan_arm, config.task.aimed_at(0.65), config.planner,
                          config.uncertainty)
        perturbations = Perturbations(rng.normal(0.0, 0.005, (100, 3)), np.zeros(100))
        return run_monte_carlo(model_arm, TorqueProgram.of_plan(plan), perturbations,
                               plant=plant).landing_mean - 0.65

    assert abs(bias(model_arm)) > 0.03
    assert abs(bias(identification.arm())) <= 0.005
