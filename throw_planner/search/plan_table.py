"""The plan table: robust free throws over a range of targets, for plans in milliseconds.

A cold free-flight plan searches a grid and refines (about a second). Its throw
z = (x_r, y_r, T, t_r) changes smoothly with the target, so a table of cold plans at
targets a step apart holds good starts for any target between them: the interpolation of
the two neighbours' throws is the plan when it keeps what they promise (the
interpolation of their objectives) within `REFINE_SHORTFALL` and brakes in time; else
the neighbours' own throws are evaluated at the new target too, and one local refine
starts from the best of the three when that still falls short.

The cold search is local, and a neighbour's optimum is often a better start than the
grid: a new table is polished (`polish_table`), each entry refined from its neighbours'
throws where that lowers its objective (at 100 Nm, `combined`, 1.5-8 m: 5 m from 28.2 to
16.9 mm, 8 m from 59.0 to 27.5 mm; a table is then only ever better than cold plans).
Where two neighbours' optima lie on different branches, no interpolation carries over
and every request between them would refine (tens of times a table plan's time); at a
torque limit's edge a few
narrow pockets would. So a new table is split (`split_table`): its intervals are probed
at their midpoints down to 1/2**SPLIT_DEPTH of a step, and a probe that would refine
becomes an entry with its refined plan (down to SPLIT_WIDTH at a branch's switch).
With the plant's prediction (`PlannerConfig.prediction`), the polished entries are refined
on it (`predict_table`) before the split, and so is a request's plan that refines; the
entries' values stay their expansion's, which the interpolation's promise compares.

A table is valid for one set of parameters: `table_key` hashes every one that changes a
plan (arm, task but its landing x, planner, uncertainty, the table's range) and the
method's source code. A table file carries its key and a checksum of its entries, and
`PlanTable.load` trusts neither a file of other parameters nor a damaged one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from throw_planner.model.arm import ArmModel
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.motion.follow_through import FollowThroughError, follow_through
from throw_planner.search.free_flight import evaluate_flights, refine_throw
from throw_planner.search.planner import (
    PlannerConfig,
    PlanningError,
    ThrowPlan,
    finish_plan,
    free_flight_objective,
    free_flight_residuals,
    free_flight_values,
    plan_throw,
    refine_by_prediction,
    throw_of,
)
from throw_planner.sensitivity.linearization import ReleaseEvaluation
from throw_planner.sensitivity.second_order import landing_expansions
from throw_planner.sensitivity.uncertainty import Uncertainty

FORMAT = 1  # of the table file; a new format is a new key
REFINE_SHORTFALL = 0.01  # relative: a start this much worse than the neighbours' promise
# is refined (the neighbours' interpolated throw was within 1e-4 of a cold plan between
# entries 0.5 m apart at 5 m; a larger shortfall means the optimum changed branch between
# them, or a torque limit cut the interpolated throw). 1%: the table's promise to a request


THROW_FIELDS = ("release_x", "release_y", "flight_time", "release_time")  # z [m, m, s, s]


POLISH_SWEEPS = 3  # of the neighbours' refines over a new table
POLISH_GAIN = 1e-3  # relative: a smaller improvement of an entry is not taken
SPLIT_DEPTH = 4  # `split_table` probes every k / 2**SPLIT_DEPTH between a new table's entries
SPLIT_WIDTH = 1e-3  # [m] and splits further only where a probe refined, down to this width


class CorruptTableError(ValueError):
    """A table file that cannot be trusted: unreadable, damaged or of other parameters."""


@dataclass(frozen=True)
class TableRange:
    """The targets of a plan table (parameters planner.table.*): x_l from low to high."""

    landing_x_range: tuple[float, float] = (3.0, 7.0)  # [m]
    step: float = 0.25  # [m]
    split: bool = True  # entries added where a request would refine (`split_table`)

    def __post_init__(self) -> None:
        low, high = self.landing_x_range
        if not (np.isfinite(low) and np.isfinite(high) and low <= high):
            raise ValueError("planner.table.landing_x_range must be [min, max] with "
                             f"min <= max, got [{low}, {high}]")
        if not (np.isfinite(self.step) and self.step > 0):
            raise ValueError(f"planner.table.step must be positive, got {self.step}")

    @property
    def targets(self) -> np.ndarray:
        """The table's landing x, low first, high included when the step divides the range."""
        low, high = self.landing_x_range
        count = int(np.floor((high - low) / self.step + 1e-9)) + 1
        return low + self.step * np.arange(count)


