"""The plan table: plans from neighbours against cold plans, its key, its cache file.

No DDS here: the planner node's use of it is in test_ros_suite.
"""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest
from ros_harness import CONFIG

from throw_cell.cli import main
from throw_cell.params import load_config
from throw_cell.plan_tables import PlanTableStore, config_key, table_file
from throw_cell.robustness_map import MapLayout, robustness_map
from throw_planner.motion.ballistics import landing_x
from throw_planner.search import plan_table as plan_table_module
from throw_planner.search.free_flight import evaluate_flights
from throw_planner.search.plan_table import (
    REFINE_SHORTFALL,
    CorruptTableError,
    PlanTable,
    TableRange,
    build_plan_table,
    plan_from_table,
    polish_table,
    table_key,
    throw_of,
)
from throw_planner.search.planner import PlanningError, free_flight_objective, plan_throw
from throw_planner.sensitivity.second_order import landing_expansion
from throw_planner.sensitivity.uncertainty import Uncertainty
from throw_sim.montecarlo import draw_perturbations, run_monte_carlo
from throw_sim.plant import TorqueProgram, simulate_throws
from throw_sim.prediction import landing_prediction

RANGE = TableRange((4.5, 5.5), 0.5)


@pytest.fixture(scope="module")
def config():
    """The shipped config without its floor: the floorless arm's optima at 4.5 and 5.0 m
    lie on two branches, which the split's tests need."""
    shipped = load_config(CONFIG)
    return dataclasses.replace(shipped, table=RANGE,
                               task=dataclasses.replace(shipped.task, floor_height=None))


@pytest.fixture(scope="module")
def table(config) -> PlanTable:
    return build_plan_table(config.arm, config.task, config.planner, config.uncertainty, RANGE)


def entries_at(table: PlanTable, landing_x: np.ndarray) -> PlanTable:
    """The table of its entries at these targets alone (without the split's)."""
    rows = np.flatnonzero(np.isin(table.landing_x, landing_x))
    return dataclasses.replace(table, landing_x=table.landing_x[rows],
                               throws=table.throws[rows], intervals=table.intervals[rows],
                               values=table.values[rows],
                               reasons=tuple(table.reasons[k] for k in rows),
                               planning_times=table.planning_times[rows])


def cold_plan(config, target: float):
    return plan_throw(config.arm, config.task.aimed_at(target), config.planner,
                      config.uncertainty, flight="free")


def test_the_range_includes_both_ends_when_the_step_divides_it():
    np.testing.assert_allclose(TableRange((3.0, 7.0), 0.25).targets, np.arange(3.0, 7.01, 0.25))
    np.testing.assert_allclose(TableRange((3.0, 3.9), 0.5).targets, [3.0, 3.5])
    with pytest.raises(ValueError, match=r"planner\.table\.step"):
        TableRange((3.0, 7.0), 0.0)
    with pytest.raises(ValueError, match=r"planner\.table\.landing_x_range"):
        TableRange((7.0, 3.0), 0.5)


def test_an_entry_is_its_cold_plan_or_better(config, table):
    """A polished entry is only ever better than its target's cold plan, and its stored
    objective is its stored throw's, evaluated anew."""
    cold = cold_plan(config, 5.0)
    (middle,) = np.flatnonzero(table.landing_x == 5.0)
    assert table.values[middle] <= cold.search["refined"] * (1 + 1e-12)
    if table.values[middle] == cold.search["refined"]:  # not improved: the cold plan itself
        np.testing.assert_allclose(table.throws[middle], throw_of(cold), rtol=1e-12)
    assert all(reason == "" for reason in table.reasons)
    for k, x in enumerate(table.landing_x):
        task = config.task.aimed_at(float(x))
        evaluation, why = evaluate_flights(config.arm, task, table.throws[[k]],
                                           config.planner.sample_time, config.planner.free,
                                           config.planner.torque_limits, table.intervals[[k]])
        assert why[0] == ""
        value = free_flight_objective(config.arm, task, config.uncertainty,
                                      config.planner.objective)(evaluation)[0]
        assert value == pytest.approx(table.values[k], rel=1e-9)


