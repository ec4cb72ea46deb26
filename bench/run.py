"""Benchmarks of the core (not tests): the paper's sweep, a 2000-trial Monte-Carlo,
free-flight plans, plans from a plan table, real arms and the identification of an arm
from its recorded throws.

Each is timed side by side with a straightforward implementation (the sweep one
candidate at a time with the eq. 31-33 products formed literally; the Monte-Carlo as
a vectorized numpy RK4), and the ratio printed. Run with `make bench`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from throw_cell.params import default_params_file, load_config
from throw_planner.model.compiled import keep_freed_memory
from throw_planner.model.identification import RecordedThrow, identify
from throw_planner.motion.follow_through import follow_through
from throw_planner.motion.trajectory import throw_motion
from throw_planner.search.plan_table import TableRange, build_plan_table, plan_from_table
from throw_planner.search.planner import plan_throw, planning_task, sweep_releases
from throw_planner.sensitivity.linearization import (
    chain,
    discretize,
    evaluate_motion,
    friction_pattern,
    release_gradient,
)
from throw_planner.sensitivity.second_order import landing_expansion, landing_expansions
from throw_planner.sensitivity.uncertainty import UncertaintyBudget
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, integrate_numpy, simulate_throws
from throw_sim.plant_error import PlantError
from throw_sim.prediction import landing_prediction

CONFIG = default_params_file().parent
COLD_RUNS = 5  # (g)'s cold plans: best of this many, against the host's drift


def best_of(repeats: int, function) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def per_point_sweep(config, candidates: np.ndarray) -> np.ndarray:
    """One candidate at a time, with the products of eqs 31-33 formed literally."""
    indices = []
    for x in candidates:
        motion = throw_motion(config.arm, planning_task(config.task, config.planner),
                              np.array([x]), config.planner.sample_time)
        if not motion.feasible[0]:
            indices.append(np.nan)
            continue
        script_a, script_b, _ = chain(discretize(config.arm, motion))
        _, gradient = release_gradient(config.arm, motion)
        indices.append(np.linalg.norm(gradient[0] @ script_a[:, :3]))
        gradient[0] @ script_b @ friction_pattern(motion)[0].ravel()
    return np.array(indices)


def main() -> None:
    keep_freed_memory()  # as the nodes and the CLI do
    shipped = load_config()
    # the paper's mode (fixed flight, no torque limits): its sweep and plan are the figures
    config = dataclasses.replace(shipped, planner=dataclasses.replace(
        shipped.planner, flight="fixed", torque_limits=(0.0, 0.0, 0.0)))
    print("throw_cell benchmarks (best of several runs; 2-core machine)\n")

    sweep = sweep_releases(config.arm, config.task, config.planner)
    candidates = sweep.motion.release_x
    fast = best_of(10, lambda: sweep_releases(config.arm, config.task, config.planner))
    slow = best_of(2, lambda: per_point_sweep(config, candidates))
    check = per_point_sweep(config, candidates)
    agree = np.nanmax(np.abs(check - sweep.initial_angle_index) / check)
    print(f"(a) sweep, {len(candidates)} candidates at dT = {config.planner.sample_time * 1e3} ms")
    print(f"    batched adjoint   {fast * 1e3:8.1f} ms   (goal <= 5 ms)")
    print(f"    per-point literal {slow * 1e3:8.1f} ms   ratio {slow / fast:6.1f}x"
          f"   (max rel. difference of I_init {agree:.1e})")
    plan_time = best_of(5, lambda: plan_throw(config.arm, config.task, config.planner,
                                              config.uncertainty))
    print(f"    full plan (sweep + refine + budget) {plan_time * 1e3:.1f} ms   (goal <= 8 ms)")
    motion = sweep.motion
    compiled = best_of(10, lambda: evaluate_motion(config.arm, motion))
    reference = best_of(3, lambda: evaluate_motion(config.arm, motion, compiled=False))
    print(f"    sensitivities of the {len(candidates)} motions: compiled sweep "
          f"{compiled * 1e3:.1f} ms, numpy {reference * 1e3:.1f} ms, "
          f"ratio {reference / compiled:.1f}x")
    single = sweep.take(int(np.nanargmin(sweep.initial_angle_index)))
    compiled = best_of(10, lambda: landing_expansion(config.arm, single))
    reference = best_of(3, lambda: landing_expansions(config.arm, single, compiled=False))
    print(f"    second-order expansion of one throw: compiled {compiled * 1e3:.2f} ms, "
          f"numpy {reference * 1e3:.2f} ms, ratio {reference / compiled:.1f}x\n")

    plan = plan_throw(config.arm, config.task, config.planner, config.uncertainty)
    program = TorqueProgram.from_motion(plan.evaluation.motion)
    trials = 2000
    perturbations = draw_perturbations(trials, 0.005, 0.0, seed=0)
    batch = best_of(5, lambda: run_monte_carlo(config.arm, program, perturbations))
    reference = best_of(2, lambda: integrate_numpy(config.arm, program,
                                                   perturbations.initial_offset,
                                                   perturbations.coulomb_friction))
    print(f"(b) Monte-Carlo, {trials} trials, {len(program.torque)} samples, RK4")
    print(f"    compiled kernel   {batch * 1e3:8.1f} ms   (goal <= 15 ms)")
    print(f"    numpy batch RK4   {reference * 1e3:8.1f} ms   ratio {reference / batch:6.1f}x")

    limited = dataclasses.replace(config.planner, flight="free",
                                  torque_limits=(100.0, 100.0, 20.0))
    expansion_only = dataclasses.replace(limited, prediction=None)
    print("\n(c) free-flight plans under [100, 100, 20] Nm (grid, Gauss-Newton, SLSQP; then "
          f"Nelder-Mead on the plant's prediction, {limited.free.prediction_evaluations} "
          "predictions at most)")
    for target in (3.0, 5.0, 7.0):
        task = dataclasses.replace(config.task, landing_x=target)
        started = time.perf_counter()
        free = plan_throw(config.arm, task, expansion_only, config.uncertainty, "initial_angle")
        elapsed = time.perf_counter() - started
        started = time.perf_counter()
        refined = plan_throw(config.arm, task, limited, config.uncertainty, "initial_angle")
        with_prediction = time.perf_counter() - started
        print(f"    x_l = {target} m   {elapsed * 1e3:6.0f} ms   (goal <= 150 ms cold)   "
              f"refine gain {free.search['refine_gain']:.1f}x, "
              f"{free.search['coarse_candidates']} grid throws; with the prediction's refine "
              f"{with_prediction * 1e3:.0f} ms ({refined.search['prediction_evaluations']} "
              f"predictions, rms error {refined.search['prediction_start'] * 1e3:.2f} -> "
              f"{refined.search['prediction_refined'] * 1e3:.2f} mm)")
    for name, planner in (("search", expansion_only), ("with the prediction's refine", limited)):
        started = time.perf_counter()
        robust = plan_throw(config.arm, config.task, planner, config.uncertainty, "combined")
        print(f"    x_l = 5.0 m, combined over every source, {name}   "
              f"{(time.perf_counter() - started) * 1e3:6.0f} ms"
              f"   budget landing std {robust.budget.landing_std:.4f} m")

    chosen = plan.evaluation
    budget = best_of(5, lambda: UncertaintyBudget.of(config.arm, chosen, config.uncertainty,
                                                      plan.follow_through))
    braking = best_of(5, lambda: follow_through(config.arm, chosen.motion))
    print(f"\n(d) one plan's uncertainty budget ({len(plan.budget.entries)} sources) "
          f"{budget * 1e3:.1f} ms, its follow-through {braking * 1e3:.1f} ms")
    drawn = draw_perturbations(200, 0.005, 0.0, 0, config.uncertainty)
    carrying = dataclasses.replace(config.arm, payload_mass=0.02)  # draws stay positive
    trials = best_of(2, lambda: run_monte_carlo(carrying, TorqueProgram.of_plan(plan), drawn))
    print(f"(e) plant trials with every model source drawn: {200 / trials:.0f} trials/s "
          "(one at a time)")

    table_range = TableRange((4.5, 5.5), 0.25)
    started = time.perf_counter()
    table = build_plan_table(config.arm, config.task, limited, config.uncertainty, table_range)
    built = time.perf_counter() - started
    targets = len(table_range.targets)
    print(f"\n(f) plan table over x_l in {table_range.landing_x_range} every "
          f"{table_range.step} m: built in {built:.1f} s ({built / targets:.2f} s a target; "
          f"{len(table.landing_x) - targets} entries added where neighbours' plans do not "
          "carry over)")
    for target in (4.6, 5.1, 5.4):
        task = dataclasses.replace(config.task, landing_x=target)
        from_table = best_of(5, lambda task=task: plan_from_table(
            table, config.arm, task, limited, config.uncertainty))
        started = time.perf_counter()
        cold = plan_throw(config.arm, task, limited, config.uncertainty)
        cold_time = time.perf_counter() - started
        plan = plan_from_table(table, config.arm, task, limited, config.uncertainty)
        ratio = (limited.prediction.rms_error(config.arm, plan, plan.objective,
                                              limited.torque_limits)
                 / limited.prediction.rms_error(config.arm, cold, cold.objective,
                                                limited.torque_limits))
        print(f"    x_l = {target} m   table {from_table * 1e3:6.1f} ms (goal <= 2 ms)   cold "
              f"{cold_time:5.2f} s   ratio {cold_time / from_table:5.0f}x   predicted rms "
              f"error table / cold {ratio:.4f}"
              f"{' (refined)' if plan.search['table_refine'] else ''}")


    real_arms(config)
    identification(limited, config)
    predictions(limited, config)


def predictions(limited, config) -> None:
    """(i) the cell's prediction of a plan (45 plant throws at mu_c's and theta(0)'s nodes),
    against the plan's own time, for the paper's arm and the shipped real arms (their
    servos)."""
    print("\n(i) the cell's landing prediction (45 throws at mu_c's and theta(0)'s nodes)")
    cases = [("paper 5 m", config.arm, config.task, limited, config)]
    for robot in ("ur5", "panda"):
        arm_config = load_config(CONFIG / f"{robot}.yaml")
        cases.append((f"{robot} 0.7 m", arm_config.arm, arm_config.task.aimed_at(0.7),
                      arm_config.planner, arm_config))
    for name, arm, task, planner, case_config in cases:
        started = time.perf_counter()
        plan = plan_throw(arm, task, planner, case_config.uncertainty, "combined")
        planned = time.perf_counter() - started
        elapsed = best_of(5, lambda arm=arm, plan=plan, c=case_config: landing_prediction(
            arm, plan, c.uncertainty.initial_angle_std, c.uncertainty.friction_range,
            c.drive_limits))
        print(f"    {name:10} {elapsed * 1e3:6.1f} ms ({plan.evaluation.motion.sample_count[0]} "
              f"samples; the plan itself {planned * 1e3:.0f} ms)")


def identification(limited, config) -> None:
    """20 recorded throws of an arm off the model (0.02-0.03 kg, 0.2-0.3 Nm s/rad, 2-3%
    gains, 0.1 Nm offsets, 0.5 Nm Coulomb), identified."""
    targets = (3.0, 5.0, 7.0, 4.0)
    plant = PlantError({"link_mass_1": 0.03, "link_mass_2": -0.025, "link_mass_3": 0.02,
                        "viscous_friction_1": 0.3, "viscous_friction_2": -0.2,
                        "viscous_friction_3": 0.25, "torque_gain_1": 0.02,
                        "torque_gain_2": -0.03, "torque_gain_3": 0.025, "torque_offset_1": 0.1,
                        "torque_offset_2": -0.1, "torque_offset_3": 0.1}, (0.5, 0.5, 0.5))
    rng = np.random.default_rng(0)
    throws = []
    for target in targets:
        plan = plan_throw(config.arm, config.task.aimed_at(target), limited, config.uncertainty)
        program = TorqueProgram.of_plan(plan)
        arm, _ = plant.true_arm(config.arm)
        for _ in range(5):
            history = simulate_throws(arm, program, rng.normal(0, 0.005, (1, 3)),
                                      plant.coulomb(0.0), record=True).joint_trajectory[..., 0]
            throws.append(RecordedThrow(program.time_step, history[:, 0], history[:, 1],
                                        program.torque, program.release_time))
    elapsed = best_of(5, lambda: identify(config.arm, throws))
    result = identify(config.arm, throws)
    print(f"\n(h) identification of {len(throws)} recorded throws ({result.samples} samples, "
          f"{len(result.estimate)} parameters): {elapsed * 1e3:.0f} ms (goal <= 2 s); torque "
          f"residual {np.max(result.residual_rms):.2g} Nm against the nominal model's "
          f"{np.max(result.nominal_residual_rms):.2g}")


def fixed_flight(arm, task, planner, plan, candidates: int):
    """The fixed-flight task and planner of a free plan's parabola: `candidates` releases
    within 5 cm of its own release x."""
    release_x = float(plan.evaluation.motion.release.position[0, 0])
    fixed_task = dataclasses.replace(task, landing_velocity=tuple(plan.flight.landing_velocity),
                                     landing_time=plan.flight.landing_time)
    fixed = dataclasses.replace(planner, flight="fixed", prediction=None,
                                release_x_range=(release_x - 0.05, release_x + 0.05),
                                sweep_step=0.1 / (candidates - 1))
    return fixed_task, fixed


def interleaved_best(repeats: int, functions: dict) -> dict:
    """The best time of each function over `repeats` rounds that call each once in turn:
    ratios between them then see the same host (its speed drifts 20-30% in minutes)."""
    times = {name: [] for name in functions}
    for _ in range(repeats):
        for name, function in functions.items():
            times[name].append(best_of(1, function))
    return {name: min(values) for name, values in times.items()}


def real_arms(config) -> None:
    """(g) the shipped real arms' plans against the paper arm's, each timed in turn with
    the paper's: its paper-mode sweep and fixed plan (`initial_angle`), and its free plans
    at 5 m under [100, 100, 20] Nm with the real arms' objective (`combined`), cold and
    from a table."""
    paper = dataclasses.replace(config.planner, flight="fixed", torque_limits=(0.0, 0.0, 0.0))
    paper_sweep = sweep_releases(config.arm, config.task, paper).motion
    candidates = len(paper_sweep.release_x)
    free = dataclasses.replace(config.planner, flight="free", objective="combined",
                               torque_limits=(100.0, 100.0, 20.0), prediction=None)
    table = build_plan_table(config.arm, config.task, free, config.uncertainty,
                             TableRange((4.5, 5.5), 0.25))
    reference = {
        "sweep": lambda: sweep_releases(config.arm, config.task, paper),
        "fixed plan": lambda: plan_throw(config.arm, config.task, paper, config.uncertainty),
        "cold plan": lambda: plan_throw(config.arm, config.task, free, config.uncertainty),
        "table plan": lambda: plan_from_table(table, config.arm, config.task.aimed_at(5.1),
                                              free, config.uncertainty)}
    for function in reference.values():
        function()  # untimed, as every arm's first
    print(f"\n(g) real arms from their URDF (config/ur5.yaml, panda.yaml) against the paper's "
          f"arm, each timed in turn with it: its sweep of {candidates} releases and fixed plan "
          f"(initial_angle), its free plans at 5 m (combined, 100 Nm, the search without the "
          f"prediction's refine), cold (best of {COLD_RUNS}) and from a table over 4.5-5.5 m; "
          f"its sweep's motions have {int(paper_sweep.sample_count.sum())} samples in all")
    for robot in ("ur5", "panda"):
        arm_config = load_config(CONFIG / f"{robot}.yaml")
        arm, uncertainty = arm_config.arm, arm_config.uncertainty
        planner = dataclasses.replace(arm_config.planner, prediction=None)
        plans = {}
        for target, height in ((0.5, 0.0), (0.7, 0.0), (0.6, 0.3)):
            planned = (arm, arm_config.task.aimed_at(target, height), planner, uncertainty)
            plans[target, height] = planned, plan_throw(*planned)
        fixed = (arm, *fixed_flight(arm, plans[0.5, 0.0][0][1], planner,
                                    plans[0.5, 0.0][1], candidates), uncertainty)
        started = time.perf_counter()
        arm_table = build_plan_table(arm, arm_config.task, planner, uncertainty,
                                     TableRange((0.5, 0.7), 0.1))
        built = time.perf_counter() - started
        from_table = (arm_table, arm, arm_config.task.aimed_at(0.57), planner, uncertainty)
        for (target, height), (planned, plan) in plans.items():
            times = interleaved_best(COLD_RUNS, {"paper": reference["cold plan"],
                                                 "arm": lambda planned=planned:
                                                 plan_throw(*planned)})
            peak = np.max(np.abs(plan.evaluation.motion.theta_dot[:, 0]), axis=1)
            print(f"    {robot:5} x_l = {target} m, y_l = {height} m: cold "
                  f"{times['arm'] * 1e3:4.0f} ms ({times['arm'] / times['paper']:.1f}x the "
                  f"paper's {times['paper'] * 1e3:.0f} ms), budget landing std "
                  f"{plan.budget.landing_std * 1e3:.2f} mm, peak speed / limit "
                  f"{np.round(peak / np.array(arm.velocity_limits), 2).tolist()}")
        sweep = interleaved_best(10, {"paper": reference["sweep"],
                                      "arm": lambda fixed=fixed: sweep_releases(*fixed[:3])})
        fixed_plan = interleaved_best(5, {"paper": reference["fixed plan"],
                                          "arm": lambda fixed=fixed:
                                          plan_throw(*fixed, "initial_angle")})
        motion = sweep_releases(*fixed[:3]).motion
        print(f"    {robot:5} on the 0.5 m plan's parabola, {candidates} releases: sweep "
              f"{sweep['arm'] * 1e3:.1f} ms ({sweep['arm'] / sweep['paper']:.1f}x the paper's "
              f"{sweep['paper'] * 1e3:.1f} ms), fixed plan {fixed_plan['arm'] * 1e3:.1f} ms "
              f"({fixed_plan['arm'] / fixed_plan['paper']:.1f}x its "
              f"{fixed_plan['paper'] * 1e3:.1f} ms); the sweep's "
              f"{int(motion.sample_count.sum())} samples at {planner.sweep_step_time * 1e3:g} "
              f"ms ({int(np.sum(~motion.feasible))} releases infeasible), the plan's step "
              f"{planner.sample_time * 1e3:g} ms")
        table_plan = interleaved_best(5, {"paper": reference["table plan"],
                                          "arm": lambda from_table=from_table:
                                          plan_from_table(*from_table)})
        print(f"    {robot:5} plan table {arm_table.landing_x[0]:g}-{arm_table.landing_x[-1]:g} "
              f"m built in {built:.1f} s; x_l = 0.57 m from it {table_plan['arm'] * 1e3:.1f} ms "
              f"({table_plan['arm'] / table_plan['paper']:.1f}x the paper's "
              f"{table_plan['paper'] * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
