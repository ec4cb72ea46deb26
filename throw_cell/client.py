"""`throw-cell call`: ROS clients of a running suite (service and actions)."""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from throw_cell.messages import seconds
from throw_cell.node_support import SERVICE_QOS, LockedActionClient
from throw_interfaces.action import ExecuteThrow, Identify, RunMonteCarlo
from throw_interfaces.srv import PlanThrow, StartRecording, StopRecording


class SuiteUnavailableError(RuntimeError):
    """The service or action server did not appear in time."""


class SuiteClient:
    """One client node with a background executor; use as a context manager."""

    def __init__(self, timeout: float = 10.0) -> None:
        self.timeout = timeout
        # Ctrl-C stays a KeyboardInterrupt of the caller (which cancels a running goal);
        # rclpy's own handler would shut the context down under it.
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("throw_cell_client")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self.spinner.start()
        self.endpoints: list = []
        self.throw_clients: dict[str, LockedActionClient] = {}

    def __enter__(self) -> SuiteClient:
        return self

    def __exit__(self, *_) -> None:
        self.executor.shutdown()
        self.spinner.join()
        for endpoint in self.endpoints:
            endpoint.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown()

    def plan(self, request: PlanThrow.Request) -> PlanThrow.Response:
        client = self.node.create_client(PlanThrow, "plan_throw", qos_profile=SERVICE_QOS)
        self.endpoints.append(client)
        if not client.wait_for_service(self.timeout):
            raise SuiteUnavailableError("no plan_throw service (is `throw-cell up` running?)")
        return self._wait(client.call_async(request))

    def set_parameters(self, node_name: str, values: dict) -> None:
        """Set parameters of one of the suite's nodes; RuntimeError says why it refused."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"/{node_name}/set_parameters",
                                         qos_profile=SERVICE_QOS)
        self.endpoints.append(client)
        if not client.wait_for_service(self.timeout):
            raise SuiteUnavailableError(f"no {node_name}/set_parameters service")
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        for name, result in zip(values, self._wait(client.call_async(request)).results,
                                strict=True):
            if not result.successful:
                raise RuntimeError(f"{node_name} refused {name}: {result.reason}")

    def throw(self, goal: ExecuteThrow.Goal,
              simulator: str = "simulator_node") -> ExecuteThrow.Result:
        """One throw through a simulator's execute_throw action."""
        client = self.throw_clients.get(simulator)
        if client is None:
            client = LockedActionClient(self.node, ExecuteThrow, f"/{simulator}/execute_throw")
            self.endpoints.append(client)
            self.throw_clients[simulator] = client
        if not client.wait_for_server(self.timeout):
            raise SuiteUnavailableError(f"no {simulator}/execute_throw action")
        handle = self._wait(client.send_goal_async(goal))
        return self._wait(handle.get_result_async()).result

    def start_recording(self, bag_path: str, recorder: str = "recorder_node") -> str:
        """Start a bag of the recorder's topics; RuntimeError with its reason if refused."""
        response = self._call(StartRecording, f"/{recorder}/start",
                              StartRecording.Request(bag_path=bag_path))
        if not response.success:
            raise RuntimeError(f"{recorder} did not start recording: {response.message}")
        return response.bag_path

    def stop_recording(self, recorder: str = "recorder_node") -> StopRecording.Response:
        """Close the bag; RuntimeError with the reason if it is incomplete."""
        response = self._call(StopRecording, f"/{recorder}/stop", StopRecording.Request())
        if not response.success:
            raise RuntimeError(f"{recorder}'s bag is incomplete: {response.message}")
        return response

    def identify(self, bag_paths: list[str]) -> Identify.Result:
        """The Monte-Carlo node's identify action; RuntimeError with its reason."""
        client = LockedActionClient(self.node, Identify, "identify")
        self.endpoints.append(client)
        if not client.wait_for_server(self.timeout):
            raise SuiteUnavailableError("no identify action (is `throw-cell up` running?)")
        handle = self._wait(client.send_goal_async(Identify.Goal(bag_paths=bag_paths)))
        result = self._wait(handle.get_result_async(), timeout=None,
                            alive=client.server_is_ready).result
        if not result.success:
            raise RuntimeError(f"identify refused: {result.message}")
        return result

    def _call(self, service_type, name: str, request):
        client = self.node.create_client(service_type, name, qos_profile=SERVICE_QOS)
        self.endpoints.append(client)
        if not client.wait_for_service(self.timeout):
            raise SuiteUnavailableError(f"no {name} service")
        return self._wait(client.call_async(request))

    def monte_carlo(self, goal: RunMonteCarlo.Goal,
                    on_feedback: Callable[[RunMonteCarlo.Feedback], None] | None = None):
        """Run a campaign; Ctrl-C cancels it and still returns the partial result."""
        client = LockedActionClient(self.node, RunMonteCarlo, "run_monte_carlo")
        self.endpoints.append(client)
        if not client.wait_for_server(self.timeout):
            raise SuiteUnavailableError("no run_monte_carlo action (is `throw-cell up` running?)")
        feedback = (lambda message: on_feedback(message.feedback)) if on_feedback else None
        handle = self._wait(client.send_goal_async(goal, feedback_callback=feedback))
        if not handle.accepted:
            raise SuiteUnavailableError("run_monte_carlo refused the goal")
        result_future = handle.get_result_async()
        try:  # as long as the campaign takes, while the server is there
            return self._wait(result_future, timeout=None, alive=client.server_is_ready).result
        except KeyboardInterrupt:
            handle.cancel_goal_async()
            return self._wait(result_future).result

    def _wait(self, future, timeout: float | None = -1.0,
              alive: Callable[[], bool] | None = None):
        """The future's result within timeout (None: no limit, while alive() holds)."""
        event = threading.Event()
        future.add_done_callback(lambda _: event.set())
        limit = self.timeout if timeout == -1.0 else timeout
        if limit is None:
            while not event.wait(0.1):
                if alive is not None and not alive():
                    raise SuiteUnavailableError("the server went away before it answered")
        elif not event.wait(limit):
            raise SuiteUnavailableError(f"no answer within {limit} s")
        return future.result()