def test_polishing_replaces_a_bad_entry_from_its_neighbours(config, table):
    """An entry with a far worse throw (the neighbour's, unrefined) is refined from its
    neighbours' throws back to at most its polished objective."""
    table = entries_at(table, RANGE.targets)
    bad_throws, bad_values = table.throws.copy(), table.values.copy()
    bad_throws[1] = table.throws[0]
    task = config.task.aimed_at(5.0)
    evaluation, _ = evaluate_flights(config.arm, task, bad_throws[[1]],
                                     config.planner.sample_time, config.planner.free,
                                     config.planner.torque_limits, table.intervals[[0]])
    bad_values[1] = free_flight_objective(config.arm, task, config.uncertainty,
                                          config.planner.objective)(evaluation)[0]
    assert bad_values[1] > 1.5 * table.values[1]
    bad = dataclasses.replace(table, throws=bad_throws, values=bad_values,
                              intervals=np.where(np.arange(3) == 1, table.intervals[0],
                                                 table.intervals))
    polished = polish_table(bad, config.arm, config.task, config.planner, config.uncertainty,
                       lambda: False)
    assert polished.values[1] <= table.values[1] * (1 + 1e-3)
    assert polished.planning_times[1] > table.planning_times[1]
    np.testing.assert_array_equal(polished.values[[0, 2]], table.values[[0, 2]])


def test_a_plan_between_entries_is_as_good_as_the_cold_plan_and_lands_on_target(config, table):
    task = config.task.aimed_at(5.25)
    plan = plan_from_table(table, config.arm, task, config.planner, config.uncertainty)
    cold = cold_plan(config, 5.25)
    assert plan.source == "table" and cold.source == "search"
    assert plan.flight.mode == "free" and plan.flight.landing_x == 5.25
    # its objective, recomputed independently of the table's figures
    value = free_flight_objective(config.arm, task, config.uncertainty,
                                  config.planner.objective)(plan.evaluation)[0]
    assert value == pytest.approx(plan.search["refined"], rel=1e-12)
    assert value <= cold.search["refined"] * 1.01
    limits = np.array(config.planner.torque_limits)
    assert np.all(plan.evaluation.motion.peak_torque[0] <= limits)
    release = plan.evaluation.motion.release
    assert landing_x(release.position, release.velocity, config.arm.gravity)[0] == (
        pytest.approx(5.25, abs=1e-9))
    thrown = simulate_throws(config.arm, TorqueProgram.of_plan(plan), np.zeros((1, 3)), 0.0, 1)
    assert thrown.landing_x[0] == pytest.approx(5.25, abs=2e-3)


def test_an_interpolated_throw_that_keeps_the_promise_is_the_plan_alone(config, table,
                                                                        monkeypatch):
    """Between entries, the interpolation of their throws is evaluated first; when it keeps
    their promise (within REFINE_SHORTFALL) and brakes, neither the entries' own throws
    nor a refine are evaluated."""
    evaluated = []

    def counting(arm, task, z, *args):
        evaluated.append(len(z))
        return evaluate_flights(arm, task, z, *args)

    monkeypatch.setattr(plan_table_module, "evaluate_flights", counting)
    task = config.task.aimed_at(5.25)
    starts, _, promise = table.starts(5.25)
    plan = plan_from_table(table, config.arm, task, config.planner, config.uncertainty)
    assert len(starts) == 3 and evaluated == [1]
    assert plan.search["table_refine"] is False
    assert plan.search["refined"] <= promise * (1 + REFINE_SHORTFALL)
    np.testing.assert_allclose(throw_of(plan), starts[0], rtol=1e-9)
    # the objective's expansion, from the batch of starts, serves the plan: it is the
    # throw's own
    own = landing_expansion(config.arm, plan.evaluation, task.landing_height)
    np.testing.assert_allclose(plan.expansion.gradient, own.gradient, rtol=1e-12)
    np.testing.assert_allclose(plan.expansion.hessian, own.hessian, rtol=1e-9, atol=1e-12)


