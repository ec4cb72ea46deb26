"""`throw-cell`: the command line.

plan, sweep, montecarlo and gains use the core without ROS; up starts the ROS 2 suite and
call talks to a running one (both import ROS only when used); recover mends a bag
whose recorder was killed; table builds or inspects the planner node's plan table;
identify fits the arm to the throws of recorded bags.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from throw_cell.bringup import suite_commands, supervise
from throw_cell.gain_sweep import format_gain_sweep, gain_sweep, plot_gain_sweep
from throw_cell.params import CellConfig, default_params_file, load_config
from throw_cell.ros_domain import claim_domain
from throw_planner.model.compiled import keep_freed_memory
from throw_planner.model.servo import JointServo
from throw_planner.search.planner import FLIGHTS, OBJECTIVES, ThrowPlan, plan_throw, sweep_releases
from throw_sim.montecarlo import (
    campaign_summary,
    draw_perturbations,
    run_monte_carlo,
    write_trials_csv,
)
from throw_sim.plant import TorqueProgram, simulate_throws
from throw_sim.prediction import landing_prediction

PROG = "throw-cell"


MODEL_SOURCES_HELP = ("also perturb every other source with a std (uncertainty.*: masses, "
                      "lengths, viscous friction, torque gain and offset, payload, release "
                      "delay)")

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Robust throw planning for a planar 3-DOF arm "
        "(sensitivity of the landing point to initial joint angles and Coulomb friction).")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help_text: str) -> argparse.ArgumentParser:
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.add_argument("--params-file", type=Path, action="append", default=None,
                         help=f"ROS 2 parameter file (default: {default_params_file()}); "
                         "several: in order, a later file's values win (e.g. the cell's "
                         "file, then an identified arm's)")
        sub.add_argument("--json", action="store_true", help="print JSON instead of text")
        return sub

    def target_options(sub: argparse.ArgumentParser, local: bool) -> None:
        sub.add_argument("--landing-x", type=float, help="target x_l [m] (default: "
                         "task.landing_x)")
        sub.add_argument("--landing-height", type=float, help="target height y_l [m] "
                         "(default: task.landing_height)")
        sub.add_argument("--flight", choices=FLIGHTS, help="default: planner.flight")
        if local:
            sub.add_argument("--torque-limits", type=float, nargs=3, metavar="NM",
                             help="per-joint limits [Nm] (default: planner.torque_limits)")

    plan = command("plan", "plan the robust throw, or evaluate one release point")
    plan.add_argument("--objective", choices=OBJECTIVES, help="default: planner.objective")
    plan.add_argument("--release-x", type=float, help="evaluate this release x [m]")
    target_options(plan, local=True)

    sweep = command("sweep", "sensitivity indices over the release-x range (Fig. 6, 7)")
    sweep.add_argument("--step", type=float, help="candidate spacing [m] "
                       "(default: planner.sweep_step)")

    montecarlo = command("montecarlo", "throw a plan many times with perturbations (Sec. VI)")
    which = montecarlo.add_mutually_exclusive_group(required=True)
    which.add_argument("--release-x", type=float, help="throw from this release x [m]")
    which.add_argument("--objective", choices=OBJECTIVES, help="throw this objective's plan")
    montecarlo.add_argument("--trials", type=int, help="default: montecarlo.trials")
    montecarlo.add_argument("--initial-angle-std", type=float,
                            help="sigma of theta(0) [rad] (default: uncertainty.initial_angle_std)")
    montecarlo.add_argument("--coulomb-friction", type=float, nargs="+", metavar="MU",
                            help="mu_c [Nm], or MIN MAX for a uniform range "
                            "(default: uncertainty.coulomb_friction)")
    montecarlo.add_argument("--seed", type=int, help="default: montecarlo.seed")
    montecarlo.add_argument("--csv", type=Path, help="write one row per trial to this file")
    montecarlo.add_argument("--model-sources", action="store_true", help=MODEL_SOURCES_HELP)
    target_options(montecarlo, local=True)

    gains = command("gains", "plan and throw one target under the servo's gains times each "
                    "scale (0: open loop): the closed loop's predicted std against the plant's")
    gains.add_argument("--scales", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0, 2.0],
                       help="gain scales (default: 0 0.25 0.5 1 2)")
    gains.add_argument("--trials", type=int, help="per scale (default: montecarlo.trials)")
    gains.add_argument("--seed", type=int, help="default: montecarlo.seed")
    gains.add_argument("--model-sources", action="store_true", help=MODEL_SOURCES_HELP)
    gains.add_argument("--kp", type=float, nargs=3, metavar="NM_PER_RAD",
                       help="the gains to scale instead of controller.kp (with --kd)")
    gains.add_argument("--kd", type=float, nargs=3, metavar="NMS_PER_RAD",
                       help="instead of controller.kd (with --kp)")
    gains.add_argument("--torque-reserve", type=float, default=0.1,
                       help="with --kp: the share of each limit plans leave to the feedback")
    gains.add_argument("--plot", type=Path, help="write the figure of std against scale (PNG)")
    target_options(gains, local=False)

    demo = command("demo", "the paper's experiment through the cell, with a report folder")
    demo.add_argument("--out", type=Path, help="report folder (default: results/<time>/)")
    demo.add_argument("--trials", type=int, help="trials per campaign (default: "
                      "montecarlo.trials; 200 with --quick)")
    demo.add_argument("--quick", action="store_true", help="a short run")
    demo.add_argument("--simulators", type=int, default=2, help="simulator nodes to start")
    demo.add_argument("--domain-id", type=int, help="ROS domain of the demo's suite "
                      "(default: a private one)")

    table = command("table", "build the planner node's plan table for the parameters "
                    "(planner.table.*), or inspect a table file")
    table.add_argument("action", choices=("build", "inspect"))
    table.add_argument("--cache-dir", type=Path, help="where the planner node looks for it "
                       "(default: $ROS_HOME/throw_cell/plan_tables)")
    table.add_argument("--file", type=Path, help="inspect this file instead of the cache's "
                       "table for the parameters")

    recover = command("recover", "make a complete bag of one whose recorder was killed "
                      "(metadata.yaml and an indexed MCAP file, as `ros2 bag reindex`)")
    recover.add_argument("bag", type=Path, help="the bag folder")

    identify = command("identify", "identify the arm from recorded throws (bags of the "
                       "cell): masses, frictions, actuators, with 95%% intervals")
    identify.add_argument("bags", type=Path, nargs="+", metavar="BAG", help="bag folders")
    identify.add_argument("--out", type=Path, help="write the identified arm as a parameter "
                          "file to load after the cell's own (--params-file ... --params-file "
                          "OUT)")

    up = command("up", "start the ROS 2 suite (planner, simulator, Monte-Carlo, recorder)")
    up.add_argument("--simulators", type=int, default=1, help="simulator nodes to start")
    up.add_argument("--respawn", type=float, nargs="?", const=3.0, default=None,
                    metavar="DELAY", help="start a node that dies again after DELAY s "
                    "(default 3) instead of stopping the suite")

    call = commands.add_parser("call", help="call a running suite over ROS 2",
                               description="call a running suite over ROS 2")
    targets = call.add_subparsers(dest="target", required=True, metavar="TARGET")

    def target(name: str, help_text: str) -> argparse.ArgumentParser:
        sub = targets.add_parser(name, help=help_text, description=help_text)
        sub.add_argument("--params-file", type=Path, default=None,
                         help="for defaults (default: the installed file)")
        sub.add_argument("--json", action="store_true", help="print JSON instead of text")
        sub.add_argument("--timeout", type=float, default=10.0,
                         help="seconds to wait for the suite to answer")
        return sub

    call_plan = target("plan", "call plan_throw")
    call_plan.add_argument("--objective", choices=OBJECTIVES)
    call_plan.add_argument("--release-x", type=float, help="evaluate this release x [m]")
    target_options(call_plan, local=False)
    call_mc = target("montecarlo", "run a run_monte_carlo goal with a progress bar")
    which = call_mc.add_mutually_exclusive_group()
    which.add_argument("--release-x", type=float, help="throw from this release x [m]")
    which.add_argument("--objective", choices=OBJECTIVES)
    call_mc.add_argument("--trials", type=int, help="default: montecarlo.trials")
    call_mc.add_argument("--initial-angle-std", type=float,
                         help="default: uncertainty.initial_angle_std")
    call_mc.add_argument("--coulomb-friction", type=float, nargs="+", metavar="MU",
                         default=[0.0], help="mu_c, or MIN MAX (default: 0)")
    call_mc.add_argument("--seed", type=int, help="default: montecarlo.seed")
    call_mc.add_argument("--mode", choices=("simulator", "batch"), default="simulator")
    call_mc.add_argument("--record", action="store_true", help="record a rosbag2 bag")
    call_mc.add_argument("--model-sources", action="store_true", help=MODEL_SOURCES_HELP)
    target_options(call_mc, local=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    keep_freed_memory()  # the commands that plan in this process: no page faults
    command = args.command if args.command != "call" else f"call {args.target}"
    try:
        config = load_config(args.params_file)
        if command == "up":
            return run_up(config, args)
        if command == "demo":
            return run_demo_command(config, args)
        result = COMMANDS[command](config, args)
    except ValueError as error:
        print(f"{PROG}: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:  # the suite did not answer, a bag with nothing to identify
        print(f"{PROG}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(TEXT[command](result))
    refusal = REFUSAL.get(command, lambda _: None)(result)
    if refusal:  # the suite answered, but refused or failed: scripts see status 1
        print(f"{PROG}: {refusal}", file=sys.stderr)
        return 1
    return 0


def run_up(config: CellConfig, args: argparse.Namespace) -> int:
    if args.simulators < 1:
        raise ValueError(f"--simulators must be at least 1, got {args.simulators}")
    params_files = [path.resolve() for path in args.params_file or [default_params_file()]]
    if args.respawn is not None and args.respawn < 0:
        raise ValueError(f"--respawn must be a delay >= 0 s, got {args.respawn}")
    return supervise(suite_commands(params_files, args.simulators),
                     respawn_delay=args.respawn)


def run_demo_command(config: CellConfig, args: argparse.Namespace) -> int:
    from throw_cell.demo import run_demo
    from throw_cell.robustness_map import FULL, QUICK

    trials = args.trials or (200 if args.quick else config.trials)
    if trials <= 0 or args.simulators < 1:
        raise ValueError("--trials and --simulators must be positive")
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id if args.domain_id is not None
                                      else claim_domain(100, 100))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.params_file and len(args.params_file) > 1:
        raise ValueError("demo takes one --params-file (merge them into one)")
    params_file = (args.params_file[0] if args.params_file else default_params_file()).resolve()
    run_demo(args.out, trials, params_file, args.simulators,
             layout=QUICK if args.quick else FULL)
    return 0


def run_call_plan(config: CellConfig, args: argparse.Namespace) -> dict:
    from throw_cell.client import SuiteClient, plan_response_summary
    from throw_interfaces.srv import PlanThrow

    request = PlanThrow.Request(
        landing_x=config.task.landing_x if args.landing_x is None else args.landing_x,
        landing_height=_optional(args.landing_height), flight=args.flight or "",
        objective=args.objective or "", release_x=_optional(args.release_x),
        compact=True)  # the summary needs no trajectory points
    with SuiteClient(args.timeout) as client:
        return plan_response_summary(client.plan(request))


def run_call_montecarlo(config: CellConfig, args: argparse.Namespace) -> dict:
    from throw_cell.client import ProgressBar, SuiteClient, monte_carlo_summary
    from throw_interfaces.action import RunMonteCarlo

    trials = config.trials if args.trials is None else args.trials
    if trials <= 0:
        raise ValueError(f"--trials must be positive, got {trials}")
    if len(args.coulomb_friction) > 2:
        raise ValueError("--coulomb-friction takes one value or MIN MAX")
    goal = RunMonteCarlo.Goal(
        objective=args.objective or "",
        release_x=[] if args.release_x is None else [args.release_x], trials=trials,
        initial_angle_std=(config.uncertainty.initial_angle_std
                           if args.initial_angle_std is None else args.initial_angle_std),
        coulomb_friction=args.coulomb_friction,
        seed=config.seed if args.seed is None else args.seed, mode=args.mode,
        record=args.record, model_sources=args.model_sources,
        landing_x=_optional(args.landing_x),
        landing_height=_optional(args.landing_height), flight=args.flight or "")
    progress = ProgressBar(trials)
    with SuiteClient(args.timeout) as client:
        result = client.monte_carlo(goal, progress.update)
    progress.close()
    return monte_carlo_summary(result)


def run_recover(config: CellConfig, args: argparse.Namespace) -> dict:
    from throw_cell.bag import recover

    recovered = recover(args.bag)
    return {"bag": str(recovered.path), "messages": sum(recovered.counts.values()),
            **{f"topic {topic}": count for topic, count in recovered.counts.items()},
            "damaged_file_kept_as": str(recovered.damaged_file)}


def run_identify(config: CellConfig, args: argparse.Namespace) -> dict:
    from throw_cell.calibration import identification_summary, identify_bags, parameter_file_text

    try:
        identification = identify_bags(config.arm, args.bags)
    except ValueError as error:  # a bag it cannot read or use, data that determine nothing
        raise RuntimeError(f"identify: {error}") from None
    summary = identification_summary(identification)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(parameter_file_text(identification, args.bags))
        summary["parameter_file"] = str(args.out)
    return summary


def format_identification(r: dict) -> str:
    lines = [f"throws               {r['throws']} ({r['samples']} samples used)",
             "torque residual rms  " + ", ".join(
                 f"{new:.4g} Nm (nominal model {old:.4g})" for new, old in zip(
                     r["residual_rms"], r["nominal_residual_rms"], strict=True)),
             f"  {'parameter':<22} {'value':>12} {'std':>10}  95% interval"]
    lines += [f"  {p['name']:<22} {p['value']:12.6g} {p['std']:10.3g}  "
              f"[{p['interval_95'][0]:.6g}, {p['interval_95'][1]:.6g}] {p['unit']}"
              for p in r["parameters"]]
    lines += [f"  {name:<22} not in the data: its joint moved one way only"
              for name in r["one_way"]]
    if "parameter_file" in r:
        lines.append(f"parameter file       {r['parameter_file']}")
    return "\n".join(lines)


def run_table(config: CellConfig, args: argparse.Namespace) -> dict:
    from throw_cell.plan_tables import config_key, default_cache_dir, table_file
    from throw_planner.search.plan_table import CorruptTableError, PlanTable, build_plan_table

    key = config_key(config)
    path = args.file or table_file(args.cache_dir or default_cache_dir(), key)
    if args.action == "build":
        def progress(done: int, total: int) -> None:
            print(f"{PROG}: planned {done} of {total} targets", file=sys.stderr)

        table = build_plan_table(config.arm, config.task, config.planner, config.uncertainty,
                                 config.table, progress=progress)
        table.save(path)
    else:
        if not path.exists():
            return {"file": str(path), "valid": False,
                    "reason": "no table file (build one: throw-cell table build)"}
        try:
            table = PlanTable.load(path, None)
        except CorruptTableError as error:
            return {"file": str(path), "valid": False, "reason": str(error)}
    return {"file": str(path), "valid": True, "matches_parameters": table.key == key,
            "key": table.key, "objective": table.objective,
            "landing_height": table.landing_height, "build_time": table.build_time,
            "targets": table.rows()}


def run_plan(config: CellConfig, args: argparse.Namespace) -> dict:
    plan = _plan(with_target(config, args), args.objective, args.release_x, args.flight)
    prediction = landing_prediction(config.arm, plan, plan.uncertainty.initial_angle_std,
                                    plan.uncertainty.friction_range, config.drive_limits)
    return {**plan.summary(), "landing_prediction_std": prediction.std,
            "landing_prediction_shift": prediction.shift}


def with_target(config: CellConfig, args: argparse.Namespace) -> CellConfig:
    """The configuration with the command line's target and torque limits."""
    planner = {} if args.torque_limits is None else {"torque_limits": tuple(args.torque_limits)}
    return dataclasses.replace(config, task=config.task.aimed_at(args.landing_x,
                                                                 args.landing_height),
                               planner=dataclasses.replace(config.planner, **planner))


