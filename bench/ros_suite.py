"""Benchmarks of the ROS 2 suite over DDS (not tests): run with `make bench`.

Starts the suite's nodes (two simulators) on a domain of its own, then times the
plan_throw round trip alone, with 50 clients at once and during a campaign, single
throws through the simulator's action (with all its publishing), Monte-Carlo
campaigns in mode simulator (1 and 2 simulators, and recorded) against mode batch, and
how long a campaign takes to notice a simulator killed under it; then `throw-cell
demo`'s run (not with --no-demo). Throws and campaigns print the CPU time each node
spent a trial (from /proc, the nodes' processes and their children).
"""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from throw_cell.ros_domain import claim_domain

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))
if "ROS_DOMAIN_ID" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(claim_domain(150, 50))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import numpy as np  # noqa: E402
from ros_harness import (  # noqa: E402
    Cell,
    Harness,
    child_processes,
    set_parameter,
    start_table_planner,
    string_array,
    suite_params,
    wait_until,
)
from std_srvs.srv import Trigger  # noqa: E402

from throw_cell.messages import compact_torques, plan_program, seconds  # noqa: E402
from throw_cell.node_support import LockedActionClient  # noqa: E402
from throw_interfaces.action import ExecuteThrow, ExecuteTrials, RunMonteCarlo  # noqa: E402
from throw_interfaces.srv import PlanThrow  # noqa: E402

TRIALS = 1000  # a campaign's (200 went through two simulators in 0.3 s)
CLIENTS = 50
SIMULATORS = ["simulator_node", "simulator_node_2"]


def main() -> None:
    workdir = Path(tempfile.mkdtemp(prefix="throw_cell_bench_"))
    params = suite_params(workdir)
    harness = Harness("bench_client")
    cell = Cell(params, simulators=2, log=workdir / "cell.log")
    try:
        wait_until(lambda: harness.node.count_services("/plan_throw") > 0, what="plan_throw")
        run(harness, cell)
    finally:
        cell.stop()
        harness.close()
    if "--no-demo" not in sys.argv[1:]:
        demo_run(workdir / "demo")


def demo_run(out: Path) -> None:
    """`throw-cell demo` (the full run, its own suite and domain) and its run time."""
    started = time.perf_counter()
    finished = subprocess.run([str(Path(sys.executable).parent / "throw-cell"), "demo",
                               "--out", str(out)], capture_output=True, text=True)
    elapsed = time.perf_counter() - started
    tables = ("building its plan tables" if "plan tables (cached for the next run)" in
              finished.stderr else "its plan tables cached")
    status = "" if finished.returncode == 0 else f"; FAILED (exit {finished.returncode})"
    print(f"throw-cell demo, full run ({tables}): {elapsed:.0f} s (goal <= 90 s){status}")


def run(harness: Harness, cell: Cell) -> None:
    node = harness.node
    plans = node.create_client(PlanThrow, "plan_throw")
    harness.call(plans, PlanThrow.Request(landing_x=5.0))  # warm up
    latencies, compact, planning = round_trips(harness, plans, [5.0] * 20)
    response = harness.call(plans, PlanThrow.Request(landing_x=5.0))
    print("throw_cell ROS benchmarks (2-core machine, Fast DDS on localhost)\n")
    print(f"plan_throw round trip, paper's range (sweep 184 + refine, "
          f"{len(response.plan.trajectory.points)} points): median "
          f"{statistics.median(latencies) * 1e3:.1f} ms, max {max(latencies) * 1e3:.1f} ms "
          f"(goal <= 15 ms); compact {statistics.median(compact) * 1e3:.1f} ms; planning "
          f"{statistics.median(planning) * 1e3:.1f} ms")

    floor = empty_service_round_trip(harness)
    print(f"    an empty std_srvs/Trigger round trip (the floor): median {floor * 1e3:.1f} ms")
    table_round_trip(harness)

    concurrent_plans(harness, statistics.median(latencies))

    throws = LockedActionClient(node, ExecuteThrow, "/simulator_node/execute_throw")
    program = plan_program(response.plan)
    goals = {"trajectory": ExecuteThrow.Goal(trajectory=response.plan.trajectory,
                                             release_time=response.plan.release.time),
             "compact efforts": ExecuteThrow.Goal(**compact_torques(program))}
    for form, goal in goals.items():
        harness.run_action(throws, goal)
        before = node_cpu(cell)
        started = time.perf_counter()
        count = 60
        for k in range(count):
            goal.trial_id = k
            harness.run_action(throws, goal)
        elapsed = time.perf_counter() - started
        print(f"execute_throw, one simulator, goal as {form}, {len(program.torque)} joint "
              f"states + ball per throw, one goal at a time: {count / elapsed:.1f} throws/s "
              f"({elapsed / count * 1e3:.1f} ms each; goal >= 100/s)")
        print(f"    CPU a throw: {cpu_per(before, node_cpu(cell), count)}")
    execute_trials(harness, cell, program)

    campaigns = LockedActionClient(node, RunMonteCarlo, "run_monte_carlo")

    def campaign(mode: str, simulators: int = 0, record: bool = False) -> float:
        """Its wall time; with simulators, the CPU each node spent a trial, printed."""
        before = node_cpu(cell)
        started = time.perf_counter()
        goal = campaign_goal(mode, TRIALS)
        goal.record = record
        _, result = harness.run_action(campaigns, goal, timeout=600)
        assert result.statistics.complete, result.statistics.message
        elapsed = time.perf_counter() - started
        if simulators:
            print(f"    CPU a trial ({simulators} simulator(s), "
                  f"{'recorded' if record else 'not recorded'}): "
                  + cpu_per(before, node_cpu(cell), TRIALS))
        return elapsed

    batch = campaign("batch")
    set_simulators(harness, SIMULATORS[:1])
    one = campaign("simulator", 1)
    set_simulators(harness, SIMULATORS)
    # the node makes its client of a newly named simulator now: its first campaign would
    # time that client's discovery too (a cell names its simulators at start-up)
    harness.run_action(campaigns, campaign_goal("simulator", 20), timeout=600)
    two = campaign("simulator", 2)
    recorded = campaign("simulator", 2, record=True)
    print(f"run_monte_carlo, {TRIALS} trials: batch {batch * 1e3:.0f} ms; simulator x1 "
          f"{one:.2f} s ({TRIALS / one:.0f} trials/s, {one / batch:.0f}x batch); simulator x2 "
          f"{two:.2f} s ({TRIALS / two:.0f} trials/s, goal >= 150/s; speed-up "
          f"{one / two:.2f}x over x1); x2 recorded {recorded:.2f} s "
          f"({TRIALS / recorded:.0f} trials/s)")
    plans_during_campaign(harness, campaigns, plans)
    killed_simulator(harness, campaigns, cell)


