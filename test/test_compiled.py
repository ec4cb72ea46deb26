"""The compiled paths (`motion_kernel`, `sensitivity_kernel`) equal the numpy reference to 1e-10."""

import dataclasses
import subprocess
import sys
import threading

import numba
import numpy as np
import pytest
from described_arms import described

import throw_planner.model.compiled
from throw_planner.model.arm import UNLIMITED, ArmModel
from throw_planner.model.compiled import (
    PARALLEL_SAMPLES,
    balanced,
    launch_from_one_thread,
    run_kernel,
    sincos,
)
from throw_planner.motion import kernel as motion_kernel
from throw_planner.motion.ballistics import ThrowTask, free_release_state
from throw_planner.motion.trajectory import release_motion, start_joint_angles, throw_motion
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.coulomb_pattern import coulomb_pattern
from throw_planner.sensitivity.linearization import (
    evaluate_motion,
    pattern_sensitivities,
    release_gradient,
)
from throw_planner.sensitivity.model_sensitivity import (
    SOURCES,
    parameter_sensitivities,
    torque_patterns,
)
from throw_planner.sensitivity.second_order import first_order_responses, landing_expansions

DT = 1e-3
SECOND_ARM = ArmModel(link_lengths=(0.8, 1.1, 0.3), link_masses=(0.9, 0.35, 0.15),
                      viscous_friction=(0.4, 2.0, 0.1))


def relative_difference(compiled: np.ndarray, reference: np.ndarray) -> float:
    """max |compiled - reference| over the largest |reference|, NaN where both are."""
    assert np.array_equal(np.isnan(compiled), np.isnan(reference))
    scale = np.nanmax(np.abs(reference))
    assert scale > 0
    return float(np.nanmax(np.abs(compiled - reference)) / scale)


@pytest.fixture(params=["paper", "paper_236_slots", "second_arm", "ur5", "panda"])
def case(request, arm, task):
    """(arm, motion, task): the paper's whole sweep (235 slots), with one more slot (the
    sweeps alternate two buffers by the slot's parity), another arm throwing from its own
    start pose, and the shipped real arms' free releases around their reach (joint
    limits and the floor among the reasons)."""
    if request.param == "paper":
        return arm, throw_motion(arm, task, np.arange(0.104, 0.47, 0.002), DT), task
    if request.param == "paper_236_slots":
        motion = throw_motion(arm, task, np.linspace(0.104, 0.47, 184), DT)
        assert motion.slot_count % 2 == 0
        return arm, motion, task
    if request.param == "second_arm":
        second_task = ThrowTask(start_position=(0.3, 0.6), start_orientation=0.4)
        return (SECOND_ARM, throw_motion(SECOND_ARM, second_task, np.linspace(0.15, 0.45, 40),
                                         DT), second_task)
    config = described(request.param)[0]  # its dynamics and kinematics, not its limits
    robot = dataclasses.replace(config.arm, position_limits=(UNLIMITED,) * 3,
                                velocity_limits=(np.inf,) * 3)
    robot_task = dataclasses.replace(config.task.aimed_at(0.6), floor_height=None)
    grid = np.stack(np.meshgrid(np.linspace(-0.1, 0.45, 6), np.linspace(0.45, 0.95, 5),
                                [0.35, 0.5], [0.45, 0.7], indexing="ij"), -1).reshape(-1, 4)
    release = free_release_state(robot_task.landing_point, grid[:, :2].T, grid[:, 2],
                                 grid[:, 3], robot.gravity)
    return robot, release_motion(robot, robot_task, release, DT), robot_task


def releases_over_the_reach(arm, task):
    """Free-flight releases on a grid of positions over the whole reach, two flight times
    and two release times: 252 of them, wrapping angles and unreachable paths among them."""
    grid = np.stack(np.meshgrid(np.linspace(-1.8, 1.8, 9), np.linspace(0.1, 1.9, 7),
                                [0.3, 1.2], [0.1, 0.4], indexing="ij"), -1).reshape(-1, 4)
    return free_release_state(task.landing_point, grid[:, :2].T, grid[:, 2], grid[:, 3],
                              arm.gravity)


