"""The robust throw: the release point that minimizes a landing-sensitivity objective.

Fixed flight, paper Sec. V: sweep candidate release x along the task's parabola, then
refine around the best candidate by repeated finer sweeps. Infeasible candidates (out
of reach, released below the ground, over a torque limit) are skipped, not errors.
Free flight (`throw_planner.search.free_flight`): the planner chooses the release point, the
flight and the motion time, and minimizes the second-order prediction.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.motion import kernel as motion_kernel
from throw_planner.motion.ballistics import ThrowTask, flight_time
from throw_planner.motion.follow_through import (
    BRAKING_TIME_RANGE,
    FollowThrough,
    FollowThroughError,
    follow_through,
)
from throw_planner.motion.trajectory import check_start_pose, start_joint_angles
from throw_planner.search.free_flight import (
    FreeFlightConfig,
    FreeFlightError,
    counted_reasons,
    evaluate_flights,
    search_box,
    search_free_flight,
)
from throw_planner.search.prediction_refine import LandingPredictor, refine_on_samples
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.linearization import (
    ReleaseEvaluation,
    evaluate,
    servo_hold_reason,
)
from throw_planner.sensitivity.second_order import (
    LandingExpansion,
    landing_expansion,
    landing_expansions,
)
from throw_planner.sensitivity.uncertainty import Uncertainty, UncertaintyBudget

OBJECTIVES = ("initial_angle", "coulomb", "combined")
FLIGHTS = ("fixed", "free")
REFINE_POINTS = 17


DELAY_STDS_IN_REACH = 4  # release delays this many stds early or late stay within the motion


class PlanningError(ValueError):
    """No plan can be made for the request; the message says why."""


@dataclass(frozen=True)
class PlannerConfig:
    """How the planner searches (parameters planner.*)."""

    sample_time: float = 1e-3
    release_x_range: tuple[float, float] = (0.104, 0.47)
    sweep_step: float = 0.002
    refine_tolerance: float = 1e-6
    objective: str = "initial_angle"
    torque_limits: tuple[float, float, float] = (0.0, 0.0, 0.0)  # 0: no limit
    flight: str = "fixed"  # fixed: the task's parabola (the paper); free: chosen
    free: FreeFlightConfig = field(default_factory=FreeFlightConfig)
    braking_time_range: tuple[float, float] = BRAKING_TIME_RANGE  # follow-through T_b [s]
    # the plant's landing prediction, which free flight's last refine minimizes for
    # free.prediction_evaluations predictions (`prediction_refine`); None: the expansion's
    prediction: LandingPredictor | None = None
    # Delta T of the fixed-flight sweep and its refine, whose best release is then
    # evaluated on sample_time (refined there if a limit makes it infeasible); 0: sample_time
    sweep_sample_time: float = 0.0

    def __post_init__(self) -> None:
        check_flight(self.flight)
        if not np.isfinite(self.sample_time) or self.sample_time <= 0:
            raise ValueError(f"planner.sample_time must be positive, got {self.sample_time}")
        if not np.isfinite(self.sweep_sample_time) or not (
                self.sweep_sample_time == 0 or self.sweep_sample_time >= self.sample_time):
            raise ValueError("planner.sweep_sample_time must be 0 (planner.sample_time) or "
                             f"at least planner.sample_time ({self.sample_time} s), got "
                             f"{self.sweep_sample_time}")
        check_release_range(self.release_x_range)
        if not np.isfinite(self.sweep_step) or self.sweep_step <= 0:
            raise ValueError(f"planner.sweep_step must be positive, got {self.sweep_step}")
        if not np.isfinite(self.refine_tolerance) or self.refine_tolerance <= 0:
            raise ValueError(
                f"planner.refine_tolerance must be positive, got {self.refine_tolerance}")
        check_objective(self.objective)
        low, high = self.braking_time_range
        if not (np.isfinite(low) and np.isfinite(high) and 0 < low <= high):
            raise ValueError("planner.braking_time_range must be [min, max] with "
                             f"0 < min <= max, got [{low}, {high}]")
        object.__setattr__(self, "free", replace(self.free,
                                                 braking_time_range=self.braking_time_range))
        if len(self.torque_limits) != 3 or any(
                not np.isfinite(v) or v < 0 for v in self.torque_limits):
            raise ValueError("planner.torque_limits must be 3 non-negative values (0: no limit), "
                             f"got {list(self.torque_limits)}")

    @property
    def sweep_step_time(self) -> float:
        """Delta T of the fixed-flight sweep [s]."""
        return self.sweep_sample_time or self.sample_time


def check_objective(objective: str) -> str:
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}; got {objective!r}")
    return objective


def check_flight(flight: str) -> str:
    if flight not in FLIGHTS:
        raise ValueError(f"flight must be one of {', '.join(FLIGHTS)}; got {flight!r}")
    return flight


def check_release_range(release_x_range) -> tuple[float, float]:
    if len(release_x_range) != 2 or not np.all(np.isfinite(release_x_range)):
        raise ValueError(f"release_x_range must be [min, max], got {list(release_x_range)}")
    low, high = release_x_range
    if not low < high:
        raise ValueError(f"release_x_range must have min < max, got [{low}, {high}]")
    return float(low), float(high)


def objective_value(evaluation: ReleaseEvaluation, objective: str,
                    uncertainty: Uncertainty) -> np.ndarray:
    """The quantity to minimize; +inf where a candidate is infeasible."""
    if objective == "initial_angle":
        value = evaluation.initial_angle_index  # eq. 57
    elif objective == "coulomb":
        value = evaluation.coulomb_index  # eq. 58
    else:
        value = uncertainty.landing_variance(evaluation)
    return np.where(evaluation.feasible, value, np.inf)


def objective_residuals(objective: str) -> Callable[[ReleaseEvaluation], np.ndarray] | None:
    """Residuals whose norm is objective_value, for a Gauss-Newton refine: I_init's (eq.
    57). The objectives that weigh mu_c get none: their Coulomb pattern jumps as a throw
    moves (its sign pattern), and Gauss-Newton's longer steps found worse optima there
    (`combined` at 5 m 0.105 against SLSQP's 0.068; `coulomb` at 3 m 7 times worse)."""
    if objective == "initial_angle":
        return lambda evaluation: evaluation.initial_angle_sensitivity
    return None


def compile_ahead() -> None:
    """Compile the planner's kernels (motions, sensitivities) or load them from numba's
    cache: a node that plans calls it before it offers its service or action, so that its
    first request does not wait (0.29 s for a first plan, 0.83 s while a cell started)."""
    motion_kernel.compile_ahead()
    sensitivity_kernel.compile_ahead()


def free_flight_residuals(uncertainty: Uncertainty,
                          objective: str) -> Callable[[ReleaseEvaluation], np.ndarray] | None:
    """Residuals whose squared norm is `free_flight_objective`'s first order: sigma d x_l /
    d theta(0) for `initial_angle` (its variance sigma^2 I_init^2), which precondition the
    free flight's last refine. None where `objective_residuals` gives none."""
    residuals = objective_residuals(objective)
    if residuals is None:
        return None
    std = uncertainty.objective_angle_std(objective)
    return lambda evaluation: std * residuals(evaluation)


def robust_objective(arm: ArmModel, evaluation: ReleaseEvaluation, objective: str,
                     uncertainty: Uncertainty, landing_height: float = 0.0) -> np.ndarray:
    """objective_value, with `combined` over every source: the paper's two and each model
    parameter with a std (their linear variance, `Uncertainty.model_variance`)."""
    value = objective_value(evaluation, objective, uncertainty)
    if objective == "combined":
        value = value + uncertainty.model_variance(arm, evaluation, landing_height)
    return np.where(evaluation.feasible, value, np.inf)


def second_order_error(expansions: list[LandingExpansion], objective: str,
                       uncertainty: Uncertainty) -> np.ndarray:
    """sqrt of the second-order mean square miss of the target that an objective weighs:
    theta(0) ~ N(0, sigma^2) and mu_c uniform in [0, mu_c] (its mean shift counts)."""
    std, friction = (uncertainty.objective_angle_std(objective),
                     uncertainty.objective_friction(objective))
    return np.sqrt([e.mean_square_error(std, friction) for e in expansions])


@dataclass(frozen=True)
class Flight:
    """How the ball flies to the target: the task's parabola, or the one the planner chose."""

    mode: str  # fixed | free
    landing_x: float  # x_l [m]
    landing_height: float  # y_l [m]
    landing_velocity: tuple[float, float]  # [m/s] as the ball descends through y_l
    landing_time: float  # t_l from the start of the throw [s]
    flight_time: float  # from release to landing [s]

    @classmethod
    def of(cls, mode: str, evaluation: ReleaseEvaluation, task: ThrowTask,
           gravity: float) -> Flight:
        release = evaluation.motion.release
        duration = float(flight_time(release.position[:, 0], release.velocity[:, 0], gravity,
                                     task.landing_height))
        vx, vy = release.velocity[:, 0]
        return cls(mode, task.landing_x, task.landing_height,
                   (float(vx), float(vy - gravity * duration)),
                   float(release.time[0]) + duration, duration)


@dataclass(frozen=True)
class ThrowPlan:
    """A planned throw: one evaluated release point and, when optimized, the sweep."""

    objective: str  # an objective, or "fixed" for an evaluated release x
    evaluation: ReleaseEvaluation  # the chosen candidate (K = 1)
    sweep: ReleaseEvaluation | None  # the fixed flight's sweep over release x
    uncertainty: Uncertainty
    planning_time: float  # [s]
    flight: Flight
    expansion: LandingExpansion  # second order in theta(0), mu_c
    budget: UncertaintyBudget  # every model source's share of the landing variance
    follow_through: FollowThrough  # the braking after the release
    search: dict | None = None  # the free flight's search figures
    source: str = "search"  # search: planned for this request | table: from the plan table

    @property
    def release_x(self) -> float:
        return float(self.evaluation.motion.release_x[0])

    @property
    def predicted_landing_std(self) -> float:
        """The paper's linear prediction sqrt(sigma^2 I_init^2 + mu_c^2 I_Co^2)."""
        return float(np.sqrt(self.uncertainty.landing_variance(self.evaluation)[0]))

    @property
    def second_order_landing_shift(self) -> float:
        """The landings' mean shift with second-order terms, as below."""
        shift, _ = self.expansion.moments(self.uncertainty.initial_angle_std,
                                          self.uncertainty.friction_range)
        return shift

    @property
    def second_order_landing_std(self) -> float:
        """The landing std with second-order terms, theta(0) ~ N(0, sigma^2) and mu_c
        uniform in [0, mu_c]."""
        _, variance = self.expansion.moments(self.uncertainty.initial_angle_std,
                                             self.uncertainty.friction_range)
        return float(np.sqrt(variance))

    def summary(self) -> dict:
        """The plan's numbers, in plain Python types (the CLI's JSON keys)."""
        e, m, f = self.evaluation, self.evaluation.motion, self.flight
        return {
            "objective": self.objective,
            "flight": f.mode,
            "landing_x": f.landing_x,
            "landing_height": f.landing_height,
            "landing_velocity": list(f.landing_velocity),
            "landing_time": f.landing_time,
            "flight_time": f.flight_time,
            "release_x": self.release_x,
            "release_y": float(m.release.position[1, 0]),
            "release_time": float(m.release.time[0]),
            "release_velocity": m.release.velocity[:, 0].tolist(),
            "release_orientation": float(m.release.orientation[0]),
            "initial_angle_sensitivity": e.initial_angle_sensitivity[0].tolist(),
            "initial_angle_index": float(e.initial_angle_index[0]),
            "coulomb_sensitivity": float(e.coulomb_sensitivity[0]),
            "coulomb_index": float(e.coulomb_index[0]),
            "start_joint_angles": m.theta[:, 0, 0].tolist(),
            "peak_torque": m.peak_torque[0].tolist(),
            "predicted_landing_std": self.predicted_landing_std,
            "second_order_landing_std": self.second_order_landing_std,
            "second_order_landing_shift": self.second_order_landing_shift,
            "initial_angle_std": self.uncertainty.initial_angle_std,
            "coulomb_friction": self.uncertainty.coulomb_friction,
            "sample_count": int(m.sample_count[0]),
            "time_step": float(m.time_step[0]),
            "planning_time": self.planning_time,
            "uncertainty_budget": self.budget.rows(),
            "budget_landing_std": self.budget.landing_std,
            "budget_landing_shift": self.budget.landing_shift,
            "budget_rms_error": self.budget.rms_error,
            "braking_time": self.follow_through.duration,
            "braking_peak_torque": self.follow_through.peak_torque.tolist(),
            "source": self.source,
            **({"search": self.search} if self.search else {}),
        }


def sweep_releases(arm: ArmModel, task: ThrowTask, config: PlannerConfig,
                   release_x_range: tuple[float, float] | None = None,
                   step: float | None = None) -> ReleaseEvaluation:
    """Evaluate candidates from min to max of the range at a step (Fig. 6, 7)."""
    low, high = check_release_range(release_x_range or config.release_x_range)
    step = config.sweep_step if step is None else step
    if not np.isfinite(step) or step <= 0:
        raise ValueError(f"sweep step must be positive, got {step}")
    count = int(np.floor((high - low) / step + 1e-9)) + 1
    candidates = low + step * np.arange(count)
    return evaluate(arm, planning_task(task, config), candidates, config.sweep_step_time,
                    config.torque_limits)


def planning_task(task: ThrowTask, config: PlannerConfig) -> ThrowTask:
    """The task as planned: the paper's mode (no torque limits) has no floor, as the paper."""
    if any(limit > 0 for limit in config.torque_limits):
        return task
    return replace(task, floor_height=None)


def infeasibility_summary(evaluation: ReleaseEvaluation) -> str:
    return counted_reasons(r for r in evaluation.motion.reason if r)


# Candidates out of reach or with overflowing motions become NaN and are infeasible;
# numpy's warnings about them would only flood a node's log.
@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def plan_throw(arm: ArmModel, task: ThrowTask, config: PlannerConfig, uncertainty: Uncertainty,
               objective: str | None = None, release_x: float | None = None,
               release_x_range: tuple[float, float] | None = None,
               flight: str | None = None) -> ThrowPlan:
    """The robust throw for an objective (fixed or free flight), or one evaluated release x."""
    started = time.perf_counter()
    objective = check_objective(objective or config.objective)
    if release_x is not None and flight == "free":
        raise ValueError("release_x evaluates a point of the fixed flight; "
                         "it cannot go with flight free")
    flight = check_flight(flight or config.flight)
    task = planning_task(task, config)
    try:
        check_start_pose(arm, task, config.free.singularity_margin if flight == "free" else 0.0)
    except ValueError as error:
        raise PlanningError(f"the start pose cannot begin a throw: {error}") from None
    reason = servo_hold_reason(arm, start_joint_angles(arm, task)[:, None])
    if reason:
        raise PlanningError(reason)
    if release_x is not None:
        if not np.isfinite(release_x):
            raise ValueError(f"release_x must be finite, got {release_x}")
        chosen = evaluate(arm, task, [release_x], config.sample_time, config.torque_limits)
        if not chosen.feasible[0]:
            raise PlanningError(f"release x = {release_x} is infeasible: {chosen.motion.reason[0]}")
        return finish_plan(arm, task, config, "fixed", "fixed", chosen, None, uncertainty,
                           started)
    if flight == "free":
        return _plan_free_flight(arm, task, config, uncertainty, objective, started)

    low, high = check_release_range(release_x_range or config.release_x_range)
    sweep = sweep_releases(arm, task, config, (low, high))
    def value_of(evaluation: ReleaseEvaluation) -> np.ndarray:
        return robust_objective(arm, evaluation, objective, uncertainty, task.landing_height)

    values = value_of(sweep)
    if not np.any(np.isfinite(values)):
        raise PlanningError(f"no feasible release in [{low}, {high}]: "
                            f"{infeasibility_summary(sweep)}")
    best = int(np.argmin(values))
    candidates = sweep.motion.release_x
    spacing = candidates[1] - candidates[0] if len(candidates) > 1 else config.sweep_step
    center = float(candidates[best])
    chosen, span = refine_release(arm, task, config, value_of, sweep.take(best), center,
                                  spacing, (low, high), config.sweep_step_time)
    if config.sweep_step_time > config.sample_time:  # the best again, on the plan's step
        center = float(chosen.motion.release_x[0])
        chosen = evaluate(arm, task, [center], config.sample_time, config.torque_limits)
        if not chosen.feasible[0]:  # a limit met between the sweep's samples
            chosen, _ = refine_release(arm, task, config, value_of, chosen, center, span,
                                       (low, high), config.sample_time)
        if not np.isfinite(value_of(chosen)[0]):
            raise PlanningError(
                f"the sweep's best release x = {center:.6f} on planner.sweep_sample_time "
                f"({config.sweep_sample_time} s) and its neighbours within {span:.2g} m are "
                f"infeasible on planner.sample_time ({config.sample_time} s): "
                f"{chosen.motion.reason[0]}; lower planner.sweep_sample_time")
    return finish_plan(arm, task, config, "fixed", objective, chosen, sweep, uncertainty,
                       started)


def refine_release(arm: ArmModel, task: ThrowTask, config: PlannerConfig,
                   value_of: Callable[[ReleaseEvaluation], np.ndarray],
                   chosen: ReleaseEvaluation, center: float, spacing: float,
                   release_x_range: tuple[float, float], sample_time: float
                   ) -> tuple[ReleaseEvaluation, float]:
    """Brackets of REFINE_POINTS releases about the best, each spanning its predecessor's
    two neighbours of it, until they are refine_tolerance apart: the best evaluated throw
    and the last bracket's half-width [m]."""
    low, high = release_x_range
    span = spacing
    while spacing > config.refine_tolerance:
        span, left, right = spacing, center - spacing, center + spacing
        bracket = np.linspace(max(low, left), min(high, right), REFINE_POINTS)
        spacing = bracket[1] - bracket[0]
        # an end within the range is the last grid's neighbour of the center: evaluated
        # (on the sweep's step, for the last bracket again), and no better than the chosen
        bracket = bracket[int(left >= low):REFINE_POINTS - int(right <= high)]
        refined = evaluate(arm, task, bracket, sample_time, config.torque_limits)
        refined_values = value_of(refined)
        index = int(np.argmin(refined_values))
        if refined_values[index] <= value_of(chosen)[0]:
            chosen, center = refined.take(index), float(bracket[index])
    return chosen, span


def free_flight_objective(arm: ArmModel, task: ThrowTask, uncertainty: Uncertainty,
                          objective: str) -> Callable[[ReleaseEvaluation], np.ndarray]:
    """What a free throw minimizes in the end: the objective's second order, for
    `combined` with the model sources' linear variance added [m]; inf if infeasible.
    Its expansions leave out theta(0) or mu_c where the objective weighs it by 0
    (`initial_angle`: no mu_c; `coulomb`: no theta(0)), which saves their moved copies."""
    directions = (uncertainty.objective_angle_std(objective) > 0,
                  max(uncertainty.objective_friction(objective)) > 0)

    def values_of(evaluation: ReleaseEvaluation) -> np.ndarray:
        return free_flight_values(arm, task, uncertainty, objective, evaluation,
                                  landing_expansions(arm, evaluation, task.landing_height,
                                                     directions=directions))

    return values_of


def free_flight_values(arm: ArmModel, task: ThrowTask, uncertainty: Uncertainty,
                       objective: str, evaluation: ReleaseEvaluation,
                       expansions: list[LandingExpansion]) -> np.ndarray:
    """`free_flight_objective` of evaluated throws whose expansions are known."""
    values = second_order_error(expansions, objective, uncertainty)
    if objective == "combined":
        values = np.sqrt(values**2 + uncertainty.model_variance(arm, evaluation,
                                                                task.landing_height))
    return np.where(evaluation.feasible, values, np.inf)


def _plan_free_flight(arm: ArmModel, task: ThrowTask, config: PlannerConfig,
                      uncertainty: Uncertainty, objective: str, started: float) -> ThrowPlan:
    """The grid and a first refine rank by the paper's objective; the last refine minimizes
    `free_flight_objective`."""
    try:
        search = search_free_flight(arm, task, config.sample_time, config.torque_limits,
                                    config.free, lambda e: objective_value(e, objective,
                                                                           uncertainty),
                                    free_flight_objective(arm, task, uncertainty, objective),
                                    objective_residuals(objective),
                                    free_flight_residuals(uncertainty, objective))
    except FreeFlightError as error:
        raise PlanningError(str(error)) from None
    figures = {"coarse_candidates": search.coarse_candidates,
               "coarse_feasible": search.coarse_feasible, "coarse_best": search.coarse_best,
               "refined": search.refined, "refine_gain": search.refine_gain}
    plan = finish_plan(arm, task, config, "free", objective, search.evaluation, None,
                       uncertainty, started, figures)
    if config.prediction is None or config.free.prediction_evaluations == 0:
        return plan
    return refine_by_prediction(arm, task, config, plan, started)


def throw_of(plan: ThrowPlan) -> np.ndarray:
    """A free plan's throw z = (x_r, y_r, T, t_r)."""
    release = plan.evaluation.motion.release
    return np.array([release.position[0, 0], release.position[1, 0], plan.flight.flight_time,
                     release.time[0]])


def refine_by_prediction(arm: ArmModel, task: ThrowTask, config: PlannerConfig,
                         plan: ThrowPlan, started: float) -> ThrowPlan:
    """A free plan refined on config.prediction: its RMS error under the objective's
    theta(0) and mu_c, and for `combined` the model sources' linear variance added (as in
    `free_flight_values`); the search figures gain its value before and after."""
    objective, uncertainty = plan.objective, plan.uncertainty
    box = search_box(arm, task, config.free)
    values: dict[bytes, float] = {}  # a throw's value, once
    best: list = [np.inf, plan]

    def value(z: np.ndarray) -> float:
        if z.tobytes() not in values:
            values[z.tobytes()] = predicted(z)
        return values[z.tobytes()]

    def predicted(z: np.ndarray) -> float:
        unit = box.unit(z)
        if not np.all((unit >= 0) & (unit <= 1)):  # the search's bounds hold here too
            return np.inf
        evaluation, why = evaluate_flights(arm, task, z[None], config.sample_time, config.free,
                                           config.torque_limits)
        if why[0]:
            return np.inf
        try:
            candidate = finish_plan(arm, task, config, "free", objective, evaluation, None,
                                    uncertainty, started, plan.search)
        except PlanningError:
            return np.inf
        variance = config.prediction.rms_error(arm, candidate, objective,
                                               config.torque_limits) ** 2
        if objective == "combined":
            variance += float(uncertainty.model_variance(arm, evaluation,
                                                         task.landing_height)[0])
        error = float(np.sqrt(variance))
        if error < best[0]:
            best[:] = [error, candidate]
        return error

    before = value(throw_of(plan))
    _, after, _ = refine_on_samples(throw_of(plan), value, config.free.prediction_evaluations)
    if not np.isfinite(after):  # no throw near the plan's that the planner can finish
        return plan
    chosen = best[1]
    refined = float(free_flight_values(arm, task, uncertainty, objective, chosen.evaluation,
                                       [chosen.expansion])[0])
    return replace(chosen, planning_time=time.perf_counter() - started,
                   search={**plan.search, "refined": refined, "prediction_start": before,
                           "prediction_refined": after, "prediction_evaluations": len(values)})


def finish_plan(arm: ArmModel, task: ThrowTask, config: PlannerConfig, mode: str,
                objective: str, chosen: ReleaseEvaluation, sweep: ReleaseEvaluation | None,
                uncertainty: Uncertainty, started: float, search: dict | None = None,
                source: str = "search", expansion: LandingExpansion | None = None) -> ThrowPlan:
    """The plan of a chosen throw: its follow-through, second order (given, or computed
    here) and uncertainty budget."""
    reason = servo_hold_reason(arm, chosen.motion.candidate(0)["theta"].T)
    if reason:
        raise PlanningError(reason)
    try:
        braking = follow_through(arm, chosen.motion, config.torque_limits,
                                 config.braking_time_range, task)
    except FollowThroughError as error:
        raise PlanningError(f"release x = {float(chosen.motion.release_x[0]):.4f}: "
                            f"{error}") from None
    reach = min(float(chosen.motion.release.time[0]), braking.duration)
    if DELAY_STDS_IN_REACH * uncertainty.release_delay_std > reach:
        raise PlanningError(
            f"uncertainty.release_delay_std {uncertainty.release_delay_std:g} s is too long "
            f"for this throw: {DELAY_STDS_IN_REACH} stds must fit between the start and the "
            f"release ({float(chosen.motion.release.time[0]):.3f} s) and in the "
            f"follow-through ({braking.duration:.3f} s; planner.braking_time_range)")
    if expansion is None:
        expansion = landing_expansion(arm, chosen, task.landing_height)
    budget = UncertaintyBudget.of(arm, chosen, uncertainty, braking, task.landing_height)
    return ThrowPlan(objective, chosen, sweep, uncertainty, time.perf_counter() - started,
                     Flight.of(mode, chosen, task, arm.gravity), expansion, budget, braking,
                     search, source)
