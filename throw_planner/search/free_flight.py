"""Free flight: the planner chooses the release point, the flight and the motion time.

The paper fixes the flight (one parabola through the target, eqs 55, 56) and searches
the release x along it. A free throw is z = (x_r, y_r, T, t_r): the release point
anywhere the end-effector reaches, the flight time T to the landing point (x_l, y_l)
(which fixes the release velocity, `free_release_state`) and the motion time t_r.
The search evaluates a coarse grid of z in batches, then refines the best few starts
under the constraints (torque limits, distance from singular configurations, release
speed): by Gauss-Newton where the ranking objective is the norm of residuals (I_init,
eq. 57), else by SLSQP; the last refine, of the full objective, by SLSQP. A refine
holds its start's number of time steps fixed, so that the objective changes
continuously with t_r. Where residuals give an objective's steep part, an SLSQP refine
steps in coordinates that their Gauss-Newton Hessian makes round (`_preconditioner`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.optimize import least_squares, minimize

from throw_planner.model.arm import ArmModel
from throw_planner.motion.ballistics import ReleaseState, ThrowTask, free_release_state
from throw_planner.motion.follow_through import (
    BRAKING_TIME_RANGE,
    FollowThroughError,
    follow_through,
)
from throw_planner.motion.limits import active_limits, reason_kind
from throw_planner.motion.trajectory import release_motion
from throw_planner.sensitivity.linearization import ReleaseEvaluation, evaluate_motion

Objective = Callable[[ReleaseEvaluation], np.ndarray]
"""Values to minimize per candidate (non-negative), +inf where infeasible: a cheap one
ranks the grid, a full one (e.g. with second-order terms) guides the refine."""
Residuals = Callable[[ReleaseEvaluation], np.ndarray]
"""Residuals (K, R) whose norm is the cheap objective, for a Gauss-Newton refine."""

COARSE_SAMPLE_TIME = 4e-3  # [s] of the grid search; the refine uses the planner's
COARSE_CHUNK = 120_000  # candidate samples per batch, to bound memory (~12 MB of motion);
# a batch over compiled.PARALLEL_SAMPLES runs on both cores
GRID_POSITIONS = (12, 8)  # release x, release y
GRID_TIMES = (7, 6)  # flight time, motion time
RELEASE_CLEARANCE = 0.02  # [m] the release stays this far above the landing height
FINITE_STEP = 1e-6  # forward-difference step in the refine's unit box
NEIGHBOURS = FINITE_STEP * np.eye(5, 4, -1)  # a point and its forward-difference points
UNIT_UPPER = 1.0 - FINITE_STEP  # a refine's bound in the unit box: room for the differences
REFINE_ITERATIONS = 100
LEAST_SQUARES_EVALUATIONS = 40  # a Gauss-Newton refine's cap; most converge in 5-30
STALL_EVALUATIONS, STALL_GAIN = 6, 0.01  # Gauss-Newton held up: its best squared norm
# lowered by less than STALL_GAIN in STALL_EVALUATIONS evaluations
REFINE_TOLERANCE = 1e-6  # SLSQP ftol, objective scaled to 1 at the start; 1e-9 gave the
# same plans to 6 digits (targets 3, 5, 7 m; 50 and 100 Nm) in up to 2.6 times the time
TORQUE_SLACK = 1e-6  # relative margin kept below a torque limit
# Margin kept inside the joint limits and above the floor [rad, fraction, m]: a refine on
# the coarse time step ends on an active limit, which the planner's finer step can cross.
LIMIT_SLACK = 1e-3
BRAKING_CHECKS = 40  # grid throws whose braking fails, passed over before the search gives up
CURVATURE_FLOOR = 1e-3  # a preconditioner's least curvature, of its largest


@dataclass(frozen=True)
class FreeFlightConfig:
    """Bounds of the free-flight search (parameters planner.free.*)."""

    motion_time_range: tuple[float, float] = (0.08, 0.6)  # t_r [s]
    flight_time_range: tuple[float, float] = (0.2, 2.0)  # T [s]
    max_release_speed: float = 15.0  # [m/s]
    singularity_margin: float = 0.1  # min |sin theta_2| along the motion
    refine_starts: int = 3
    prediction_evaluations: int = 0  # the last refine's plant predictions (0: none)
    # the follow-through's T_b range [s]: PlannerConfig sets its braking_time_range here, so
    # that a throw is chosen only if the arm can brake after it within the limits
    braking_time_range: tuple[float, float] = BRAKING_TIME_RANGE

    def __post_init__(self) -> None:
        for name in ("motion_time_range", "flight_time_range"):
            low, high = getattr(self, name)
            if not (np.isfinite(low) and np.isfinite(high) and 0 < low < high):
                raise ValueError(f"planner.free.{name} must be [min, max] with 0 < min < max, "
                                 f"got [{low}, {high}]")
        if not np.isfinite(self.max_release_speed) or self.max_release_speed <= 0:
            raise ValueError("planner.free.max_release_speed must be positive, "
                             f"got {self.max_release_speed}")
        if not 0 <= self.singularity_margin < 1:
            raise ValueError("planner.free.singularity_margin must be in [0, 1), "
                             f"got {self.singularity_margin}")
        if self.refine_starts < 1:
            raise ValueError(f"planner.free.refine_starts must be at least 1, "
                             f"got {self.refine_starts}")
        if self.prediction_evaluations < 0:
            raise ValueError("planner.free.prediction_evaluations must be non-negative, "
                             f"got {self.prediction_evaluations}")


@dataclass(frozen=True)
class FreeFlightSearch:
    """The chosen free throw and what the search went through."""

    evaluation: ReleaseEvaluation  # K = 1
    flight_time: float  # T [s]
    coarse_candidates: int
    coarse_feasible: int
    coarse_best: float  # refine objective of the grid's best throw, on the planner's grid
    refined: float  # objective of the chosen throw

    @property
    def refine_gain(self) -> float:
        """How many times the refine lowered the grid's best objective."""
        return self.coarse_best / self.refined if self.refined > 0 else np.inf