def test_compiled_joint_motions_equal_numpy(case):
    arm, motion, start = case
    release = motion.release
    reference = release_motion(arm, start, release, DT, (100.0, 100.0, 20.0), compiled=False)
    compiled = release_motion(arm, start, release, DT, (100.0, 100.0, 20.0))
    assert compiled.reason == reference.reason
    assert set(reference.reason) > {""}  # feasible and infeasible candidates alike
    np.testing.assert_allclose(compiled.elbow_clearance, reference.elbow_clearance, rtol=1e-12)
    for name in ("theta", "theta_dot", "theta_ddot", "torque"):  # held ones too
        assert relative_difference(getattr(compiled, name), getattr(reference, name)) < 1e-10
    assert relative_difference(compiled.peak_torque,
                               np.max(np.abs(reference.torque), axis=2).T) < 1e-10


@pytest.mark.parametrize("compiled", [True, False])
def test_a_release_below_the_ground_or_out_of_reach_is_held_at_the_start_pose(compiled):
    """Nothing is planned towards a release below the ground; a path out of reach is
    given up: both motions hold the start angles at rest, with the static torques."""
    arm, task = ArmModel(), ThrowTask()
    positions = np.array([[0.3, 0.3, 5.0], [0.5, -0.2, 0.5]])  # reached, below, out of reach
    release = free_release_state(task.landing_point, positions, np.full(3, 0.4),
                                 np.full(3, 0.3), arm.gravity)
    motion = release_motion(arm, task, release, DT, compiled=compiled)
    assert motion.reason == ("", "release below the ground", "motion out of reach")
    start = start_joint_angles(arm, task)
    static = arm.inverse_dynamics(start[:, None], np.zeros((3, 1)), np.zeros((3, 1)))[:, 0]
    for k in (1, 2):
        np.testing.assert_allclose(motion.theta[:, k], np.repeat(start[:, None],
                                                                 motion.slot_count, axis=1))
        assert np.all(motion.theta_dot[:, k] == 0) and np.all(motion.theta_ddot[:, k] == 0)
        np.testing.assert_allclose(motion.torque[:, k].T, np.tile(static, (motion.slot_count, 1)),
                                   rtol=1e-12, atol=1e-12)
    assert np.isnan(motion.elbow_clearance[1]) and motion.elbow_clearance[2] < 0
    assert np.ptp(motion.theta[:, 0], axis=1).min() > 0.01  # the planned one moves


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_the_compiled_limit_margins_equal_numpys(robot):
    """A real arm under its velocity limits, tight position limits, above its floor: the least
    margins the joint-motion kernel finds on the way equal `limits.least_margins` of the
    numpy motions, and so do the reasons that name a violated one."""
    config = described(robot)[0]
    task = config.task.aimed_at(0.6)
    start = config.arm.joint_positions(start_joint_angles(config.arm, task))
    # position limits 1 rad either side of the start pose, so that motions leave them
    arm = dataclasses.replace(config.arm, position_limits=tuple((q - 1.0, q + 1.0)
                                                                for q in start.tolist()))
    grid = np.stack(np.meshgrid(np.linspace(-0.2, 0.6, 7), np.linspace(0.1, 1.0, 6),
                                [0.35, 0.5], [0.3, 0.7], indexing="ij"), -1).reshape(-1, 4)
    release = free_release_state(task.landing_point, grid[:, :2].T, grid[:, 2], grid[:, 3],
                                 arm.gravity)
    reference = release_motion(arm, task, release, DT, compiled=False)
    compiled = release_motion(arm, task, release, DT)
    assert compiled.reason == reference.reason
    assert 0 < reference.feasible.sum() < len(release.time)
    assert any("limit" in why for why in reference.reason)
    assert "motion out of reach" in reference.reason  # held at the start pose in both
    assert (reference.limit_margins < 0).any(axis=0).all()  # each kind violated
    np.testing.assert_allclose(compiled.limit_margins, reference.limit_margins, rtol=1e-10,
                               atol=1e-12)


def test_compiled_free_flight_motions_equal_numpy(arm, task):
    """Release points all over the reach, wrapping joint angles and unreachable paths."""
    release = releases_over_the_reach(arm, task)
    reference = release_motion(arm, task, release, DT, compiled=False)
    compiled = release_motion(arm, task, release, DT)
    assert compiled.reason == reference.reason
    assert 20 < reference.feasible.sum() < len(release.time)
    for name in ("theta", "theta_dot", "theta_ddot", "torque"):
        assert relative_difference(getattr(compiled, name), getattr(reference, name)) < 1e-10


def test_the_compiled_adjoint_sweep_equals_numpy(case):
    arm, motion, _ = case
    assert 20 <= motion.feasible.sum() < len(motion.feasible)  # both kinds in the batch
    compiled = evaluate_motion(arm, motion)
    reference = evaluate_motion(arm, motion, compiled=False)
    for name in ("initial_angle_sensitivity", "coulomb_sensitivity", "landing_x"):
        assert relative_difference(getattr(compiled, name), getattr(reference, name)) < 1e-10


