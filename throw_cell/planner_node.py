"""planner_node: the `plan_throw` service over the sensitivity core.

With aim.from_landings, a target is planned at itself less the mean landing error of
the campaigns thrown at it (`monte_carlo_statistics`, `search.aim`).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.qos import qos_profile_services_default
from rclpy.service_introspection import ServiceIntrospectionState
from std_msgs.msg import Header, String
from visualization_msgs.msg import MarkerArray

from throw_cell.messages import (
    optional,
    plan_markers,
    plan_message,
    plan_samples,
    serialized_plan,
)
from throw_cell.node_support import LATCHED, SERVICE_QOS, CellNode, CellParameters, run
from throw_cell.params import ParameterSpec
from throw_cell.plan_tables import PlanTableStore, default_cache_dir
from throw_interfaces.msg import MonteCarloStatistics, ThrowPlan
from throw_interfaces.srv import PlanThrow
from throw_planner.search.aim import AimBook, aimed_task
from throw_planner.search.planner import FLIGHTS, PlanningError, compile_ahead, plan_throw

INTROSPECTION = {"off": ServiceIntrospectionState.OFF,
                 "metadata": ServiceIntrospectionState.METADATA,
                 "contents": ServiceIntrospectionState.CONTENTS}
NODE_PARAMETERS = (
    ParameterSpec("frame_id", "base_link", "frame of the plan's markers and headers"),
    ParameterSpec("service_introspection", "contents",
                  "plan_throw/_service_event: off, metadata or contents (for recording)",
                  choices=tuple(INTROSPECTION)),
    ParameterSpec("plan_table", True,
                  "hold a plan table over planner.table.* (cached by a hash of the "
                  "parameters; built in the background at start-up under free flight, else "
                  "at the first free-flight request) and plan its targets from it"),
    ParameterSpec("table_cache_dir", "",
                  "folder of the plan table's cache files; empty: $ROS_HOME/throw_cell/"
                  "plan_tables (ROS_HOME defaults to ~/.ros)"),
)


class PlannerNode(CellNode):
    """Plans robust throws on request and latches the last plan and its markers."""

    def __init__(self) -> None:
        super().__init__("planner_node")
        self.parameters = CellParameters(self, NODE_PARAMETERS)
        compile_ahead()  # before the service is offered
        self.plan_publisher = self.create_publisher(ThrowPlan, "throw_plan", LATCHED)
        self.marker_publisher = self.create_publisher(MarkerArray, "throw_markers", LATCHED)
        description = self.parameters.config.description_file
        if description:  # as robot_state_publisher does, for RViz
            self.description_publisher = self.create_publisher(String, "robot_description",
                                                               LATCHED)
            self.description_publisher.publish(String(data=Path(description).read_text()))
        # Reentrant: a slow plan does not hold up a quick one on a multi-threaded executor.
        self.service = self.create_service(PlanThrow, "plan_throw", self.plan_callback,
                                           qos_profile=SERVICE_QOS,
                                           callback_group=ReentrantCallbackGroup())
        self.service.configure_introspection(
            self.get_clock(), qos_profile_services_default,
            INTROSPECTION[self.parameters["service_introspection"]])
        # The campaigns' landings at each target, for aim.from_landings.
        self.aim_book = AimBook(self.parameters["aim.window"])
        self.create_subscription(MonteCarloStatistics, "monte_carlo_statistics", self.landed,
                                 LATCHED)
        self.plan_table = None
        if self.parameters["plan_table"]:
            logger = self.get_logger()
            self.plan_table = PlanTableStore(
                Path(self.parameters["table_cache_dir"] or default_cache_dir()).expanduser(),
                logger.info, logger.warning)
            if self.parameters.config.planner.flight == "free":  # the table's flight
                self.plan_table.prepare(self.parameters.config)
        self.get_logger().info("ready: service plan_throw, topics throw_plan, throw_markers"
                               + (", robot_description" if description else ""))

    def destroy_node(self) -> None:
        if self.plan_table is not None:
            self.plan_table.close()
        super().destroy_node()

    def plan_callback(self, request: PlanThrow.Request,
                      response: PlanThrow.Response) -> PlanThrow.Response:
        config = self.parameters.config
        try:
            task, options = self.task_of(request, config.task)
            task, aim = aimed_task(self.aim_book, task, self.parameters["aim.from_landings"],
                                   options["release_x"])
            plan = self.table_plan(config, task, options) or plan_throw(
                config.arm, task, config.planner, config.uncertainty, **options)
        except ValueError as error:  # PlanningError included
            kind = "no plan" if isinstance(error, PlanningError) else "bad request"
            response.success, response.message = False, f"{kind}: {error}"
            self.get_logger().warning(f"plan_throw refused: {response.message}")
            return response
        header = Header(stamp=self.get_clock().now().to_msg(),
                        frame_id=self.parameters["frame_id"])
        response.plan = plan_message(plan, task, config.arm, header,
                                     points=not request.compact,
                                     drive_limits=config.drive_limits)
        response.plan.landing_x = aim.target  # aimed at landing_x + aim_correction
        response.plan.aim_correction, response.plan.aim_throws = task.landing_x - aim.target, (
            aim.throws)
        response.success = True
        response.message = (f"release x = {plan.release_x:.4f} m, I_init = "
                            f"{response.plan.initial_angle_index:.2f}, dx_l/dmu_c = "
                            f"{response.plan.coulomb_sensitivity:.4f}")
        if aim.throws:
            response.message += (f"; aimed {response.plan.aim_correction * 1e3:+.1f} mm off "
                                 f"the target ({aim.throws} landings)")
        if self.plan_table is not None and self.plan_table.failure:
            response.message += f"; planned cold: {self.plan_table.failure}"
        # the latched plan has its points: a compact one's are written into its bytes
        self.plan_publisher.publish(
            serialized_plan(response.plan, *plan_samples(plan, config.arm))
            if request.compact else response.plan)
        self.marker_publisher.publish(plan_markers(plan, task, config.arm.gravity, header))
        self.get_logger().info(f"planned ({plan.objective}, {plan.source}): {response.message} "
                               f"in {plan.planning_time * 1e3:.0f} ms")
        return response

    def landed(self, statistics: MonteCarloStatistics) -> None:
        """A campaign's landings at its target, against the x its plan aimed at."""
        if statistics.complete and math.isfinite(statistics.target_x):
            self.aim_book.window = self.parameters["aim.window"]
            self.aim_book.record(statistics.target_x, statistics.target_height,
                                 statistics.aimed_x, statistics.landing_mean,
                                 statistics.landing_std,
                                 statistics.trials_done - statistics.trials_failed)

    def table_plan(self, config, task, options: dict):
        """The plan table's plan for a free-flight target it covers, else None."""
        if (self.plan_table is None or options["release_x"] is not None
                or "release_x_range" in options):
            return None
        return self.plan_table.plan(config, task, options["objective"],
                                    options["flight"] or config.planner.flight)

    @staticmethod
    def task_of(request: PlanThrow.Request, default) -> tuple:
        """The task and planner options of a request; empty fields keep the defaults."""
        numbers = [request.landing_x, *request.landing_height, *request.landing_velocity,
                   *request.landing_time, *request.release_x, *request.release_x_range]
        if not all(math.isfinite(v) for v in numbers):
            raise ValueError("request fields must be finite (got NaN or inf)")
        changes = {}
        if len(request.landing_velocity) == 2:
            changes["landing_velocity"] = tuple(request.landing_velocity)
        elif len(request.landing_velocity) != 0:
            raise ValueError("landing_velocity must be empty or [vx, vy]")
        if request.landing_time:
            changes["landing_time"] = request.landing_time[0]
        if request.flight and request.flight not in FLIGHTS:
            raise ValueError(f"flight must be empty, {' or '.join(FLIGHTS)}; "
                             f"got {request.flight!r}")
        fixed = bool(request.landing_velocity or request.landing_time)
        if fixed and request.flight == "free":
            raise ValueError("a free flight is chosen by the planner: give no landing_velocity "
                             "or landing_time with it")
        options = {"objective": request.objective or None,
                   "release_x": optional(request.release_x),
                   "flight": "fixed" if fixed else request.flight or None}
        if len(request.release_x_range) == 2:
            options["release_x_range"] = tuple(request.release_x_range)
        elif len(request.release_x_range) != 0:
            raise ValueError("release_x_range must be empty or [min, max]")
        target = default.aimed_at(request.landing_x, optional(request.landing_height))
        return dataclasses.replace(target, **changes), options


def main(args: list[str] | None = None) -> int:
    # A plan's response and its two latched messages go out at once, not through Fast
    # DDS's sending thread, which a response would wait to wake (about half the round trip
    # of a compact plan).
    return run(PlannerNode, "planner_node", args, threads=4, publication="SYNCHRONOUS")


if __name__ == "__main__":
    sys.exit(main())
