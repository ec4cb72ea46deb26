"""A gain sweep: one target planned and thrown under the arm's servo at several gain
scales (0: open loop), the plans' closed-loop predictions against the plant.

Each scale is its own plan (the planner's sensitivities are the closed loop's, so the
optimum moves with the gains) thrown through the same perturbations: theta(0) ~
N(0, sigma^2) per joint and mu_c uniform in [0, uncertainty.coulomb_friction], with
every other source's draws too when asked, against the cell's prediction
(`prediction.landing_prediction`, the model sources' nodes too) and the plan's second
order (the model sources' linear budget added). A recorded subset says how near the
feedback drives the commands to the torque limits.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from throw_cell.params import CellConfig
from throw_planner.model.servo import with_gain_scale
from throw_planner.search.planner import PlanningError, plan_throw
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, commanded_torque, simulate_throws
from throw_sim.prediction import landing_prediction

RECORDED_TRIALS = 50  # whose commands are checked against the limits


def gain_sweep(config: CellConfig, scales: list[float], trials: int, seed: int,
               model_sources: bool = False) -> dict:
    """One row per gain scale: the plan, its predicted std, the simulated one."""
    if not scales or trials < 2:
        raise ValueError("a gain sweep needs scales and at least 2 trials")
    uncertainty = config.uncertainty
    friction = (0.0, uncertainty.coulomb_friction)
    perturbations = draw_perturbations(trials, uncertainty.initial_angle_std, friction, seed,
                                       uncertainty if model_sources else None)
    rows = []
    for scale in scales:
        arm = with_gain_scale(config.arm, scale)
        row: dict = {"gain_scale": scale, "kp": list(arm.servo.kp), "kd": list(arm.servo.kd)}
        started = time.perf_counter()
        try:
            plan = plan_throw(arm, config.task, config.planner, uncertainty)
        except PlanningError as error:
            rows.append({**row, "reason": str(error)})
            continue
        row["planning_time"] = time.perf_counter() - started
        program = TorqueProgram.of_plan(plan)
        height = plan.flight.landing_height
        result = run_monte_carlo(arm, program, perturbations, config.substeps, height,
                                 config.plant, torque_limits=config.drive_limits)
        landings = result.succeeded
        prediction = landing_prediction(arm, plan, uncertainty.initial_angle_std, friction,
                                        config.drive_limits,
                                        uncertainty if model_sources else None)
        model_variance = plan.budget.variance_of(MODEL_SOURCES) if model_sources else 0.0
        row.update(
            release_x=plan.release_x, motion_time=float(plan.evaluation.motion.release.time[0]),
            predicted_std=prediction.std, predicted_shift=prediction.shift,
            second_order_std=float(np.sqrt(plan.second_order_landing_std**2 + model_variance)),
            simulated_std=float(np.std(landings)),
            simulated_shift=float(np.mean(landings) - plan.flight.landing_x),
            failed=int(result.outcome.failed.sum()),
            peak_command_fraction=_peak_command_fraction(config, arm, program, perturbations))
        row["ratio"] = row["simulated_std"] / row["predicted_std"]
        rows.append(row)
    return {"landing_x": config.task.landing_x, "trials": trials,
            "model_sources": model_sources, "rate": config.arm.servo.rate, "rows": rows}


def _peak_command_fraction(config: CellConfig, arm, program: TorqueProgram,
                           perturbations) -> float:
    """The largest |command| over its limit in the first RECORDED_TRIALS trials (1: the
    drive saturates; NaN without limits)."""
    limits = np.asarray(config.drive_limits, dtype=float)
    if not np.all(limits > 0):
        return float("nan")
    count = min(RECORDED_TRIALS, perturbations.trials)
    outcome = simulate_throws(arm, program, perturbations.initial_offset[:count],
                              perturbations.coulomb_friction[:count], config.substeps,
                              record=True, torque_limits=limits)
    peak = max(np.max(np.abs(commanded_torque(arm, program,
                                              outcome.joint_trajectory[..., k:k + 1], limits))
                      / limits) for k in range(count))
    return float(peak)


def format_gain_sweep(result: dict) -> str:
    """The sweep as a table, std in mm."""
    lines = [f"gain sweep at x_l = {result['landing_x']:g} m, {result['trials']} trials"
             f"{', every source' if result['model_sources'] else ''} "
             f"(servo at {result['rate']:g} Hz)",
             f"{'scale':>6} {'release x':>9} {'T [s]':>6} {'predicted':>10} {'2nd order':>10}"
             f" {'simulated':>10} {'sim/pred':>8} {'shift':>8} {'|cmd|/lim':>9}"]
    for row in result["rows"]:
        if "reason" in row:
            lines.append(f"{row['gain_scale']:>6g}  refused: {row['reason']}")
            continue
        lines.append(f"{row['gain_scale']:>6g} {row['release_x']:>9.4f} "
                     f"{row['motion_time']:>6.3f} {1e3 * row['predicted_std']:>8.3f}mm "
                     f"{1e3 * row['second_order_std']:>8.3f}mm "
                     f"{1e3 * row['simulated_std']:>8.3f}mm {row['ratio']:>8.2f} "
                     f"{1e3 * row['simulated_shift']:>6.2f}mm "
                     f"{row['peak_command_fraction']:>9.2f}")
    return "\n".join(lines)


def plot_gain_sweep(result: dict, path: Path) -> None:
    """Landing std against the gain scale, predicted and simulated (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [row for row in result["rows"] if "reason" not in row]
    scales = [row["gain_scale"] for row in rows]
    figure, axes = plt.subplots(figsize=(6.0, 4.0))
    axes.semilogy(scales, [1e3 * row["predicted_std"] for row in rows], "o-",
                  label="predicted (the plant at the sources' nodes)")
    axes.semilogy(scales, [1e3 * row["second_order_std"] for row in rows], "^:",
                  label="second-order expansion")
    axes.semilogy(scales, [1e3 * row["simulated_std"] for row in rows], "s--",
                  label=f"simulated ({result['trials']} trials)")
    saturated = [row["gain_scale"] for row in rows if row["peak_command_fraction"] >= 1.0]
    if saturated:
        axes.axvspan(min(saturated), max(scales), color="0.9", label="commands saturate")
    axes.set_xlabel("gain scale (0 = open loop)")
    axes.set_ylabel("landing std [mm]")
    refused = [f"{row['gain_scale']:g}" for row in result["rows"] if "reason" in row]
    axes.set_title(f"x_l = {result['landing_x']:g} m" + (
        f"; scale {', '.join(refused)} refused" if refused else ""))
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