def assert_release_gradients_equal(arm, motion, landing_height: float) -> None:
    reference = release_gradient(arm, motion, landing_height)
    compiled = release_gradient(arm, motion, landing_height, compiled=True)
    for fast, slow in zip(compiled, reference, strict=True):
        assert relative_difference(fast, slow) < 1e-12


@pytest.mark.parametrize("landing_height", [0.0, 0.4])
def test_the_compiled_release_gradient_equals_numpy(case, landing_height):
    assert_release_gradients_equal(*case[:2], landing_height)


def test_the_compiled_release_gradient_is_nan_where_numpys_is(arm, task):
    """Releases all over the reach; half of them never come down through the height."""
    release = releases_over_the_reach(arm, task)
    motion = release_motion(arm, task, release, DT)
    position, jacobian, _ = arm.tip_state(motion.theta[:, :, -1], motion.theta_dot[:, :, -1])
    velocity = np.sum(jacobian * motion.theta_dot[:, :, -1], axis=1)
    apex = np.unique(np.round(position[1] + np.maximum(velocity[1], 0.0) ** 2
                              / (2 * arm.gravity), 6))
    middle = len(apex) // 2
    height = 0.5 * (apex[middle - 1] + apex[middle])  # between two apexes, at none
    assert_release_gradients_equal(arm, motion, height)
    assert 0 < np.isnan(release_gradient(arm, motion, height)[0]).sum() < len(release.time) - 1


def test_the_compiled_forward_sweep_equals_numpy(case):
    arm, motion, _ = case
    valid = motion.valid[:, None, None, :] & motion.feasible[:, None, None, None]
    for compiled, reference in zip(first_order_responses(arm, motion),
                                   first_order_responses(arm, motion, compiled=False),
                                   strict=True):
        assert compiled.shape == reference.shape
        assert relative_difference(np.where(valid, compiled, np.nan),
                                   np.where(valid, reference, np.nan)) < 1e-10


def test_compiled_and_numpy_second_order_expansions_agree(case):
    """The Hessians are central differences of the sensitivities (steps 1e-4 rad and 1e-3 Nm),
    so 1e-10 of the sensitivities become about 1e-7 of the Hessian's largest entry."""
    arm, motion, _ = case
    feasible = np.flatnonzero(motion.feasible)[::8]
    evaluation = evaluate_motion(arm, motion)
    picked = [evaluation.take(int(k)) for k in feasible]
    for single in picked:
        compiled, = landing_expansions(arm, single)
        reference, = landing_expansions(arm, single, compiled=False)
        assert relative_difference(compiled.gradient, reference.gradient) < 1e-10
        assert relative_difference(compiled.hessian, reference.hessian) < 1e-6


@pytest.mark.parametrize("directions", [(True, False), (False, True)])
def test_expansions_of_some_directions_give_their_objectives_moments(case, directions):
    """theta(0) alone (initial_angle) or mu_c alone (coulomb): the formed rows are the full
    Hessian's, the rest 0, compiled as numpy; the moments with the other's std or range
    0 equal the full expansion's to the last bit."""
    arm, motion, _ = case
    evaluation = evaluate_motion(arm, motion)
    picked = [evaluation.take(int(k)) for k in np.flatnonzero(motion.feasible)[::12]]
    formed = np.array([directions[0]] * 3 + [directions[1]])
    std, friction = (0.005, (0.0, 0.0)) if directions[0] else (0.0, (0.0, 1.0))
    for single in picked:
        (full,) = landing_expansions(arm, single)
        (some,) = landing_expansions(arm, single, directions=directions)
        (reference,) = landing_expansions(arm, single, compiled=False, directions=directions)
        np.testing.assert_array_equal(some.hessian[np.ix_(formed, formed)],
                                      full.hessian[np.ix_(formed, formed)])
        assert np.all(some.hessian[~formed] == 0) and np.all(some.hessian[:, ~formed] == 0)
        assert relative_difference(some.hessian, reference.hessian) < 1e-6
        assert some.moments(std, friction) == full.moments(std, friction)
        assert some.mean_square_error(std, friction) == full.mean_square_error(std, friction)