class ProgressBar:
    """Progress from action feedback: a redrawn line on a terminal, else a line per 10%."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, width: int = 30) -> None:
        self.total, self.stream, self.width = total, stream, width
        self.started = time.monotonic()
        self.terminal = stream.isatty()
        self.shown = -1.0

    def update(self, feedback: RunMonteCarlo.Feedback) -> None:
        done = feedback.trials_done
        now = time.monotonic()
        step = (now - self.shown > 0.1) if self.terminal else (
            done * 10 // max(1, self.total) > self.shown)
        if not step and done != self.total:
            return
        self.shown = now if self.terminal else done * 10 // max(1, self.total)
        filled = int(self.width * done / max(1, self.total))
        rate = done / max(1e-9, now - self.started)
        stats = ("" if math.isnan(feedback.landing_std) else
                 f"  mean {feedback.landing_mean:.4f} m  std {feedback.landing_std:.4f} m")
        line = (f"[{'#' * filled}{'.' * (self.width - filled)}] {done}/{self.total} trials"
                f"  {rate:6.0f}/s{stats}")
        self.stream.write(f"\r{line}" if self.terminal else f"      {line}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.terminal:
            self.stream.write("\n")


def plan_response_summary(response: PlanThrow.Response) -> dict:
    plan = response.plan
    return {
        "success": response.success, "message": response.message,
        "objective": plan.objective, "flight": plan.flight, "landing_x": plan.landing_x,
        "landing_height": plan.landing_height,
        "landing_velocity": list(plan.landing_velocity), "landing_time": plan.landing_time,
        "flight_time": plan.flight_time, "source": plan.source,
        "release_x": plan.release.position.x,
        "release_y": plan.release.position.y, "release_time": plan.release.time,
        "initial_angle_index": plan.initial_angle_index,
        "coulomb_sensitivity": plan.coulomb_sensitivity,
        "predicted_landing_std": plan.predicted_landing_std,
        "second_order_landing_std": plan.second_order_landing_std,
        "peak_torque": list(plan.peak_torque),
        "points": len(plan.efforts) // 3, "planning_time": seconds(plan.planning_time),
        "uncertainty_budget": [{"source": s.source, "label": s.label,
                                "sensitivity": s.sensitivity, "std": s.std,
                                "variance": s.variance, "shift": s.shift, "share": s.share}
                               for s in plan.uncertainty_budget],
        "budget_landing_std": plan.budget_landing_std,
        "budget_landing_shift": plan.budget_landing_shift,
        "budget_rms_error": plan.budget_rms_error,
    }


STATISTICS_FIELDS = (
    "campaign_id", "mode", "complete", "message", "release_x", "trials_done", "trials_failed",
    "model_sources", "landing_mean", "landing_std", "landing_std_low", "landing_std_high",
    "predicted_landing_mean", "predicted_landing_std", "predicted_std_inside",
    "second_order_landing_mean", "second_order_landing_std", "second_order_std_inside")


def monte_carlo_summary(result) -> dict:
    statistics = result.statistics
    return {**{name: getattr(statistics, name) for name in STATISTICS_FIELDS},
            "output_dir": result.output_dir, "bag_path": result.bag_path,
            **({"bag_complete": result.bag_complete, "bag_message": result.bag_message}
               if result.bag_path else {})}