@dataclass(frozen=True)
class _Box:
    """z = (x_r, y_r, T, t_r) from the unit box: positions linear, times logarithmic."""

    low: np.ndarray
    high: np.ndarray

    def point(self, unit: np.ndarray) -> np.ndarray:
        z = self.low + (self.high - self.low) * unit
        z[..., 2:] = np.exp(z[..., 2:])
        return z

    def unit(self, z: np.ndarray) -> np.ndarray:
        logs = np.concatenate([z[..., :2], np.log(z[..., 2:])], axis=-1)
        return (logs - self.low) / (self.high - self.low)


def search_box(arm: ArmModel, task: ThrowTask, config: FreeFlightConfig) -> _Box:
    """Release points within the arm's reach, short of the target and above its height."""
    reach = float(np.sum(arm.lengths))
    base_x, base_y = arm.base_position
    x_high = min(base_x + reach, task.landing_x - RELEASE_CLEARANCE)
    y_low = max(base_y - reach, task.landing_height + RELEASE_CLEARANCE)
    if x_high <= base_x - reach or y_low >= base_y + reach:
        raise FreeFlightError(f"the target ({task.landing_x}, {task.landing_height}) leaves no "
                              f"release point within the arm's reach ({reach:g} m) that is "
                              "behind it and above it")
    (t_low, t_high), (m_low, m_high) = config.flight_time_range, config.motion_time_range
    return _Box(np.array([base_x - reach, y_low, np.log(t_low), np.log(m_low)]),
                np.array([x_high, base_y + reach, np.log(t_high), np.log(m_high)]))


def braking_reason(arm: ArmModel, task: ThrowTask, evaluation: ReleaseEvaluation,
                   torque_limits, config: FreeFlightConfig) -> str:
    """Why the arm cannot brake after throw 0 of an evaluation within the limits ('' if
    it can: `follow_through`)."""
    try:
        follow_through(arm, evaluation.motion, torque_limits, config.braking_time_range, task)
    except FollowThroughError as error:
        return str(error)
    return ""


def throw_braking_reason(arm: ArmModel, task: ThrowTask, z: np.ndarray, sample_time: float,
                         torque_limits, config: FreeFlightConfig) -> str:
    """`braking_reason` of a throw z (4,) on a time step."""
    evaluation, _ = evaluate_flights(arm, task, z[None], sample_time, config, torque_limits)
    return braking_reason(arm, task, evaluation, torque_limits, config)