@cache
def method_digest() -> str:
    """A hash of the method's source (throw_planner): a changed planner changes plans."""
    return source_digest(Path(__file__).parents[1])


def source_digest(package: Path) -> str:
    """A hash of a package's Python source, its files' paths and contents."""
    digest = hashlib.sha256()
    for source in sorted(package.rglob("*.py")):
        digest.update(source.relative_to(package).as_posix().encode() + b"\0"
                      + source.read_bytes())
    return digest.hexdigest()


def _plain(value):
    """Dataclasses, tuples and arrays as JSON values, floats exact (repr round-trips)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.init}
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


def table_key(arm: ArmModel, task: ThrowTask, planner: PlannerConfig,
              uncertainty: Uncertainty, table_range: TableRange) -> str:
    """The hash of everything that changes the table's plans (not the task's landing x)."""
    parameters = {"format": FORMAT, "method": method_digest(), "arm": _plain(arm),
                  "task": _plain(dataclasses.replace(task, landing_x=0.0)),
                  "planner": _plain(planner), "uncertainty": _plain(uncertainty),
                  "table": _plain(table_range)}
    text = json.dumps(parameters, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class PlanTable:
    """Cold free-flight plans at the targets of a range, as their throws and objectives."""

    key: str
    objective: str
    landing_height: float  # y_l of every target [m]
    landing_x: np.ndarray  # (N,) targets [m]
    throws: np.ndarray  # (N, 4) z of each target's plan; NaN where there is none
    intervals: np.ndarray  # (N,) its time steps to the release (0 where there is none)
    values: np.ndarray  # (N,) the plans' objective [m]; inf where there is none
    reasons: tuple[str, ...]  # why a target has no plan ('' where it has one)
    planning_times: np.ndarray  # (N,) of each cold plan [s]
    build_time: float  # [s]

    def covers(self, landing_x: float) -> bool:
        return bool(self.landing_x[0] <= landing_x <= self.landing_x[-1])

    def starts(self, landing_x: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Throws to start from (M, 4) for a covered target with their time steps to the
        release (M,), and the objective their entries promise there (interpolated; inf if
        an entry has no plan). At an entry: its own throw."""
        same = np.flatnonzero(np.isclose(self.landing_x, landing_x, rtol=0.0, atol=1e-12))
        if len(same):
            k = same[0]
            return self.throws[[k]], self.intervals[[k]], float(self.values[k])
        high = int(np.searchsorted(self.landing_x, landing_x))
        low = high - 1
        weight = (landing_x - self.landing_x[low]) / (self.landing_x[high] - self.landing_x[low])

        def between(values: np.ndarray) -> np.ndarray:
            return (1 - weight) * values[low] + weight * values[high]

        starts = np.vstack([between(self.throws), self.throws[low], self.throws[high]])
        intervals = np.array([np.rint(between(self.intervals)), self.intervals[low],
                              self.intervals[high]], dtype=int)
        usable = np.all(np.isfinite(starts), axis=1)
        return starts[usable], intervals[usable], float(between(self.values))

    def rows(self) -> list[dict]:
        """One row per target (the CLI's JSON)."""
        rows = []
        for x, z, value, why, seconds in zip(self.landing_x, self.throws, self.values,
                                             self.reasons, self.planning_times, strict=True):
            row = {"landing_x": float(x)}
            if why:
                row["reason"] = why
            else:
                row.update(zip(THROW_FIELDS, z.tolist(), strict=True), objective=float(value))
            row["planning_time"] = float(seconds)
            rows.append(row)
        return rows

    def to_json(self) -> str:
        entries = {"landing_x": self.landing_x.tolist(),
                   "throws": np.where(np.isfinite(self.throws), self.throws, 0.0).tolist(),
                   "intervals": self.intervals.tolist(),
                   "values": np.where(np.isfinite(self.values), self.values, -1.0).tolist(),
                   "reasons": list(self.reasons),
                   "planning_times": self.planning_times.tolist()}
        return json.dumps({"format": FORMAT, "key": self.key, "objective": self.objective,
                           "landing_height": self.landing_height, "build_time": self.build_time,
                           "entries": entries, "checksum": _checksum(entries)}, indent=1)

    @classmethod
    def from_json(cls, text: str, key: str | None) -> PlanTable:
        """The table in text if it is whole and of the parameters `key` (None: of any);
        else CorruptTableError."""
        try:
            data = json.loads(text)
            entries = data["entries"]
            if data["format"] != FORMAT:
                raise CorruptTableError(f"format {data['format']}, this planner reads {FORMAT}")
            if key is not None and data["key"] != key:
                raise CorruptTableError("built for other parameters (key "
                                        f"{str(data['key'])[:16]}, these are {key[:16]})")
            if data["checksum"] != _checksum(entries):
                raise CorruptTableError("its entries do not match their checksum")
            landing_x = np.array(entries["landing_x"], dtype=float)
            throws = np.array(entries["throws"], dtype=float).reshape(len(landing_x), 4)
            intervals = np.array(entries["intervals"], dtype=int).reshape(len(landing_x))
            values = np.array(entries["values"], dtype=float).reshape(len(landing_x))
            reasons = tuple(str(why) for why in entries["reasons"])
            times = np.array(entries["planning_times"], dtype=float).reshape(len(landing_x))
            planned = np.array([not why for why in reasons], dtype=bool)
            table = cls(str(data["key"]), str(data["objective"]),
                        float(data["landing_height"]), landing_x,
                        np.where(planned[:, None], throws, np.nan), intervals,
                        np.where(planned, values, np.inf), reasons, times,
                        float(data["build_time"]))
        except CorruptTableError:
            raise
        except (ValueError, KeyError, TypeError, IndexError, AttributeError) as error:
            raise CorruptTableError(f"unreadable ({type(error).__name__}: {error})") from None
        if len(reasons) != len(landing_x) or len(landing_x) == 0 or np.any(
                np.diff(landing_x) <= 0):
            raise CorruptTableError("its targets are not a range")
        return table

    def save(self, path: Path) -> None:
        """Write the file whole or not at all (a temporary file renamed over it)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        try:
            with os.fdopen(handle, "w") as stream:
                stream.write(self.to_json())
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: Path, key: str | None) -> PlanTable:
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as error:
            raise CorruptTableError(f"unreadable ({error})") from None
        return cls.from_json(text, key)


def _checksum(entries: dict) -> str:
    return hashlib.sha256(json.dumps(entries, sort_keys=True).encode()).hexdigest()


class BuildStoppedError(RuntimeError):
    """The build was asked to stop before its last target."""


def build_plan_table(arm: ArmModel, task: ThrowTask, planner: PlannerConfig,
                     uncertainty: Uncertainty, table_range: TableRange,
                     stop: Callable[[], bool] = lambda: False,
                     progress: Callable[[int, int], None] = lambda done, total: None
                     ) -> PlanTable:
    """Cold free-flight plans at the range's targets (task's landing height, planner's
    objective), then polished (`polish_table`), refined on the planner's prediction if it
    has one (`predict_table`) and, if the range says so, split (`split_table`); `stop` is
    asked before each target (BuildStoppedError)."""
    started = time.perf_counter()
    cold = dataclasses.replace(planner, prediction=None)
    targets = table_range.targets
    throws, values = np.full((len(targets), 4), np.nan), np.full(len(targets), np.inf)
    intervals = np.zeros(len(targets), dtype=int)
    reasons, times = [""] * len(targets), np.zeros(len(targets))
    for k, landing_x in enumerate(targets):
        if stop():
            raise BuildStoppedError(f"stopped after {k} of {len(targets)} targets")
        try:
            plan = plan_throw(arm, task.aimed_at(float(landing_x)), cold, uncertainty,
                              flight="free")
            throws[k], values[k] = throw_of(plan), plan.search["refined"]
            intervals[k] = _intervals(plan.evaluation)
            times[k] = plan.planning_time
        except PlanningError as error:
            reasons[k] = str(error)
        progress(k + 1, len(targets))
    table = PlanTable(table_key(arm, task, planner, uncertainty, table_range),
                      planner.objective, task.landing_height, targets, throws, intervals,
                      values, tuple(reasons), times, 0.0)
    table = polish_table(table, arm, task, planner, uncertainty, stop)
    if planner.prediction is not None and planner.free.prediction_evaluations > 0:
        table = predict_table(table, arm, task, planner, uncertainty, stop)
    if table_range.split:
        table = split_table(table, arm, task, planner, uncertainty, stop)
    return dataclasses.replace(table, build_time=time.perf_counter() - started)


def brakes(arm: ArmModel, evaluation: ReleaseEvaluation, planner: PlannerConfig) -> bool:
    """Whether the throw's follow-through brakes the arm to rest within the limits (the
    search's constraints do not cover it; `finish_plan` refuses a throw that cannot)."""
    try:
        follow_through(arm, evaluation.motion, planner.torque_limits,
                       planner.braking_time_range)
    except FollowThroughError:
        return False
    return True


