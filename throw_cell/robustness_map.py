"""The free flight's robustness map (the report's "Beyond the paper"), without ROS.

For each torque limit and row of targets (the floor, a raised bin) a plan table of
`combined` free-flight plans (sigma, mu_c uniform in [0, 1]); each entry's plan is
thrown in a batch Monte-Carlo by drives saturating at its table's torque limits, its std set
against the cell's prediction (`prediction.landing_prediction`) and the second order.
The tables are cached like the planner node's (`throw_cell.plan_tables`), so a second
report with the same parameters only runs the Monte-Carlo.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throw_cell.params import CellConfig
from throw_cell.plan_tables import load_cached, table_file
from throw_planner.model.compiled import keep_freed_memory
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.plan_table import (
    PlanTable,
    TableRange,
    build_plan_table,
    plan_from_table,
    table_key,
)
from throw_planner.search.planner import PlannerConfig, PlanningError, ThrowPlan, plan_throw
from throw_planner.sensitivity.uncertainty import Uncertainty
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo, std_interval
from throw_sim.plant import TorqueProgram
from throw_sim.prediction import landing_prediction

SIGMA = 0.005  # [rad]
FRICTION = (0.0, 1.0)  # mu_c uniform [Nm]
UNCERTAINTY = Uncertainty(SIGMA, FRICTION[1])  # the paper's two sources only
WRIST_SHARE = 0.2  # joint 3's limit against joints 1 and 2's, as in [100, 100, 20]


@dataclass(frozen=True)
class MapLayout:
    """The map's torque limits (joints 1, 2; joint 3 at WRIST_SHARE of it) and rows."""

    limits: tuple[float, ...]  # [Nm]
    rows: tuple[tuple[float, tuple[float, float]], ...]  # (y_l, (x_l min, x_l max)) [m]
    step: float  # [m]


FULL = MapLayout((50.0, 100.0, 150.0), ((0.0, (1.5, 8.0)), (0.5, (2.0, 6.0))), 0.5)
QUICK = MapLayout((100.0,), ((0.0, (2.0, 8.0)), (0.5, (3.0, 6.0))), 3.0)  # --quick


@dataclass(frozen=True)
class _TableSpec:
    """One table of the map: a torque limit and a row."""

    config: CellConfig
    limit: float
    height: float
    table_range: TableRange

    @property
    def planner(self) -> PlannerConfig:
        return dataclasses.replace(self.config.planner, flight="free", objective="combined",
                                   torque_limits=torque_limits(self.limit))

    @property
    def task(self) -> ThrowTask:
        return self.config.task.aimed_at(landing_height=self.height)

    @property
    def key(self) -> str:
        return table_key(self.config.arm, self.task, self.planner, UNCERTAINTY,
                         self.table_range)

    def path(self, cache_dir: Path) -> Path:
        return table_file(cache_dir, self.key)


def _build(spec: _TableSpec, cache_dir: Path) -> PlanTable:
    """Build a table of the map and write it to the cache (in a worker process)."""
    table = build_plan_table(spec.config.arm, spec.task, spec.planner, UNCERTAINTY,
                             spec.table_range)
    table.save(spec.path(cache_dir))
    return table


def torque_limits(limit: float) -> tuple[float, float, float]:
    return (limit, limit, WRIST_SHARE * limit)


def robustness_map(config: CellConfig, layout: MapLayout, trials: int, cache_dir: Path,
                   warn: Callable[[str], None],
                   progress: Callable[[str], None] = lambda _: None) -> dict:
    """Every map point (plan, prediction, Monte-Carlo) and the paper's fixed flight at its
    target under the same perturbation, in plain Python types; `progress` hears which
    plan tables are built (the cache had none for them)."""
    perturbations = draw_perturbations(trials, SIGMA, FRICTION, config.seed)

    def thrown(plan: ThrowPlan, drive_limits: tuple[float, ...] | None) -> dict:
        """The plan thrown by drives saturating at drive_limits (None: unlimited)."""
        height = plan.flight.landing_height
        result = run_monte_carlo(config.arm, TorqueProgram.of_plan(plan), perturbations,
                                 config.substeps, height, torque_limits=drive_limits)
        low, high = std_interval(result.succeeded)
        prediction = landing_prediction(config.arm, plan, SIGMA, FRICTION, drive_limits)
        return {"landing_x": plan.flight.landing_x, "landing_height": height,
                "predicted_std": prediction.std,
                "second_order_std": plan.second_order_landing_std,
                "simulated_std": result.landing_std, "std_low": low, "std_high": high,
                "landing_mean": result.landing_mean, "trials": trials,
                "peak_torque": plan.evaluation.motion.peak_torque[0].tolist(),
                "release": plan.evaluation.motion.release.position[:, 0].tolist()}

    # not split: the map plans its targets alone (`combined` would add 24-53 entries a table)
    specs = [_TableSpec(config, limit, height, TableRange(landing_x_range, layout.step,
                                                          split=False))
             for limit in layout.limits for height, landing_x_range in layout.rows]
    tables = {spec: load_cached(spec.path(cache_dir), spec.key, warn) for spec in specs}
    missing = [spec for spec, table in tables.items() if table is None]
    if missing:  # independent: one process per core (spawned: no copy of a ROS context)
        progress(f"building {len(missing)} of {len(specs)} plan tables (cached for the "
                 "next run)")
        with ProcessPoolExecutor(min(len(missing), os.cpu_count() or 1),
                                 mp_context=multiprocessing.get_context("spawn"),
                                 initializer=keep_freed_memory) as pool:
            for spec, table in zip(missing, pool.map(_build, missing, [cache_dir] * len(
                    missing)), strict=True):
                tables[spec] = table
    points = []
    for spec in specs:
        table = tables[spec]
        for x, reason, seconds in zip(table.landing_x, table.reasons, table.planning_times,
                                      strict=True):
            point = {"torque_limit": spec.limit, "torque_limits": list(torque_limits(spec.limit)),
                     "landing_x": float(x), "landing_height": spec.height,
                     "planning_time": float(seconds)}
            points.append(point)
            if reason:
                point["reason"] = reason
                continue
            try:
                plan = plan_from_table(table, config.arm, spec.task.aimed_at(float(x)),
                                       spec.planner, UNCERTAINTY)
            except PlanningError as error:
                point["reason"] = str(error)
                continue
            point.update(thrown(plan, torque_limits(spec.limit)))
    fixed = dataclasses.replace(config.planner, flight="fixed", objective="combined",
                                torque_limits=(0.0, 0.0, 0.0))
    paper = plan_throw(config.arm, config.task, fixed, UNCERTAINTY)
    return {"sigma": SIGMA, "coulomb_friction": list(FRICTION), "trials": trials,
            "limits": [list(torque_limits(limit)) for limit in layout.limits],
            "points": points, "tables": [str(spec.path(cache_dir)) for spec in specs],
            "paper": {**thrown(paper, None), "planning_time": paper.planning_time,
                      "release_x": paper.release_x}}


def check_points(points: list[dict]) -> np.ndarray:
    """simulated / predicted std of every planned point."""
    return np.array([p["simulated_std"] / p["predicted_std"] for p in points
                     if "predicted_std" in p])