def execute_trials(harness: Harness, cell: Cell, program, per_goal: int = 25,
                   count: int = 20) -> None:
    """One simulator's throughput in execute_trials goals (a campaign's), one at a time."""
    client = LockedActionClient(harness.node, ExecuteTrials, "/simulator_node/execute_trials")

    def goal(first: int) -> ExecuteTrials.Goal:
        return ExecuteTrials.Goal(**compact_torques(program),
                                  trial_ids=list(range(first, first + per_goal)),
                                  initial_offsets=[0.001] * (3 * per_goal),
                                  coulomb_frictions=[0.0] * per_goal)

    harness.run_action(client, goal(0))
    before = node_cpu(cell)
    started = time.perf_counter()
    for k in range(count):
        _, result = harness.run_action(client, goal(k * per_goal))
        assert all(landing.success for landing in result.landings)
    elapsed = time.perf_counter() - started
    throws = count * per_goal
    print(f"execute_trials, one simulator, {count} goals of {per_goal} trials, one goal at a "
          f"time: {throws / elapsed:.1f} throws/s (every sample published; goal >= 100/s)")
    print(f"    CPU a throw: {cpu_per(before, node_cpu(cell), throws)}")
    harness.destroy(client)


def node_cpu(cell: Cell) -> dict[str, float]:
    """CPU seconds each node of the cell has used so far."""
    return {name: cpu_seconds(entry.process.pid) for name, entry in cell.nodes.items()}


def cpu_per(before: dict[str, float], after: dict[str, float], count: int) -> str:
    """Each node's CPU a trial between two node_cpu readings, and their sum."""
    used = {name: (after[name] - before[name]) / count * 1e3 for name in before}
    return (", ".join(f"{name} {ms:.1f} ms" for name, ms in used.items() if ms >= 0.05)
            + f"; all nodes {sum(used.values()):.1f} ms")


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) of a process and its descendants, from /proc."""
    ticks = os.sysconf("SC_CLK_TCK")
    total, todo = 0.0, [pid]
    while todo:
        current = todo.pop()
        try:
            fields = Path(f"/proc/{current}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / ticks  # utime, stime
        todo += child_processes(current)
    return total


def campaign_goal(mode: str, trials: int) -> RunMonteCarlo.Goal:
    return RunMonteCarlo.Goal(release_x=[0.264], trials=trials, initial_angle_std=0.005,
                              seed=1, mode=mode)


TRIGGER_SERVER = """
import rclpy, sys
from rclpy.node import Node
from std_srvs.srv import Trigger
rclpy.init()
node = Node("bench_trigger")
node.create_service(Trigger, "bench_trigger", lambda request, response: response)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def empty_service_round_trip(harness: Harness) -> float:
    """Median round trip of an empty service in another process: what DDS costs alone."""
    server = subprocess.Popen([sys.executable, "-c", TRIGGER_SERVER])
    try:
        client = harness.node.create_client(Trigger, "bench_trigger")
        harness.call(client, Trigger.Request())
        latencies = []
        for _ in range(50):
            started = time.perf_counter()
            harness.call(client, Trigger.Request())
            latencies.append(time.perf_counter() - started)
        harness.destroy(client)
        return statistics.median(latencies)
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(10)