def _intervals(evaluation: ReleaseEvaluation) -> int:
    motion = evaluation.motion
    return int(np.rint(motion.release.time[0] / motion.time_step[0]))


def polish_table(table: PlanTable, arm: ArmModel, task: ThrowTask, planner: PlannerConfig,
                 uncertainty: Uncertainty, stop: Callable[[], bool]) -> PlanTable:
    """Each entry refined from its neighbours' throws where that lowers its objective (a
    cold search is local: the neighbours' optima are often better starts), until no
    entry improves or after POLISH_SWEEPS sweeps; the time goes to the entry's plan."""
    throws, values = table.throws.copy(), table.values.copy()
    intervals, times, reasons = table.intervals.copy(), table.planning_times.copy(), list(
        table.reasons)
    versions = np.zeros(len(throws), dtype=int)  # how often an entry's throw changed
    tried: dict[tuple[int, int], int] = {}  # (entry, neighbour): neighbour's version tried
    residuals = free_flight_residuals(uncertainty, table.objective)
    for _ in range(POLISH_SWEEPS):
        improved = False
        for k in range(len(throws)):
            target = task.aimed_at(float(table.landing_x[k]))
            objective = free_flight_objective(arm, target, uncertainty, table.objective)
            for j in (k - 1, k + 1):
                if not (0 <= j < len(throws)) or reasons[j] or tried.get((k, j)) == versions[j]:
                    continue
                if stop():
                    raise BuildStoppedError("stopped while polishing the table")
                tried[k, j] = versions[j]
                started = time.perf_counter()
                value, z, evaluation = refine_throw(arm, target, throws[j], planner.sample_time,
                                                    planner.torque_limits, planner.free,
                                                    objective, residuals)
                times[k] += time.perf_counter() - started
                if value < values[k] * (1 - POLISH_GAIN) and brakes(arm, evaluation, planner):
                    throws[k], values[k], intervals[k] = z, value, _intervals(evaluation)
                    reasons[k], versions[k], improved = "", versions[k] + 1, True
        if not improved:
            break
    return dataclasses.replace(table, throws=throws, values=values, intervals=intervals,
                               reasons=tuple(reasons), planning_times=times)