def counted_reasons(reasons) -> str:
    """'n kind (e.g. detail)' of each kind of reason, most frequent first."""
    reasons, examples = list(reasons), {}
    for reason in reasons:
        examples.setdefault(reason_kind(reason), reason)
    counts = Counter(reason_kind(reason) for reason in reasons)
    return ", ".join(f"{n} {kind}" + (f" (e.g. {examples[kind][len(kind) + 2:]})"
                                       if examples[kind] != kind else "")
                     for kind, n in counts.most_common())


class FreeFlightError(ValueError):
    """No free throw reaches the target within the constraints; the message says why."""


def evaluate_flights(arm: ArmModel, task: ThrowTask, z: np.ndarray, sample_time: float,
                     config: FreeFlightConfig | None, torque_limits=None,
                     intervals: np.ndarray | None = None) -> tuple[ReleaseEvaluation, np.ndarray]:
    """Evaluate throws z (K, 4) and say why each is infeasible ('' if it is not).

    With a config, its singularity margin and release speed bound are checked; without
    one (and without torque limits) only a motion out of reach is infeasible.
    """
    release = free_release_state(task.landing_point, z[:, :2].T, z[:, 2], z[:, 3], arm.gravity)
    margin = config.singularity_margin if config else 0.0
    motion = release_motion(arm, task, release, sample_time, torque_limits, intervals, margin)
    reasons = np.array(motion.reason, dtype=object)
    if config:  # the speed first: it says what a target too far needs
        too_fast = speed_reasons(release, config)
        fast = too_fast != ""
        reasons[fast] = too_fast[fast]
    return evaluate_motion(arm, motion, task.landing_height), reasons


def speed_reasons(release: ReleaseState, config: FreeFlightConfig) -> np.ndarray:
    """Why each release (K,) is too fast ('' where it is not)."""
    reasons = np.full(release.time.shape, "", dtype=object)
    reasons[np.linalg.norm(release.velocity, axis=0) > config.max_release_speed] = (
        f"release speed over planner.free.max_release_speed ({config.max_release_speed:g} m/s)")
    return reasons


def coarse_grid(box: _Box) -> np.ndarray:
    """Throws z of the grid (K, 4), reachable release points only."""
    axes = [np.linspace(0.0, 1.0, n) for n in (*GRID_POSITIONS, *GRID_TIMES)]
    unit = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    z = box.point(unit)
    return z[np.hypot(z[:, 0], z[:, 1]) < box.high[1]]  # high[1] is the reach


