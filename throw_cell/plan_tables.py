"""The planner node's plan table: loaded from its cache file, or built in the background.

`PlanTableStore` keeps the table of the current parameters. `prepare` loads the cache
file named by the parameters' key, or, if there is none (or it cannot be trusted: a
warning says why), builds the table in a thread and then writes the file; meanwhile,
and for a request the table does not cover, `plan` answers None and the node plans
cold. A parameter change gives another key: the next request prepares its table.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path

from throw_cell.params import CellConfig
from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.plan_table import (
    BuildStoppedError,
    CorruptTableError,
    PlanTable,
    build_plan_table,
    plan_from_table,
    table_key,
)
from throw_planner.search.planner import PlanningError, ThrowPlan


def default_cache_dir() -> Path:
    """$ROS_HOME/throw_cell/plan_tables (ROS_HOME defaults to ~/.ros)."""
    return Path(os.environ.get("ROS_HOME") or Path.home() / ".ros") / "throw_cell" / "plan_tables"


def config_key(config: CellConfig) -> str:
    return table_key(config.arm, config.task, config.planner, config.uncertainty, config.table)


def table_file(cache_dir: Path, key: str) -> Path:
    return cache_dir / f"plan_table_{key[:16]}.json"


def load_cached(path: Path, key: str, warn: Callable[[str], None]) -> PlanTable | None:
    """The table in a cache file if there is one and it can be trusted (else a warning)."""
    if not path.exists():
        return None
    try:
        return PlanTable.load(path, key)
    except CorruptTableError as error:
        warn(f"plan table {path} not used, rebuilding it: {error}")
        return None


class PlanTableStore:
    """The plan table of the current parameters, for the planner node's requests."""

    def __init__(self, cache_dir: Path, info: Callable[[str], None],
                 warn: Callable[[str], None]) -> None:
        self.cache_dir, self._info, self._warn = cache_dir, info, warn
        self._lock = threading.Lock()
        self._table: PlanTable | None = None
        self._wanted: str | None = None  # key of the table loaded or being built
        self._stop = threading.Event()
        self._builder: threading.Thread | None = None
        self.failure = ""  # why the current parameters' table could not be built

    @property
    def table(self) -> PlanTable | None:
        return self._table

    def prepare(self, config: CellConfig) -> None:
        """Make the table of these parameters current: load it, or start building it."""
        key = config_key(config)
        with self._lock:
            if self._wanted == key or self._stop.is_set():
                return
            self._wanted, self.failure = key, ""
            path = table_file(self.cache_dir, key)
            cached = load_cached(path, key, self._warn)
            if cached is not None:
                self._table = cached
                self._info(f"plan table loaded from {path}: {len(cached.landing_x)} targets, "
                           f"x_l in {config.table.landing_x_range}")
                return
            previous = self._builder
            self._builder = threading.Thread(target=self._build,
                                             args=(config, key, path, previous),
                                             name="plan_table", daemon=True)
            self._builder.start()

    def _build(self, config: CellConfig, key: str, path: Path,
               previous: threading.Thread | None) -> None:
        if previous is not None:  # one build at a time; the previous one stops early
            previous.join()
        targets = len(config.table.targets)
        self._info(f"building the plan table: {targets} targets, x_l in "
                   f"{config.table.landing_x_range} every {config.table.step} m; requests "
                   "are planned cold meanwhile")
        try:
            table = build_plan_table(config.arm, config.task, config.planner,
                                     config.uncertainty, config.table, self._superseded(key))
            table.save(path)
        except BuildStoppedError:
            return
        except Exception as error:  # a full disk, a bad parameter set, a bug: say so
            with self._lock:
                if self._wanted == key:  # every answer says so too (planner_node)
                    self.failure = f"the plan table was not built: {error}"
            self._warn(f"plan table not built ({type(error).__name__}): {error}; requests "
                       "are planned cold")
            return
        with self._lock:
            if self._wanted == key:
                self._table = table
        missing = [row for row in table.rows() if "reason" in row]
        added = len(table.landing_x) - targets
        self._info(f"plan table ready: {targets - len(missing)} of {targets} targets planned "
                   f"and {added} between them (where their neighbours' plans do not carry "
                   f"over) in {table.build_time:.1f} s, cached in {path}"
                   + (f"; no plan at x_l {[row['landing_x'] for row in missing]}"
                      if missing else ""))

    def _superseded(self, key: str) -> Callable[[], bool]:
        return lambda: self._stop.is_set() or self._wanted != key

    def plan(self, config: CellConfig, task: ThrowTask, objective: str | None,
             flight: str) -> ThrowPlan | None:
        """The table's plan for a request, or None: then plan it cold."""
        if flight != "free" or (objective or config.planner.objective) != config.planner.objective:
            return None
        table = self._table
        if table is None or table.key != config_key(config):
            self.prepare(config)
            return None
        if task.landing_height != table.landing_height or not table.covers(task.landing_x):
            return None
        try:
            return plan_from_table(table, config.arm, task, config.planner, config.uncertainty)
        except PlanningError as error:
            self._warn(f"plan table: {error}; planning cold")
            return None

    def close(self) -> None:
        """Stop a build (after its current target) and wait for it."""
        self._stop.set()
        if self._builder is not None:
            self._builder.join()