def table_round_trip(harness: Harness) -> None:
    """plan_throw of a planner node with a plan table, for targets between its entries."""
    workdir = Path(tempfile.mkdtemp(prefix="throw_cell_table_"))
    started = time.perf_counter()
    node, _, table = start_table_planner(workdir, [4.5, 5.5], 0.25, subprocess.DEVNULL)
    built = time.perf_counter() - started
    try:
        client = harness.node.create_client(PlanThrow, "/table/plan_throw")
        harness.call(client, PlanThrow.Request(landing_x=4.9), timeout=60.0)
        latencies, compact, planning = round_trips(harness, client,
                                                   4.6 + 0.04 * np.arange(20), "table")
        points = len(harness.call(client, PlanThrow.Request(landing_x=4.6)).plan.efforts) // 3
        harness.destroy(client)
        started = time.perf_counter()
        harness.call(harness.node.create_client(PlanThrow, "/table/plan_throw"),
                     PlanThrow.Request(landing_x=5.8), timeout=60.0)
        cold = time.perf_counter() - started
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(20)
    print(f"plan_throw from a plan table (free flight, {len(table.landing_x)} entries built "
          f"and polished in {built:.1f} s), targets between entries: median "
          f"{statistics.median(latencies) * 1e3:.1f} ms ({points} points at 4.6 m, planning "
          f"{statistics.median(planning) * 1e3:.1f} ms; goal <= 20 ms); compact "
          f"{statistics.median(compact) * 1e3:.1f} ms; a target outside it, planned cold: "
          f"{cold:.2f} s")


def round_trips(harness: Harness, client, targets,
                source: str = "search") -> tuple[list[float], list[float], list[float]]:
    """plan_throw round trips [s] to each target, alternately with the plan's points and
    compact (its samples as flat arrays only), and the planning times [s]; every plan
    from `source`."""
    times: dict[bool, list[float]] = {False: [], True: []}
    planning = []
    for target in targets:
        for compact in (False, True):
            started = time.perf_counter()
            response = harness.call(client, PlanThrow.Request(landing_x=float(target),
                                                              compact=compact))
            times[compact].append(time.perf_counter() - started)
            assert response.success and response.plan.source == source, response.message
            planning.append(seconds(response.plan.planning_time))
    return times[False], times[True], planning


def concurrent_plans(harness: Harness, alone: float) -> None:
    """CLIENTS clients send one plan request each at the same moment."""
    clients = [harness.node.create_client(PlanThrow, "plan_throw") for _ in range(CLIENTS)]
    for client in clients:
        assert client.wait_for_service(10.0)
    latencies = [0.0] * CLIENTS
    events = [threading.Event() for _ in range(CLIENTS)]
    started = time.perf_counter()
    for k, client in enumerate(clients):
        def done(_, k=k) -> None:
            latencies[k] = time.perf_counter() - started
            events[k].set()
        client.call_async(PlanThrow.Request(landing_x=4.8 + 0.01 * k)).add_done_callback(done)
    assert all(event.wait(120.0) for event in events)
    total = max(latencies)
    p50, p99 = np.percentile(latencies, [50, 99])
    print(f"plan_throw, {CLIENTS} clients at once: p50 {p50:.2f} s, p99 {p99:.2f} s, all "
          f"answered in {total:.2f} s ({CLIENTS / total:.1f} plans/s; one at a time "
          f"{1 / alone:.1f} plans/s)")
    harness.destroy(*clients)


def plans_during_campaign(harness: Harness, campaigns, plans) -> None:
    """plan_throw latency while a campaign runs through both simulators."""
    handle = harness.result(campaigns.send_goal_async(campaign_goal("simulator", 2000)))
    result = handle.get_result_async()
    time.sleep(1.0)  # the campaign under way
    latencies = []
    for _ in range(10):
        started = time.perf_counter()
        harness.call(plans, PlanThrow.Request(landing_x=5.0))
        latencies.append(time.perf_counter() - started)
    running = not result.done()
    harness.result(handle.cancel_goal_async())
    harness.result(result, 60)
    print(f"plan_throw during a campaign through 2 simulators: median "
          f"{statistics.median(latencies) * 1e3:.0f} ms, max {max(latencies) * 1e3:.0f} ms"
          f"{'' if running else ' (the campaign had ended: not measured under load)'}")


def killed_simulator(harness: Harness, campaigns, cell: Cell) -> None:
    """SIGKILL one of two simulators 1 s into a campaign; the campaign against none."""
    for kill in (False, True):
        started = time.perf_counter()
        handle = harness.result(campaigns.send_goal_async(campaign_goal("simulator", 4000)))
        result = handle.get_result_async()
        if kill:
            time.sleep(1.0)
            cell.process("simulator_node_2").kill()
        response = harness.result(result, 120)
        assert response.result.statistics.complete, response.result.statistics.message
        elapsed = time.perf_counter() - started
        if not kill:
            undisturbed = elapsed
    print(f"run_monte_carlo, 4000 trials, simulator_node_2 killed after 1 s: {elapsed:.2f} s "
          f"against {undisturbed:.2f} s undisturbed; {response.result.statistics.message}")


def set_simulators(harness: Harness, names: list[str]) -> None:
    result = set_parameter(harness, "monte_carlo_node", "simulators", string_array(names))
    assert result.successful, result.reason


if __name__ == "__main__":
    main()