def test_a_split_table_plans_between_neighbours_on_two_branches_without_a_refine(config,
                                                                                table):
    """The optima at 4.5 and 5.0 m lie on two branches (0.35 and 0.27 s to the release):
    without the entries the split added, a target between them (4.6 m) refines; with
    them, a target refines only between entries SPLIT_WIDTH apart (at the branches'
    switch), and at 4.6 and 4.8 m the plan is within REFINE_SHORTFALL of the cold plan's
    objective or better."""
    coarse = entries_at(table, RANGE.targets)
    added = np.setdiff1d(table.landing_x, coarse.landing_x)
    assert len(added) > 0 and np.all((added > 4.5) & (added < 5.0))
    assert plan_from_table(coarse, config.arm, config.task.aimed_at(4.6), config.planner,
                           config.uncertainty).search["table_refine"] is True
    refined = []
    for target in np.linspace(4.5, 5.0, 101)[1:-1]:
        plan = plan_from_table(table, config.arm, config.task.aimed_at(float(target)),
                               config.planner, config.uncertainty)
        if plan.search["table_refine"]:
            refined.append(target)
            high = np.searchsorted(table.landing_x, target)
            assert table.landing_x[high] - table.landing_x[high - 1] <= (
                plan_table_module.SPLIT_WIDTH), f"x_l = {target:.3f} m refined"
    assert len(refined) <= 1
    for target in (4.6, 4.8):
        plan = plan_from_table(table, config.arm, config.task.aimed_at(target),
                               config.planner, config.uncertainty)
        assert plan.search["refined"] <= cold_plan(config, target).search["refined"] * (
            1 + REFINE_SHORTFALL)


def test_a_target_outside_the_table_is_refused(config, table):
    with pytest.raises(ValueError, match=r"covers x_l in \[4.5, 5.5\]"):
        plan_from_table(table, config.arm, config.task.aimed_at(6.0), config.planner,
                        config.uncertainty)
    with pytest.raises(ValueError, match="at y_l = 0"):
        plan_from_table(table, config.arm, config.task.aimed_at(5.0, 0.5), config.planner,
                        config.uncertainty)


def test_the_key_changes_with_every_parameter_that_changes_a_plan(config):
    def key(arm=config.arm, task=config.task, planner=config.planner,
            uncertainty=config.uncertainty, table_range=RANGE):
        return table_key(arm, task, planner, uncertainty, table_range)

    replace = dataclasses.replace
    changed = [
        key(arm=replace(config.arm, link_masses=(0.5, 0.51, 0.4))),
        key(arm=replace(config.arm, payload_mass=0.1)),
        key(task=replace(config.task, landing_height=0.5)),
        key(task=replace(config.task, start_position=(0.0, 0.6))),
        key(planner=replace(config.planner, torque_limits=(100.0, 100.0, 25.0))),
        key(planner=replace(config.planner, objective="combined")),
        key(planner=replace(config.planner, free=replace(config.planner.free,
                                                         singularity_margin=0.2))),
        key(uncertainty=replace(config.uncertainty, initial_angle_std=0.004)),
        key(uncertainty=replace(config.uncertainty, torque_gain_std=(0.02, 0.01, 0.01))),
        key(table_range=TableRange((4.5, 5.5), 0.25)),
        key(table_range=TableRange((4.5, 5.5), 0.5, split=False)),
    ]
    assert len({key(), *changed}) == len(changed) + 1
    assert key(task=config.task.aimed_at(7.0)) == key()  # the target is the table's to vary


def test_a_saved_table_loads_back_equal(table, tmp_path):
    path = tmp_path / "table.json"
    table.save(path)
    loaded = PlanTable.load(path, table.key)
    for name in ("landing_x", "throws", "intervals", "values", "planning_times"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(table, name))
    assert (loaded.key, loaded.objective, loaded.reasons) == (table.key, table.objective,
                                                               table.reasons)