def predict_table(table: PlanTable, arm: ArmModel, task: ThrowTask, planner: PlannerConfig,
                  uncertainty: Uncertainty, stop: Callable[[], bool]) -> PlanTable:
    """Each entry refined on the planner's prediction (`refine_by_prediction`); the
    time goes to the entry's plan."""
    throws, values = table.throws.copy(), table.values.copy()
    intervals, times = table.intervals.copy(), table.planning_times.copy()
    for k in np.flatnonzero([not why for why in table.reasons]):
        if stop():
            raise BuildStoppedError("stopped while refining the table on the prediction")
        started = time.perf_counter()
        target = task.aimed_at(float(table.landing_x[k]))
        evaluation, _ = evaluate_flights(arm, target, throws[k][None], planner.sample_time,
                                         planner.free, planner.torque_limits, intervals[k:k + 1])
        try:
            entry = finish_plan(arm, target, planner, "free", table.objective, evaluation,
                                None, uncertainty, started, {"refined": float(values[k])})
        except PlanningError:  # requests there refine, and say why if they cannot
            continue
        plan = refine_by_prediction(arm, target, planner, entry, started)
        throws[k], values[k] = throw_of(plan), plan.search["refined"]
        intervals[k] = _intervals(plan.evaluation)
        times[k] += plan.planning_time
    return dataclasses.replace(table, throws=throws, values=values, intervals=intervals,
                               planning_times=times)