def _optional(value: float | None) -> list[float]:
    return [] if value is None else [value]


def run_gains(config: CellConfig, args: argparse.Namespace) -> dict:
    if (args.kp is None) != (args.kd is None):
        raise ValueError("--kp and --kd go together")
    if args.kp is not None:
        servo = JointServo(tuple(args.kp), tuple(args.kd), config.arm.servo.rate,
                           args.torque_reserve)
        limits = tuple(servo.planning_limits(config.drive_limits).tolist())
        config = dataclasses.replace(config, arm=dataclasses.replace(config.arm, servo=servo),
                                     planner=dataclasses.replace(config.planner,
                                                                 torque_limits=limits))
    planner = dataclasses.replace(config.planner, flight=args.flight or config.planner.flight)
    config = dataclasses.replace(config, task=config.task.aimed_at(args.landing_x,
                                                                   args.landing_height),
                                 planner=planner)
    result = gain_sweep(config, list(args.scales),
                        config.trials if args.trials is None else args.trials,
                        config.seed if args.seed is None else args.seed, args.model_sources)
    if args.plot:
        plot_gain_sweep(result, args.plot)
        result["plot"] = str(args.plot)
    return result


def run_sweep(config: CellConfig, args: argparse.Namespace) -> dict:
    sweep = sweep_releases(config.arm, config.task, config.planner, step=args.step)
    return {"candidates": [
        {"release_x": float(x), "feasible": bool(ok),
         "initial_angle_index": _number(index), "coulomb_sensitivity": _number(coulomb),
         **({} if ok else {"reason": reason})}
        for x, ok, index, coulomb, reason in zip(
            sweep.motion.release_x, sweep.feasible, sweep.initial_angle_index,
            sweep.coulomb_sensitivity, sweep.motion.reason, strict=True)]}