def damaged(text: str) -> dict[str, str]:
    data = json.loads(text)
    data["entries"]["values"][1] *= 0.5  # a better objective than the plan has
    return {
        "truncated": text[: len(text) // 2],
        "empty": "",
        "not JSON": "\x00\x01 plan table",
        "an entry changed": json.dumps(data),
        "no checksum": text.replace('"checksum"', '"check"'),
    }


@pytest.mark.parametrize("how", ["truncated", "empty", "not JSON", "an entry changed",
                                 "no checksum"])
def test_a_damaged_table_file_is_never_trusted(table, tmp_path, how):
    path = tmp_path / "table.json"
    path.write_text(damaged(table.to_json())[how])
    with pytest.raises(CorruptTableError):
        PlanTable.load(path, table.key)


def test_a_table_of_other_parameters_is_not_used(table, tmp_path):
    path = tmp_path / "table.json"
    table.save(path)
    with pytest.raises(CorruptTableError, match="built for other parameters"):
        PlanTable.load(path, "0" * 64)


class Log:
    def __init__(self) -> None:
        self.info: list[str] = []
        self.warnings: list[str] = []


def store_of(cache_dir, log: Log) -> PlanTableStore:
    return PlanTableStore(cache_dir, log.info.append, log.warnings.append)


def wait_for_table(store: PlanTableStore, key: str, timeout: float = 120.0) -> PlanTable:
    deadline = time.monotonic() + timeout
    while store.table is None or store.table.key != key:
        assert time.monotonic() < deadline, "the plan table was not built in time"
        time.sleep(0.05)
    return store.table


@pytest.fixture
def one_target(config):
    """A one-target table: cheap to build in each test."""
    return dataclasses.replace(config, table=TableRange((5.0, 5.0), 0.5))


def test_the_store_builds_caches_and_loads_the_table(one_target, tmp_path):
    log = Log()
    store = store_of(tmp_path, log)
    task = one_target.task.aimed_at(5.0)
    assert store.plan(one_target, task, None, "free") is None  # cold while it builds
    table = wait_for_table(store, config_key(one_target))
    store.close()
    path = table_file(tmp_path, table.key)
    assert path.exists() and any("plan table ready" in line for line in log.info)
    again = Log()
    restarted = store_of(tmp_path, again)
    restarted.prepare(one_target)
    assert restarted.table is not None and restarted.table.key == table.key
    assert any("plan table loaded" in line for line in again.info), again.info
    assert not any("building" in line for line in again.info)
    plan = restarted.plan(one_target, task, None, "free")
    assert plan is not None and plan.source == "table"
    assert restarted.plan(one_target, task, None, "fixed") is None
    assert restarted.plan(one_target, task, "coulomb", "free") is None
    assert restarted.plan(one_target, one_target.task.aimed_at(5.5), None, "free") is None
    restarted.close()


def test_a_changed_parameter_invalidates_the_cached_table(one_target, tmp_path):
    log = Log()
    store = store_of(tmp_path, log)
    store.prepare(one_target)
    first = wait_for_table(store, config_key(one_target))
    changed = dataclasses.replace(one_target, planner=dataclasses.replace(
        one_target.planner, torque_limits=(80.0, 80.0, 20.0)))
    task = changed.task.aimed_at(5.0)
    assert store.plan(changed, task, None, "free") is None  # the old table is not used
    second = wait_for_table(store, config_key(changed))
    store.close()
    assert second.key != first.key
    assert table_file(tmp_path, first.key).exists() and table_file(tmp_path, second.key).exists()
    assert second.throws[0, 0] != first.throws[0, 0]


def test_a_corrupt_cache_file_is_rebuilt_with_a_warning(one_target, tmp_path):
    key = config_key(one_target)
    path = table_file(tmp_path, key)
    built = build_plan_table(one_target.arm, one_target.task, one_target.planner,
                             one_target.uncertainty, one_target.table)
    path.write_text(built.to_json()[:100])  # truncated, as by a crash while writing
    log = Log()
    store = store_of(tmp_path, log)
    store.prepare(one_target)
    rebuilt = wait_for_table(store, key)
    store.close()
    assert any(f"plan table {path} not used, rebuilding it" in line for line in log.warnings)
    np.testing.assert_array_equal(rebuilt.throws, built.throws)
    assert PlanTable.load(path, key).key == key  # whole again


def test_the_cli_builds_and_inspects_a_table(tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text(CONFIG.read_text().replace("landing_x_range: [3.0, 7.0]",
                                                 "landing_x_range: [5.0, 5.0]"))
    cache = ["--params-file", str(params), "--cache-dir", str(tmp_path / "cache")]
    assert main(["table", "inspect", *cache]) == 1
    assert "no table file" in capsys.readouterr().err
    assert main(["table", "build", "--json", *cache]) == 0
    built = json.loads(capsys.readouterr().out)
    assert main(["table", "inspect", "--json", *cache]) == 0
    inspected = json.loads(capsys.readouterr().out)
    assert inspected == built and inspected["matches_parameters"]
    assert [row["landing_x"] for row in inspected["targets"]] == [5.0]
    other = tmp_path / "other.yaml"
    other.write_text(params.read_text().replace("payload_mass: 0.0", "payload_mass: 0.1"))
    assert main(["table", "inspect", "--params-file", str(other), "--file",
                 inspected["file"]]) == 1
    assert "built for other parameters" in capsys.readouterr().err
    path = tmp_path / "cache" / inspected["file"].rsplit("/", 1)[1]
    path.write_text(path.read_text()[:-40])
    assert main(["table", "inspect", *cache]) == 1
    assert "plan table not usable: unreadable" in capsys.readouterr().err


@pytest.mark.slow
def test_the_robustness_map_is_the_cold_plans_thrown_and_cached(config, tmp_path):
    """A one-point map: its predictions are the cold plan's, its std a batch Monte-Carlo's,
    and a second map reads the table from the cache."""
    layout = MapLayout((100.0,), ((0.0, (5.0, 5.0)),), 1.0)
    warnings: list[str] = []
    built: list[str] = []
    first = robustness_map(config, layout, 200, tmp_path, warnings.append, built.append)
    assert built == ["building 1 of 1 plan tables (cached for the next run)"]
    files = list(tmp_path.glob("plan_table_*.json"))
    assert len(files) == 1
    stamp = files[0].stat().st_mtime_ns
    second = robustness_map(config, layout, 200, tmp_path, warnings.append, built.append)
    assert files[0].stat().st_mtime_ns == stamp and not warnings and len(built) == 1
    assert second["points"] == first["points"]
    (point,) = first["points"]
    planner = dataclasses.replace(config.planner, objective="combined", flight="free",
                                  torque_limits=(100.0, 100.0, 20.0))
    uncertainty = Uncertainty(0.005, 1.0)
    cold = plan_throw(config.arm, config.task.aimed_at(5.0), planner, uncertainty)
    assert point["second_order_std"] == pytest.approx(cold.second_order_landing_std, rel=1e-6)
    prediction = landing_prediction(config.arm, cold, 0.005, (0.0, 1.0), (100.0, 100.0, 20.0))
    assert point["predicted_std"] == pytest.approx(prediction.std, rel=1e-6)
    thrown = run_monte_carlo(config.arm, TorqueProgram.of_plan(cold),
                             draw_perturbations(200, 0.005, (0.0, 1.0), config.seed),
                             config.substeps)
    assert point["simulated_std"] == pytest.approx(thrown.landing_std, rel=1e-6)


def test_a_table_throw_that_cannot_brake_is_refused_with_the_reason(config, table):
    """The search's constraints do not cover the follow-through: with a braking range too
    short for every start (twice the torque the arm has), the table says so instead of
    returning an unstoppable arm."""
    planner = dataclasses.replace(config.planner, braking_time_range=(0.01, 0.015))
    with pytest.raises(PlanningError, match=r"cannot brake to rest within 0\.015 s"):
        plan_from_table(table, config.arm, config.task.aimed_at(4.75), planner,
                        config.uncertainty)


def test_a_table_that_cannot_be_saved_says_why_to_every_request(one_target, tmp_path):
    cache = tmp_path / "cache"
    cache.write_text("a file where the cache folder should be")
    log = Log()
    store = store_of(cache, log)
    store.prepare(one_target)
    deadline = time.monotonic() + 120.0
    while not store.failure:
        assert time.monotonic() < deadline, "the failed build was not reported"
        time.sleep(0.05)
    store.close()
    assert store.failure.startswith("the plan table was not built:") and store.table is None
    assert any("plan table not built" in line for line in log.warnings), log.warnings