def split_table(table: PlanTable, arm: ArmModel, task: ThrowTask, planner: PlannerConfig,
                uncertainty: Uncertainty, stop: Callable[[], bool]) -> PlanTable:
    """Entries added between neighbours whose throws do not carry over. Each interval's
    midpoint is probed, coarse intervals first: where a request would refine, its refined
    plan becomes an entry. Halves are probed in turn down to 1/2**SPLIT_DEPTH of the
    first intervals (a torque limit's narrow pockets), and below that only where the
    midpoint refined, down to SPLIT_WIDTH (a branch's switch)."""
    planned = [not why for why in table.reasons]
    pending = deque((table.landing_x[k], table.landing_x[k + 1], 1)
                    for k in range(len(planned) - 1) if planned[k] and planned[k + 1])
    while pending:
        low, high, level = pending.popleft()
        if stop():
            raise BuildStoppedError("stopped while splitting the table")
        middle = 0.5 * float(low + high)
        started = time.perf_counter()
        try:
            plan = plan_from_table(table, arm, task.aimed_at(middle), planner, uncertainty)
        except PlanningError:  # nothing to add: a request there says why
            continue
        refined = plan.search["table_refine"]
        if refined:
            entry = int(np.searchsorted(table.landing_x, middle))
            table = dataclasses.replace(
                table, landing_x=np.insert(table.landing_x, entry, middle),
                throws=np.insert(table.throws, entry, throw_of(plan), axis=0),
                intervals=np.insert(table.intervals, entry, _intervals(plan.evaluation)),
                values=np.insert(table.values, entry, plan.search["refined"]),
                reasons=(*table.reasons[:entry], "", *table.reasons[entry:]),
                planning_times=np.insert(table.planning_times, entry,
                                         time.perf_counter() - started))
        if level < SPLIT_DEPTH or (refined and middle - low > SPLIT_WIDTH):
            pending.extend([(low, middle, level + 1), (middle, high, level + 1)])
    return table


@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def plan_from_table(table: PlanTable, arm: ArmModel, task: ThrowTask, planner: PlannerConfig,
                    uncertainty: Uncertainty) -> ThrowPlan:
    """The robust free throw to a covered target from the table's neighbours (the caller
    checks the table's key); PlanningError if no start leads to a feasible throw."""
    started = time.perf_counter()
    if task.landing_height != table.landing_height or not table.covers(task.landing_x):
        raise ValueError(f"the table covers x_l in [{table.landing_x[0]:g}, "
                         f"{table.landing_x[-1]:g}] at y_l = {table.landing_height:g}, "
                         f"not ({task.landing_x:g}, {task.landing_height:g})")
    starts, intervals, promise = table.starts(task.landing_x)
    if len(starts) == 0:
        raise PlanningError(f"the plan table has no plan next to x_l = {task.landing_x:g}")

    def assessed(rows: slice) -> tuple[list[tuple], np.ndarray]:
        """(objective, evaluation, expansion) of the starts' throws, and why each is
        infeasible ('' where it is not)."""
        evaluation, reasons = evaluate_flights(arm, task, starts[rows], planner.sample_time,
                                               planner.free, planner.torque_limits,
                                               intervals[rows])
        expansions = landing_expansions(arm, evaluation, task.landing_height)
        values = np.where(reasons == "", free_flight_values(
            arm, task, uncertainty, table.objective, evaluation, expansions), np.inf)
        return [(float(values[k]), evaluation.take(k), expansions[k])
                for k in range(len(values))], reasons

    def plan_of(candidate: tuple, refined: bool) -> ThrowPlan:
        value, chosen, expansion = candidate
        plan = finish_plan(arm, task, planner, "free", table.objective, chosen, None,
                           uncertainty, started, {"table_promise": promise, "refined": value,
                                                  "table_refine": refined},
                           source="table", expansion=expansion)
        if refined and planner.prediction is not None and planner.free.prediction_evaluations:
            return refine_by_prediction(arm, task, planner, plan, started)
        return plan

    # The first start (between the entries) alone when it keeps their promise and brakes:
    # the entries' own throws and a refine only when it does not.
    (first,), _ = assessed(slice(0, 1))
    if first[0] <= promise * (1 + REFINE_SHORTFALL):
        with contextlib.suppress(PlanningError):  # the full search below says why
            return plan_of(first, refined=False)
    candidates, reasons = assessed(slice(None))
    best = min(range(len(candidates)), key=lambda k: candidates[k][0])
    refined = not candidates[best][0] <= promise * (1 + REFINE_SHORTFALL)
    if refined:
        start = starts[best] if np.isfinite(candidates[best][0]) else starts[0]
        value, _, refined_evaluation = refine_throw(
            arm, task, start, planner.sample_time, planner.torque_limits, planner.free,
            free_flight_objective(arm, task, uncertainty, table.objective),
            free_flight_residuals(uncertainty, table.objective))
        candidates.append((value, refined_evaluation, None))
    failures = [why for why in reasons if why]
    for candidate in sorted((c for c in candidates if np.isfinite(c[0])), key=lambda c: c[0]):
        try:  # the best throw whose follow-through brakes within the limits
            return plan_of(candidate, refined)
        except PlanningError as error:
            failures.append(str(error))
    raise PlanningError(f"no throw from the plan table's neighbours of x_l = "
                        f"{task.landing_x:g} is feasible: {'; '.join(sorted(set(failures)))}")
