"""Benchmarks of the ROS 2 suite over DDS (not tests): run with `make bench`.

Starts `throw-cell up` with two simulators on a domain of its own, then times the
plan_throw round trip, single throws through the simulator's action (with all its
publishing), and Monte-Carlo campaigns in mode simulator (1 and 2 simulators)
against mode batch.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import yaml  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from ros_harness import Harness, start_suite, stop_suite, wait_until  # noqa: E402

from throw_interfaces.action import ExecuteThrow, RunMonteCarlo  # noqa: E402
from throw_interfaces.srv import PlanThrow  # noqa: E402
from throw_planner.node_support import LockedActionClient  # noqa: E402

TRIALS = 200


def main() -> None:
    workdir = Path(tempfile.mkdtemp(prefix="throw_cell_bench_"))
    document = yaml.safe_load((ROOT / "config" / "throw_cell.yaml").read_text())
    document["monte_carlo_node"]["ros__parameters"]["output_dir"] = str(workdir / "mc")
    params = workdir / "params.yaml"
    params.write_text(yaml.safe_dump(document))
    harness = Harness("bench_client")
    suite = start_suite(params, simulators=2, log=workdir / "up.log")
    try:
        wait_until(lambda: harness.node.count_services("/plan_throw") > 0, what="plan_throw")
        run(harness)
    finally:
        stop_suite(suite)
        harness.close()


def run(harness: Harness) -> None:
    node = harness.node
    plans = node.create_client(PlanThrow, "plan_throw")
    harness.call(plans, PlanThrow.Request(landing_x=5.0))  # warm up
    latencies = []
    for _ in range(20):
        started = time.perf_counter()
        response = harness.call(plans, PlanThrow.Request(landing_x=5.0))
        latencies.append(time.perf_counter() - started)
    print("throw_cell ROS benchmarks (2-core machine, Fast DDS on localhost)\n")
    print(f"plan_throw round trip, paper's range (sweep 184 + refine): median "
          f"{statistics.median(latencies) * 1e3:.1f} ms, max {max(latencies) * 1e3:.1f} ms "
          f"(goal <= 50 ms); planning alone "
          f"{response.plan.planning_time.nanosec * 1e-6:.1f} ms")

    throws = LockedActionClient(node, ExecuteThrow, "/simulator_node/execute_throw")
    goal = ExecuteThrow.Goal(trajectory=response.plan.trajectory)
    harness.run_action(throws, goal)
    started = time.perf_counter()
    count = 30
    for k in range(count):
        goal.trial_id = k
        harness.run_action(throws, goal)
    elapsed = time.perf_counter() - started
    print(f"execute_throw, one simulator, {len(goal.trajectory.points)} joint states + ball "
          f"per throw: {count / elapsed:.1f} throws/s ({elapsed / count * 1e3:.1f} ms each)")

    campaigns = LockedActionClient(node, RunMonteCarlo, "run_monte_carlo")

    def campaign(mode: str) -> float:
        goal = RunMonteCarlo.Goal(release_x=[0.264], trials=TRIALS, initial_angle_std=0.005,
                                  seed=1, mode=mode)
        started = time.perf_counter()
        _, result = harness.run_action(campaigns, goal, timeout=600)
        assert result.statistics.complete, result.statistics.message
        return time.perf_counter() - started

    batch = campaign("batch")
    set_simulators(harness, ["simulator_node"])
    one = campaign("simulator")
    set_simulators(harness, ["simulator_node", "simulator_node_2"])
    two = campaign("simulator")
    print(f"run_monte_carlo, {TRIALS} trials: batch {batch * 1e3:.0f} ms; simulator x1 "
          f"{one:.2f} s ({TRIALS / one:.0f} trials/s, {one / batch:.0f}x batch); simulator x2 "
          f"{two:.2f} s ({TRIALS / two:.0f} trials/s, speed-up {one / two:.2f}x over x1)")


def set_simulators(harness: Harness, names: list[str]) -> None:
    client = harness.node.create_client(SetParameters, "/monte_carlo_node/set_parameters")
    value = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=names)
    result = harness.call(client, SetParameters.Request(
        parameters=[Parameter(name="simulators", value=value)])).results[0]
    assert result.successful, result.reason


if __name__ == "__main__":
    main()