def run_montecarlo(config: CellConfig, args: argparse.Namespace) -> dict:
    trials = config.trials if args.trials is None else args.trials
    sigma = (config.uncertainty.initial_angle_std if args.initial_angle_std is None
             else args.initial_angle_std)
    friction = args.coulomb_friction or [config.uncertainty.coulomb_friction]
    if len(friction) > 2:
        raise ValueError("--coulomb-friction takes one value or MIN MAX")
    friction = friction[0] if len(friction) == 1 else tuple(friction)
    seed = config.seed if args.seed is None else args.seed
    perturbations = draw_perturbations(trials, sigma, friction, seed,
                                       config.uncertainty if args.model_sources else None)
    config = with_target(config, args)
    plan = _plan(config, args.objective, args.release_x, args.flight)
    program = TorqueProgram.of_plan(plan)
    started = time.perf_counter()
    height = plan.flight.landing_height
    result = run_monte_carlo(config.arm, program, perturbations, config.substeps, height,
                             config.plant, torque_limits=config.drive_limits)
    elapsed = time.perf_counter() - started
    nominal = simulate_throws(config.arm, program, np.zeros((1, 3)), 0.0, config.substeps,
                              landing_height=height, torque_limits=config.drive_limits)
    if args.csv:
        write_trials_csv(args.csv, result)
    return {**campaign_summary(plan, result, plan.flight.landing_x, config.arm,
                               config.drive_limits),
            "nominal_landing": _number(nominal.landing_x[0]), "simulation_time": elapsed}