def test_a_custom_friction_pattern_is_used(arm, task):
    motion = throw_motion(arm, task, np.array([0.264, 0.33]), DT)
    pattern = np.cos(np.arange(motion.theta.size)).reshape(motion.theta.shape)
    compiled = evaluate_motion(arm, motion, friction=pattern)
    reference = evaluate_motion(arm, motion, friction=pattern, compiled=False)
    default = evaluate_motion(arm, motion)
    assert relative_difference(compiled.coulomb_sensitivity,
                               reference.coulomb_sensitivity) < 1e-10
    assert np.all(np.abs(compiled.coulomb_sensitivity - default.coulomb_sensitivity) > 1e-3)


def test_one_compiled_sweep_of_many_torque_patterns_equals_numpy(case):
    """The model sources' patterns go through one compiled sweep; each equals its own numpy
    sweep (the reference runs one per pattern)."""
    arm, motion, _ = case
    evaluation = evaluate_motion(arm, motion)
    patterns = torque_patterns(arm, evaluation)
    compiled = pattern_sensitivities(arm, motion, patterns)
    reference = pattern_sensitivities(arm, motion, patterns, compiled=False)
    assert list(compiled) == list(SOURCES)
    for source in SOURCES:
        if not np.nanmax(np.abs(reference[source])):  # a described arm's tool length moves
            np.testing.assert_array_equal(compiled[source], reference[source])  # no mass
            continue
        assert relative_difference(compiled[source], reference[source]) < 1e-10, source
    friction = pattern_sensitivities(arm, motion, {"coulomb": coulomb_pattern(motion.theta_dot)})
    np.testing.assert_array_equal(friction["coulomb"], evaluation.coulomb_sensitivity)


@pytest.mark.parametrize("arm", [ArmModel(), SECOND_ARM,
                                 ArmModel(payload_mass=0.3, mass_model="point_mass")])
def test_compiled_inverse_dynamics_equals_numpy(arm):
    """Joint states well beyond a throw's: angles of several turns, fast rates."""
    states = np.random.default_rng(3).uniform(-20.0, 20.0, (3, 3, 500))
    reference = arm.inverse_dynamics(*states)
    compiled = motion_kernel.inverse_dynamics(arm, *states)
    assert relative_difference(compiled, reference) < 1e-12


def test_the_torque_sensitivity_weighs_any_pattern_as_its_numpy_sweep(case):
    """sum_i d x_l / d tau_i . pattern_i equals the numpy adjoint of that pattern."""
    arm, motion, _ = case
    _, gradient = release_gradient(arm, motion, compiled=True)
    per_torque = sensitivity_kernel.torque_sensitivity(arm, motion, gradient)
    assert per_torque.shape == motion.theta.shape
    pattern = np.cos(np.arange(motion.theta.size)).reshape(motion.theta.shape)
    reference = pattern_sensitivities(arm, motion, {"p": pattern}, compiled=False)["p"]
    weighed = np.einsum("jki,jki->k", per_torque, pattern)
    weighed[~motion.feasible] = np.nan
    assert relative_difference(weighed, reference) < 1e-10
    # nothing before a candidate's first sample, nothing for an infeasible one
    padded = np.arange(motion.slot_count)[None] < motion.first_slot[:, None]
    assert np.all(per_torque[:, padded] == 0.0)
    assert np.all(per_torque[:, ~motion.feasible] == 0.0)


def test_model_sources_from_the_torque_moments_equal_their_pattern_sweeps(case):
    arm, motion, _ = case
    evaluation = evaluate_motion(arm, motion)
    compiled = parameter_sensitivities(arm, evaluation, landing_height=0.3)
    reference = parameter_sensitivities(arm, evaluation, landing_height=0.3, compiled=False)
    assert list(compiled) == list(reference) == list(SOURCES)
    for source in SOURCES:
        assert relative_difference(compiled[source], reference[source]) < 1e-10, source
    assert parameter_sensitivities(arm, evaluation, sources=()) == {}