def search_free_flight(arm: ArmModel, task: ThrowTask, sample_time: float, torque_limits,
                       config: FreeFlightConfig, objective: Objective,
                       refine_objective: Objective | None = None,
                       residuals: Residuals | None = None,
                       refine_residuals: Residuals | None = None) -> FreeFlightSearch:
    """The free throw to the task's landing point that minimizes the objective (the norm
    of `residuals` if given: then the first refines are Gauss-Newton ones); the last
    refine, of `refine_objective`, preconditioned by `refine_residuals` if given
    (residuals whose squared norm is its first order)."""
    if not any(limit > 0 for limit in torque_limits):
        raise FreeFlightError("free flight needs planner.torque_limits: with no limit the "
                              "fastest throw is always better, so the search has no optimum")
    box = search_box(arm, task, config)
    grid = coarse_grid(box)
    values = np.full(len(grid), np.inf)
    reasons = speed_reasons(free_release_state(task.landing_point, grid[:, :2].T, grid[:, 2],
                                               grid[:, 3], arm.gravity), config)
    coarse_step = max(sample_time, COARSE_SAMPLE_TIME)
    order = np.argsort(grid[:, 3])  # similar motion times share a batch's slot count
    order = order[reasons[order] == ""]  # a motion only for a release not too fast
    per_chunk = max(1, COARSE_CHUNK // int(np.ceil(config.motion_time_range[1] / coarse_step)))
    for chunk in np.array_split(order, int(np.ceil(len(order) / per_chunk))) if len(order) else ():
        evaluation, why = evaluate_flights(arm, task, grid[chunk], coarse_step, config,
                                           torque_limits)
        values[chunk] = np.where(why == "", objective(evaluation), np.inf)
        reasons[chunk] = why
    feasible = np.isfinite(values)
    if not np.any(feasible):
        raise FreeFlightError(
            f"no free throw reaches ({task.landing_x}, {task.landing_height}) within the "
            f"constraints; of {len(grid)} grid throws: {counted_reasons(reasons)}")
    starts, fault = _distinct_best(grid, values, box, config.refine_starts, partial(
        throw_braking_reason, arm, task, sample_time=coarse_step, torque_limits=torque_limits,
        config=config))
    if not starts:
        raise FreeFlightError(f"no grid throw near the best that reaches ({task.landing_x}, "
                              f"{task.landing_height}) lets the arm brake: {fault}")
    # The cheap objective from every start; on the grid's coarse time step when a full
    # refine on the planner's follows (a quarter of the samples for the same throws).
    first_step = sample_time if refine_objective is None else coarse_step
    results = [_least_squares_refine(arm, task, z, first_step, torque_limits, config,
                                     objective, residuals, box) if residuals else
               _refine(arm, task, z, first_step, torque_limits, config, objective, box,
                       ahead=True) for z in starts]
    full = refine_objective or objective
    ranked = []  # by the full objective, on the planner's time step
    for cheap, z, _, _ in results:
        evaluation, why = evaluate_flights(arm, task, z[None], sample_time, config,
                                           torque_limits)
        usable = why[0] == "" and not braking_reason(arm, task, evaluation, torque_limits,
                                                      config)
        value = float(full(evaluation)[0]) if np.isfinite(cheap) and usable else np.inf
        ranked.append((value, cheap, z, evaluation))
    value, cheap, z, evaluation = min(ranked, key=lambda result: result[:2])
    if not np.isfinite(cheap):
        raise FreeFlightError("the refine found no feasible throw from the grid's best starts")
    coarse_best = float(full(_on_grid(arm, task, starts[0], sample_time))[0])
    if refine_objective is not None:  # then the full objective from the best of them
        value, z, evaluation, _ = _refine(arm, task, z, sample_time, torque_limits, config,
                                          refine_objective, box,
                                          precondition=refine_residuals)
        if not np.isfinite(value):
            raise FreeFlightError("the refine found no feasible throw on the planner's time "
                                  f"step ({sample_time} s) near the grid's best starts")
    return FreeFlightSearch(evaluation, float(z[2]), len(grid), int(np.sum(feasible)),
                            coarse_best, float(value))


def refine_throw(arm: ArmModel, task: ThrowTask, start: np.ndarray, sample_time: float,
                 torque_limits, config: FreeFlightConfig, objective: Objective,
                 residuals: Residuals | None = None
                 ) -> tuple[float, np.ndarray, ReleaseEvaluation]:
    """One local refine from a throw z (4,): (objective, z, evaluation) of the better
    feasible of the result and the start (objective inf if neither is); preconditioned
    by `residuals` (of the objective's first order) if given."""
    value, z, evaluation, _ = _refine(arm, task, start, sample_time, torque_limits, config,
                                      objective, search_box(arm, task, config),
                                      precondition=residuals)
    return value, z, evaluation


def _on_grid(arm: ArmModel, task: ThrowTask, z: np.ndarray,
             sample_time: float) -> ReleaseEvaluation:
    return evaluate_flights(arm, task, z[None], sample_time, None)[0]


def _distinct_best(grid: np.ndarray, values: np.ndarray, box: _Box, count: int,
                   accept: Callable[[np.ndarray], str]) -> tuple[list, str]:
    """The best grid throws that `accept` finds no fault with ('' for none), skipping
    neighbours of one already taken, and the first fault found (at most BRAKING_CHECKS
    faulty throws are passed over)."""
    taken: list[np.ndarray] = []
    unit = box.unit(grid)
    spacing = 1.0 / (np.array([*GRID_POSITIONS, *GRID_TIMES]) - 1)
    faults: list[str] = []
    for k in np.argsort(values):
        if not np.isfinite(values[k]) or len(taken) == count or len(faults) == BRAKING_CHECKS:
            break
        if all(np.any(np.abs(unit[k] - box.unit(z)) > 1.5 * spacing) for z in taken):
            fault = accept(grid[k])
            if fault:
                faults.append(fault)
            else:
                taken.append(grid[k])
    return taken, faults[0] if faults else ""


@dataclass(frozen=True)
class _Refinement:
    """The throws of one refine: points of the unit box, flown with the start's number of
    time steps, and their constraints."""

    arm: ArmModel
    task: ThrowTask
    box: _Box
    sample_time: float
    torque_limits: np.ndarray
    config: FreeFlightConfig
    intervals: np.ndarray  # (1,) the start's time steps

    @classmethod
    def of(cls, arm: ArmModel, task: ThrowTask, box: _Box, start: np.ndarray,
           sample_time: float, torque_limits, config: FreeFlightConfig) -> _Refinement:
        return cls(arm, task, box, sample_time, np.asarray(torque_limits, dtype=float), config,
                   np.array([max(2, int(np.rint(start[3] / sample_time)))]))

    def measure(self, units: np.ndarray,
                of: Callable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """of(evaluation) and the constraints (K, C; >= 0 where feasible) of units (K, 4),
        and where either is not finite (K,)."""
        evaluation, _ = evaluate_flights(self.arm, self.task, self.box.point(units),
                                         self.sample_time, None, None,
                                         np.repeat(self.intervals, len(units)))
        motion = evaluation.motion
        values = of(evaluation)
        limited = self.torque_limits > 0
        speed = np.linalg.norm(motion.release.velocity, axis=0)
        constraints = np.column_stack([
            1.0 - TORQUE_SLACK - motion.peak_torque[:, limited] / self.torque_limits[limited],
            motion.elbow_clearance - self.config.singularity_margin**2,
            1.0 - speed / self.config.max_release_speed,
            motion.limit_margins[:, active_limits(self.arm, self.task)] - LIMIT_SLACK])
        finite = np.isfinite(values).reshape(len(units), -1)
        bad = ~np.all(finite, axis=1) | ~np.all(np.isfinite(constraints), axis=1)
        return values, constraints, bad

    def evaluate(self, z: np.ndarray) -> ReleaseEvaluation:
        return evaluate_flights(self.arm, self.task, z[None], self.sample_time, None, None,
                                self.intervals)[0]

    def best(self, throws: list[np.ndarray],
             objective: Objective) -> tuple[float, np.ndarray, ReleaseEvaluation]:
        """(objective, z, evaluation) of the best feasible of throws z (4,), the first of
        equals, the constraints checked as the planner does; the last throw with objective
        inf if none is feasible."""
        ranked = []
        for z in throws:
            evaluation, why = evaluate_flights(self.arm, self.task, z[None], self.sample_time,
                                               self.config, self.torque_limits, self.intervals)
            feasible = why[0] == "" and not braking_reason(self.arm, self.task, evaluation,
                                                           self.torque_limits, self.config)
            ranked.append((float(objective(evaluation)[0]) if feasible else np.inf, z,
                           evaluation))
        feasible = [throw for throw in ranked if np.isfinite(throw[0])]
        return min(feasible, key=lambda throw: throw[0]) if feasible else ranked[-1]


def _refine(arm: ArmModel, task: ThrowTask, start: np.ndarray, sample_time: float,
            torque_limits, config: FreeFlightConfig, objective: Objective, box: _Box,
            ahead: bool = False, precondition: Residuals | None = None
            ) -> tuple[float, np.ndarray, ReleaseEvaluation, float]:
    """SLSQP from one start in the unit box: (objective, z, evaluation) of the best
    feasible of the result and the start (inf if neither is), and the start's objective;
    `ahead` evaluates each point's forward differences with it (see below);
    `precondition`, residuals whose squared norm is the objective's first order, has it
    step in the coordinates of `_preconditioner`."""
    refinement = _Refinement.of(arm, task, box, start, sample_time, torque_limits, config)

    def measured(units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scaled objective (K,) and constraints (K, C; >= 0 where feasible) of units."""
        value, constraints, bad = refinement.measure(units, objective)
        constraints[bad] = -1.0
        return np.where(bad, 1e6, value / scale) ** 2, constraints

    # SLSQP asks for values at its line search's points and for gradients only where it
    # steps: a point's forward-difference points are evaluated when its gradient is asked,
    # or, `ahead`, in one batch with the point (one call instead of two where it steps,
    # four throws more where it does not: for an objective much cheaper than a call).
    points: dict[str, tuple[bytes, tuple[np.ndarray, np.ndarray]]] = {}

    def once(kind: str, unit: np.ndarray, of: Callable) -> tuple[np.ndarray, np.ndarray]:
        key = unit.tobytes()
        if kind not in points or points[kind][0] != key:
            points[kind] = key, of(unit)
        return points[kind][1]

    def differences(value: np.ndarray, constraints: np.ndarray, base_value: np.ndarray,
                    base_constraints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward-difference gradients (4,) of the objective and (C, 4) of the constraints."""
        return ((value - base_value) / FINITE_STEP,
                ((constraints - base_constraints) / FINITE_STEP).T)

    def at(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not ahead:
            return once("at", unit, lambda u: tuple(m[0] for m in measured(u[None])))

        def with_neighbours(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            value, constraints = measured(u + NEIGHBOURS)
            points["slopes"] = u.tobytes(), differences(value[1:], constraints[1:], value[0],
                                                        constraints[0])
            return value[0], constraints[0]
        return once("at", unit, with_neighbours)

    def slopes(unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        def of(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            value, constraints = measured(u + NEIGHBOURS[1:])
            return differences(value, constraints, *at(u))
        return once("slopes", unit, of)

    scale = float(objective(refinement.evaluate(start))[0])
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    unit = np.clip(box.unit(start), 0.0, UNIT_UPPER)
    axes = None if precondition is None else _preconditioner(refinement, unit, precondition,
                                                             scale)
    options = {"maxiter": REFINE_ITERATIONS, "ftol": REFINE_TOLERANCE}
    if axes is None:
        reached = minimize(
            lambda u: at(u)[0], unit, jac=lambda u: slopes(u)[0], method="SLSQP",
            bounds=[(0.0, UNIT_UPPER)] * 4, options=options,
            constraints=[{"type": "ineq", "fun": lambda u: at(u)[1],
                          "jac": lambda u: slopes(u)[1]}]).x
    else:  # u = unit + axes w; the unit box's bounds are linear constraints in w
        def point(w: np.ndarray) -> np.ndarray:
            return unit + axes @ w

        result = minimize(
            lambda w: at(point(w))[0], np.zeros(4), jac=lambda w: slopes(point(w))[0] @ axes,
            method="SLSQP", options=options, constraints=[
                {"type": "ineq", "fun": lambda w: at(point(w))[1],
                 "jac": lambda w: slopes(point(w))[1] @ axes},
                {"type": "ineq", "jac": lambda w: np.vstack([axes, -axes]),
                 "fun": lambda w: np.concatenate([point(w), UNIT_UPPER - point(w)])}])
        reached = np.clip(point(result.x), 0.0, UNIT_UPPER)
    return (*refinement.best([box.point(reached.copy()), start], objective), scale)


def _preconditioner(refinement: _Refinement, unit: np.ndarray, residuals: Residuals,
                    scale: float) -> np.ndarray | None:
    """Axes A (4, 4) of coordinates w, u = unit + A w, in which the Gauss-Newton Hessian at
    unit of a refine's scaled objective, (|r| / scale)^2 for r the residuals of its first
    order, is the identity; curvatures under CURVATURE_FLOOR of the largest are raised to
    it (the residuals leave flat the directions along which only the second order
    curves). None where the residuals are not finite.

    Near a free throw's optimum the objective is a narrow valley: at 5 m its Hessian's
    curvatures span 44 to 7.9e4, and I_init's residuals give the two largest to 0.5%.
    From the identity, SLSQP's first steps left the constraints and its line searches
    backtracked from the penalty: 29 values for 18 iterations there, 16 for 15 here."""
    values, _, bad = refinement.measure(unit + NEIGHBOURS, residuals)
    if np.any(bad):
        return None
    jacobian = _jacobian(values.reshape(len(NEIGHBOURS), -1))
    curvatures, axes = np.linalg.eigh(2.0 * jacobian.T @ jacobian / scale**2)
    if not curvatures[-1] > 0:
        return None
    return axes / np.sqrt(np.maximum(curvatures, CURVATURE_FLOOR * curvatures[-1]))


def _jacobian(values: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian (R, 4) of residuals at a point and its NEIGHBOURS (5, R)."""
    return ((values[1:] - values[0]) / FINITE_STEP).T


class _StalledError(Exception):
    """A Gauss-Newton refine made no progress for STALL_EVALUATIONS evaluations."""


class _Progress:
    """The best point of a Gauss-Newton refine so far; raises _StalledError when its squared
    norm has not fallen by STALL_GAIN in STALL_EVALUATIONS evaluations. Held up at a
    constraint, dogbox's steps end on infeasible throws or shrink: at 7 m one start's
    squared norm stayed at 8.1e-2 of its start from its 16th evaluation to its 40th."""

    def __init__(self) -> None:
        self.unit, self.cost = None, np.inf
        self.mark, self.idle = np.inf, 0  # the last cost that was progress, evaluations since

    def record(self, unit: np.ndarray, cost: float) -> None:
        if cost < self.cost:
            self.unit, self.cost = unit.copy(), cost
        if cost < (1.0 - STALL_GAIN) * self.mark:
            self.mark, self.idle = cost, 0
            return
        self.idle += 1
        if self.idle >= STALL_EVALUATIONS:
            raise _StalledError


def _least_squares_refine(arm: ArmModel, task: ThrowTask, start: np.ndarray,
                          sample_time: float, torque_limits, config: FreeFlightConfig,
                          objective: Objective, residuals: Residuals,
                          box: _Box) -> tuple[float, np.ndarray, ReleaseEvaluation, float]:
    """`_refine` by Gauss-Newton on residuals whose norm is the objective (scipy's
    least_squares, dogbox, in the unit box). I_init vanishes on a curve of z, a minimum
    whose Hessian is singular: SLSQP's BFGS converges to it linearly (66-71 iterations at
    5 m), Gauss-Newton quadratically. An infeasible throw's residuals are inf, which
    shortens the step: the cheap optima lie inside the constraints. SLSQP takes over
    from a start outside them, and where a constraint held the steps up short of the
    minimum (the scaled squared norm over REFINE_TOLERANCE)."""
    refinement = _Refinement.of(arm, task, box, start, sample_time, torque_limits, config)
    scale = float(objective(refinement.evaluate(start))[0])
    if not np.isfinite(scale) or scale <= 0:
        return (*refinement.best([start], objective), scale)
    points: dict[bytes, tuple[np.ndarray, bool]] = {}

    def measured(unit: np.ndarray) -> tuple[np.ndarray, bool]:
        """Scaled residuals of the point and its neighbours (5, R), and its feasibility:
        each accepted point's Jacobian is asked next, so they are evaluated in one batch."""
        key = unit.tobytes()
        if key not in points:
            values, constraints, bad = refinement.measure(unit + NEIGHBOURS, residuals)
            points.clear()
            points[key] = (values.reshape(5, -1) / scale,
                           bool(not bad[0] and np.all(constraints[0] >= 0)))
        return points[key]

    best = _Progress()

    def values(unit: np.ndarray) -> np.ndarray:
        residual, feasible = measured(unit)
        if not feasible:
            residual = np.full(residual.shape, np.inf)
        best.record(unit, float(residual[0] @ residual[0]))
        return residual[0]

    def jacobian(unit: np.ndarray) -> np.ndarray:
        residual, _ = measured(unit)
        slopes = _jacobian(residual)
        if not np.all(np.isfinite(slopes)):  # a neighbour out of reach: at a constraint
            raise _StalledError
        return slopes

    unit = np.clip(box.unit(start), 0.0, UNIT_UPPER)
    if not np.all(np.isfinite(values(unit))):  # SLSQP can start outside the constraints
        return _refine(arm, task, start, sample_time, torque_limits, config, objective, box,
                       ahead=True)
    try:
        result = least_squares(values, unit, jac=jacobian, bounds=(0.0, UNIT_UPPER),
                               method="dogbox", x_scale=1.0,
                               max_nfev=LEAST_SQUARES_EVALUATIONS)
        reached, held = box.point(result.x.copy()), 2.0 * result.cost > REFINE_TOLERANCE
    except _StalledError:
        reached, held = box.point(best.unit.copy()), True
    if held:  # held up at a constraint: SLSQP follows it
        value, z, evaluation, _ = _refine(arm, task, reached, sample_time, torque_limits,
                                          config, objective, box, ahead=True,
                                          precondition=residuals)
        return value, z, evaluation, scale
    return (*refinement.best([reached, start], objective), scale)