def _plan(config: CellConfig, objective: str | None, release_x: float | None,
          flight: str | None = None) -> ThrowPlan:
    return plan_throw(config.arm, config.task, config.planner, config.uncertainty,
                      objective=objective, release_x=release_x, flight=flight)


def _number(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def format_plan(p: dict) -> str:
    s = p["initial_angle_sensitivity"]
    v = p["landing_velocity"]
    lines = [
        f"objective            {p['objective']}, {p['flight']} flight",
        f"target               x_l = {p['landing_x']:.4f} m, y_l = {p['landing_height']:.4f} m;"
        f" landing velocity [{v[0]:.3f}, {v[1]:.3f}] m/s after {p['flight_time']:.4f} s",
        f"release point        x_r = {p['release_x']:.4f} m, y_r = {p['release_y']:.4f} m, "
        f"t_r = {p['release_time']:.4f} s",
        f"release velocity     [{p['release_velocity'][0]:.3f}, {p['release_velocity'][1]:.3f}]"
        f" m/s, phi_r = {p['release_orientation']:.4f} rad",
        f"d x_l / d theta(0)   [{s[0]:.3f}, {s[1]:.3f}, {s[2]:.3f}] m/rad",
        f"I_init (eq. 57)      {p['initial_angle_index']:.3f}",
        f"d x_l / d mu_c       {p['coulomb_sensitivity']:.5f} m/Nm (I_Co = "
        f"{p['coulomb_index']:.5f})",
        f"predicted std        {p['predicted_landing_std']:.4f} m (sigma = "
        f"{p['initial_angle_std']} rad, mu_c = {p['coulomb_friction']} Nm); "
        f"second order {p['second_order_landing_std']:.5f} m",
        f"prediction           std {p['landing_prediction_std']:.5f} m, shift "
        f"{p['landing_prediction_shift']:+.5f} m (mu_c in [0, {p['coulomb_friction']}] Nm, "
        "its response thrown)",
        f"start joint angles   {np.round(p['start_joint_angles'], 4).tolist()} rad",
        f"peak torque          {np.round(p['peak_torque'], 2).tolist()} Nm",
        f"follow-through       brakes to rest in {p['braking_time']:.3f} s, peak torque "
        f"{np.round(p['braking_peak_torque'], 2).tolist()} Nm",
        f"samples              {p['sample_count']} at {p['time_step'] * 1e3:.4f} ms "
        f"(planned in {p['planning_time'] * 1e3:.0f} ms)",
    ]
    if "search" in p:
        s = p["search"]
        lines.append(f"free-flight search   {s['coarse_feasible']} of {s['coarse_candidates']} "
                     f"grid throws feasible; refine gain {s['refine_gain']:.2f}x")
        if "prediction_refined" in s:
            lines.append(f"prediction refine    rms error {s['prediction_start'] * 1e3:.2f} -> "
                         f"{s['prediction_refined'] * 1e3:.2f} mm in "
                         f"{s['prediction_evaluations']} predictions")
    return "\n".join([*lines, "", format_budget(p)])


def format_budget(p: dict) -> str:
    """The uncertainty budget as a table, largest share first."""
    rows = sorted(p["uncertainty_budget"], key=lambda r: -r["share"])
    lines = [f"uncertainty budget (over all sources: landing std "
             f"{p['budget_landing_std']:.4f} m, shift {p['budget_landing_shift']:+.4f} m, "
             f"rms error {p['budget_rms_error']:.4f} m)",
             f"  {'source':<20} {'d x_l / d p':>12} {'std':>10} {'x_l moves':>11} {'share':>7}"
             "  in the arm's names"]
    lines += [f"  {r['source']:<20} {r['sensitivity']:12.4g} {r['std']:10.4g} "
              f"{_moves(r):>11} {r['share']:6.1%}  {r['label']}" for r in rows]
    return "\n".join(lines)


def _moves(row: dict) -> str:
    """How a budget row moves the landing: its std, or (a shift) its signed offset."""
    if row.get("shift", 0.0):
        return f"{row['shift']:+.5f} m"
    return f"{np.sqrt(row['variance']):.5f} m"


def format_call_plan(p: dict) -> str:
    fields = {key: value for key, value in p.items() if key != "uncertainty_budget"}
    if not p["success"]:
        return format_fields(fields)
    return "\n".join([format_fields(fields), "", format_budget(p)])


def format_sweep(result: dict) -> str:
    rows = result["candidates"]
    feasible = [r for r in rows if r["feasible"]]
    lines = [f"{'x_r [m]':>8}  {'I_init':>9}  {'dx_l/dmu_c':>11}"]
    for r in rows:
        if r["feasible"]:
            lines.append(f"{r['release_x']:8.3f}  {r['initial_angle_index']:9.3f}  "
                         f"{r['coulomb_sensitivity']:11.5f}")
        else:
            lines.append(f"{r['release_x']:8.3f}  infeasible: {r['reason']}")
    if feasible:
        best = min(feasible, key=lambda r: r["initial_angle_index"])
        flat = min(feasible, key=lambda r: abs(r["coulomb_sensitivity"]))
        lines.append(f"min I_init {best['initial_angle_index']:.3f} at x_r = "
                     f"{best['release_x']:.3f}; min |dx_l/dmu_c| "
                     f"{abs(flat['coulomb_sensitivity']):.5f} at x_r = {flat['release_x']:.3f}")
    return "\n".join(lines)


def format_montecarlo(r: dict) -> str:
    return "\n".join([
        f"release x            {r['release_x']:.4f} m ({r['objective']})",
        f"trials               {r['trials']} (failed {r['failed_trials']}), sigma = "
        f"{r['initial_angle_std']} rad, mu_c = {r['coulomb_friction']} Nm, seed {r['seed']}",
        f"model sources        {'every uncertainty.* std' if r['model_sources'] else 'none'}",
        f"landing              mean {r['landing_mean']:.4f} m, std {r['landing_std']:.4f} m "
        f"(95%: {r['landing_std_low']:.4f} to {r['landing_std_high']:.4f} m)",
        f"predicted            mean {r['predicted_landing_mean']:.4f} m, std "
        f"{r['predicted_landing_std']:.4f} m (linearized, {_inside(r['predicted_std_inside'])}); "
        f"second order mean {r['second_order_landing_mean']:.4f} m, std "
        f"{r['second_order_landing_std']:.4f} m ({_inside(r['second_order_std_inside'])}); "
        f"with the friction thrown mean {r['landing_prediction_mean']:.4f} m, std "
        f"{r['landing_prediction_std']:.4f} m ({_inside(r['prediction_std_inside'])})",
        f"nominal landing      {r['nominal_landing']:.4f} m (no perturbation)",
        f"simulated in         {r['simulation_time'] * 1e3:.0f} ms",
    ])


def _inside(inside: bool) -> str:
    return "inside the interval" if inside else "outside the interval"


def format_table(r: dict) -> str:
    lines = [f"file                 {r['file']}"]
    if not r["valid"]:
        return "\n".join([*lines, f"not usable           {r['reason']}"])
    lines += [f"parameters           {'these' if r['matches_parameters'] else 'other'} "
              f"parameters (key {r['key'][:16]})",
              f"objective            {r['objective']} at y_l = {r['landing_height']} m, "
              f"built in {r['build_time']:.1f} s",
              f"  {'x_l [m]':>8} {'x_r [m]':>8} {'y_r [m]':>8} {'T [s]':>7} {'t_r [s]':>8} "
              f"{'objective [m]':>14} {'plan [s]':>9}"]
    for row in r["targets"]:
        if "reason" in row:
            lines.append(f"  {row['landing_x']:8.3f}  no plan: {row['reason']}")
        else:
            lines.append(f"  {row['landing_x']:8.3f} {row['release_x']:8.4f} "
                         f"{row['release_y']:8.4f} {row['flight_time']:7.4f} "
                         f"{row['release_time']:8.4f} {row['objective']:14.6f} "
                         f"{row['planning_time']:9.2f}")
    return "\n".join(lines)


def format_fields(result: dict) -> str:
    return "\n".join(f"{key:<24} {value}" for key, value in result.items())


REFUSAL = {
    "call plan": lambda r: None if r["success"] else f"plan_throw refused: {r['message']}",
    "call montecarlo": lambda r: (
        f"run_monte_carlo did not complete: {r['message'] or 'no reason given'}"
        if not r["complete"] else f"the campaign's {r['bag_message']}"
        if not r.get("bag_complete", True) else None),
    "table": lambda r: (f"plan table not usable: {r['reason']}" if not r["valid"] else None
                        if r["matches_parameters"] else
                        "the plan table was built for other parameters"),
}
"""What a call's answer says went wrong (None: it succeeded)."""
COMMANDS = {"plan": run_plan, "sweep": run_sweep, "montecarlo": run_montecarlo,
            "call plan": run_call_plan, "call montecarlo": run_call_montecarlo,
            "recover": run_recover, "table": run_table, "identify": run_identify,
            "gains": run_gains}
TEXT = {"plan": format_plan, "sweep": format_sweep, "montecarlo": format_montecarlo,
        "call plan": format_call_plan, "call montecarlo": format_fields,
        "recover": format_fields, "table": format_table, "identify": format_identification,
        "gains": format_gain_sweep}


if __name__ == "__main__":
    sys.exit(main())