@pytest.mark.parametrize("count", [1, 2, 7, 183, 184])
def test_balanced_iterations_visit_every_candidate_once_in_even_halves(count):
    order = np.array([balanced(i, count) for i in range(count)])
    assert sorted(order) == list(range(count))
    if count > 100:  # work growing along the batch, split in two as numba does
        work = np.arange(count) + 1.0
        assert abs(work[order[:count // 2]].sum() / work.sum() - 0.5) < 0.01


def test_sincos_is_within_an_ulp_of_libm():
    """The kernels' branch-free sine and cosine, at random angles of every quadrant, on both
    sides of every quadrant boundary and at zero, against libm."""
    rng = np.random.default_rng(4)
    boundaries = np.arange(-40, 41) * np.pi / 4
    angles = np.concatenate([rng.uniform(-50.0, 50.0, 4000), rng.normal(0.0, 1e-3, 200),
                             boundaries, np.nextafter(boundaries, np.inf),
                             np.nextafter(boundaries, -np.inf), [0.0, 1e-300, 3e4]])
    sine, cosine = np.array([sincos(float(angle)) for angle in angles]).T
    assert np.max(np.abs(sine - np.sin(angles))) <= 2.3e-16
    assert np.max(np.abs(cosine - np.cos(angles))) <= 2.3e-16
    small = np.abs(angles) < 1e-2  # relative accuracy where the sine is small
    np.testing.assert_allclose(sine[small], np.sin(angles[small]), rtol=3e-16, atol=0)


def test_parallel_kernels_start_from_one_launcher_thread_once_asked(monkeypatch):
    """A batch of fewer than PARALLEL_SAMPLES samples runs on the caller's thread with
    one numba thread, a larger one with all, on the caller's thread until
    `launch_from_one_thread`, then on the launcher thread, the same whatever thread asks
    (libgomp keeps one team); a kernel's exception reaches its caller."""
    def where(*args):
        return threading.current_thread().name, numba.get_num_threads(), args

    here, everyone = threading.current_thread().name, numba.config.NUMBA_NUM_THREADS
    assert run_kernel(PARALLEL_SAMPLES - 1, where, 1, 2) == (here, 1, (1, 2))
    monkeypatch.setattr(throw_planner.model.compiled, "_launcher", None)  # restored after the test
    assert run_kernel(PARALLEL_SAMPLES, where) == (here, everyone, ())
    launch_from_one_thread()
    assert run_kernel(PARALLEL_SAMPLES - 1, where) == (here, 1, ())
    launchers = set()

    def ask() -> None:
        name, threads, _ = run_kernel(PARALLEL_SAMPLES, where)
        launchers.add((name, threads))
    askers = [threading.Thread(target=ask) for _ in range(3)]
    for thread in askers:
        thread.start()
    ask()
    for thread in askers:
        thread.join()
    ((name, threads),) = launchers
    assert name.startswith("throw_kernels") and threads == everyone

    def failing():
        raise ZeroDivisionError("in the kernel")
    with pytest.raises(ZeroDivisionError, match="in the kernel"):
        run_kernel(PARALLEL_SAMPLES, failing)

    def nested():  # a large batch asked for on the launcher runs there, not queued
        return run_kernel(PARALLEL_SAMPLES, where)
    outcome = []
    caller = threading.Thread(daemon=True, target=lambda: outcome.append(run_kernel(
        PARALLEL_SAMPLES, nested)))
    caller.start()
    caller.join(10.0)
    assert outcome and outcome[0][0].startswith("throw_kernels"), "the launcher waited on itself"


@pytest.mark.slow
def test_kept_freed_memory_spares_the_page_faults_of_a_sweep():
    """With glibc's thresholds fixed, a sweep's arrays come back from the heap: another
    sweep of the same size takes (almost) no page faults. The control gives the memory
    back to the kernel after each sweep (malloc_trim), as glibc's defaults may: then each
    sweep faults its arrays in again. (Whether the defaults do depends on the heap's
    layout, which differs from process to process.)"""
    script = (
        "import ctypes, ctypes.util, resource, sys\n"
        "import numpy as np\n"
        "from throw_planner.model.arm import UNLIMITED, ArmModel\n"
        "from throw_planner.model.compiled import keep_freed_memory\n"
        "from throw_planner.motion.trajectory import throw_motion\n"
        "from throw_planner.sensitivity.linearization import evaluate_motion\n"
        "from throw_planner.motion.ballistics import ThrowTask\n"
        "trim = ctypes.CDLL(ctypes.util.find_library('c')).malloc_trim\n"
        "if sys.argv[1] == 'kept':\n"
        "    assert keep_freed_memory()\n"
        "arm, task = ArmModel(), ThrowTask()\n"
        "candidates = np.linspace(0.05, 0.45, 184)\n"
        "for _ in range(3):\n"
        "    evaluate_motion(arm, throw_motion(arm, task, candidates, 1e-3))\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
        "for _ in range(5):\n"
        "    evaluate_motion(arm, throw_motion(arm, task, candidates, 1e-3))\n"
        "    if sys.argv[1] == 'trimmed':\n"
        "        trim(0)\n"
        "print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 5)\n")
    faults = {mode: float(subprocess.run([sys.executable, "-c", script, mode], check=True,
                                         capture_output=True, text=True).stdout)
              for mode in ("trimmed", "kept")}
    assert faults["kept"] < 20 and faults["trimmed"] > 200, faults
