"""monte_carlo_node: the `run_monte_carlo` and `identify` actions.

Mode `batch` throws every trial in-process with the batch plant; mode `simulator`
sends the trials to simulator nodes over their `execute_trials` actions,
`trials_per_goal` a goal and `goals_per_simulator` goals ahead on each, so a campaign
spreads over processes and hosts. Trial k gets the same perturbation in both modes:
theta(0) and mu_c as in the paper, and with the goal's `model_sources` every other
source with a std of the node's `uncertainty.*`.
Each campaign writes trials.csv and summary.json to its own folder, and is recorded
when the goal asks for it. `identify` fits the arm to the throws of recorded bags and
answers with the parameters to set on the planner.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
import traceback
from array import array
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from std_msgs.msg import Header

from throw_cell.calibration import identify_bags
from throw_cell.messages import (
    compact_torques,
    fill_fields,
    identify_result,
    model_perturbation,
    optional,
)
from throw_cell.node_support import (
    LATCHED,
    SERVICE_QOS,
    CellNode,
    CellParameters,
    LockedActionClient,
    LockedActionServer,
    publish_stream,
    run,
)
from throw_cell.params import SPECS, ParameterSpec
from throw_cell.simulator_node import STREAM_QOS
from throw_cell.trial_dispatch import Simulator, SimulatorClients, TrialDispatch
from throw_interfaces.action import ExecuteTrials, Identify, RunMonteCarlo
from throw_interfaces.msg import Landing, ModelPerturbation, MonteCarloStatistics
from throw_interfaces.srv import StartRecording, StopRecording
from throw_planner.model.servo import with_gain_scale
from throw_planner.search.aim import AimBook, aimed_task
from throw_planner.search.planner import FLIGHTS, compile_ahead, plan_throw
from throw_sim import kernel
from throw_sim.model_trials import check_model_draws
from throw_sim.montecarlo import (
    MonteCarloResult,
    Perturbations,
    campaign_summary,
    draw_perturbations,
    run_monte_carlo,
    write_trials_csv,
)
from throw_sim.plant import TRIAL_FIELDS, ThrowOutcome, TorqueProgram

MODES = ("simulator", "batch")
CLIENT_SETTLE_PERIOD = 1.0  # [s] how often idle simulator clients are told to stop listening
NODE_PARAMETERS = (
    ParameterSpec("simulators", ["simulator_node"],
                  "simulator node names; mode simulator spreads trials over all of them",
                  fixed_length=False),
    ParameterSpec("output_dir", "results/montecarlo",
                  "campaign folders (trials.csv, summary.json, bag) go here"),
    ParameterSpec("recorder", "recorder_node", "recorder node started for goals with record"),
    ParameterSpec("max_trials", 1_000_000, "goals asking for more trials are refused",
                  1, 100_000_000),
    ParameterSpec("batch_chunk", 500, "batch-mode trials per step (feedback, cancel)",
                  1, 1_000_000),
    ParameterSpec("histogram_bins", 40, "bins of the landing histogram", 1, 10_000),
    ParameterSpec("server_timeout", 5.0,
                  "how long to wait for a simulator or the recorder to answer [s]", 0.1, 600.0),
    ParameterSpec("recorder_stop_timeout", 15.0,
                  "how long a recorder's stop may take: it writes what is still arriving "
                  "(its max_settle_time) [s]", 0.1, 600.0),
    # 400 trials through two simulators, not recorded (one hour): a trial a goal, 4 ahead,
    # 192 trials/s; 10 a goal, 2 ahead, 543/s; 25 or 50, 2 or 4 ahead, 693-700/s.
    # Recorded, the recorder bounds it: 81, 110 and 113-119/s.
    ParameterSpec("goals_per_simulator", 2, "goals sent ahead to each simulator", 1, 100),
    ParameterSpec("trials_per_goal", 25, "trials in each goal to a simulator (its "
                  "execute_trials action; a lost simulator's goals go whole to the others)",
                  1, 10_000),
    ParameterSpec("simulator_timeout", 3.0,
                  "a simulator with trials that sends nothing for this long is lost; its "
                  "trials go to the other simulators [s]", 0.1, 3600.0),
)


class CampaignError(ValueError):
    """A goal that cannot run; the message says why."""


class MonteCarloNode(CellNode):
    """Runs Monte-Carlo campaigns of a plan, in-process or through simulators."""

    def __init__(self) -> None:
        super().__init__("monte_carlo_node")
        self.parameters = CellParameters(self, NODE_PARAMETERS)
        # the planner's and the plant's kernels, loaded before the action is offered: the
        # first campaign must not wait for them
        compile_ahead()
        kernel.compile_ahead()
        self.group = ReentrantCallbackGroup()
        self.statistics_publisher = self.create_publisher(
            MonteCarloStatistics, "monte_carlo_statistics", LATCHED)
        self.landing_publisher = self.create_publisher(Landing, "landing", STREAM_QOS)
        self.simulators = SimulatorClients(lambda name: LockedActionClient(
            self, ExecuteTrials, f"/{name.strip('/')}/execute_trials",
            callback_group=self.group))
        for name in self.parameters["simulators"]:  # discovered before the first campaign
            self.simulators.client(name)
        self.create_timer(CLIENT_SETTLE_PERIOD, lambda: self.simulators.settle(time.monotonic()),
                          self.group)
        self.start_client = self.create_client(
            StartRecording, f"/{self.parameters['recorder']}/start",
            qos_profile=SERVICE_QOS, callback_group=self.group)
        self.stop_client = self.create_client(
            StopRecording, f"/{self.parameters['recorder']}/stop",
            qos_profile=SERVICE_QOS, callback_group=self.group)
        self.campaigns = 0
        self.aim_book = AimBook(self.parameters["aim.window"])  # its campaigns' landings
        self.action_server = LockedActionServer(
            self, RunMonteCarlo, "run_monte_carlo", self.execute,
            goal_callback=lambda _: GoalResponse.ACCEPT,
            cancel_callback=lambda _: CancelResponse.ACCEPT, callback_group=self.group)
        self.identify_server = LockedActionServer(
            self, Identify, "identify", self.identify,
            goal_callback=lambda _: GoalResponse.ACCEPT,
            cancel_callback=lambda _: CancelResponse.REJECT, callback_group=self.group)
        self.get_logger().info("ready: actions run_monte_carlo, identify, topic "
                               "monte_carlo_statistics")

    # -------------------------------------------------------------- identify
    def identify(self, goal_handle) -> Identify.Result:
        """The identify action: the arm of the recorded bags, for the planner's
        set_parameters (`calibration.identify_bags`)."""
        bags = [Path(path) for path in goal_handle.request.bag_paths]

        def progress(read: int, total: int) -> None:
            goal_handle.publish_feedback(Identify.Feedback(
                bags_read=read, bags_total=total, phase="fitting" if read == total
                else "reading"))

        try:
            identification = identify_bags(self.parameters.config.arm, bags, progress)
        except ValueError as error:  # a bag it cannot use, data that determine nothing
            self.get_logger().warning(f"identify refused: {error}")
            goal_handle.abort()
            return Identify.Result(success=False, message=str(error))
        self.get_logger().info(f"identified the arm from {identification.throws} throws of "
                               f"{len(bags)} bags")
        goal_handle.succeed()
        return identify_result(identification, [str(bag) for bag in bags])

    # -------------------------------------------------------------- campaign
    def execute(self, goal_handle) -> RunMonteCarlo.Result:
        """The action's callback: a campaign, and a reason for the client whatever happens."""
        try:
            return self.run_campaign(goal_handle)
        except Exception as error:  # a bug; the client must still learn what went wrong
            self.get_logger().error(f"campaign failed:\n{traceback.format_exc()}")
            goal = goal_handle.request
            result = RunMonteCarlo.Result(statistics=MonteCarloStatistics(
                mode=goal.mode, trials_requested=goal.trials,
                message=f"internal error: {type(error).__name__}: {error}"))
            if goal_handle.is_active:
                goal_handle.abort()
            return result

    def run_campaign(self, goal_handle) -> RunMonteCarlo.Result:
        goal = goal_handle.request
        self.campaigns += 1
        campaign_id = datetime.now(UTC).strftime("mc_%Y%m%dT%H%M%S") + (
            f"_{self.campaigns:03d}")
        result = RunMonteCarlo.Result()
        statistics = MonteCarloStatistics(campaign_id=campaign_id, mode=goal.mode,
                                          trials_requested=goal.trials,
                                          model_sources=goal.model_sources,
                                          target_x=math.nan, target_height=math.nan,
                                          aimed_x=math.nan)
        try:
            mode, friction = self.check_goal(goal)
            config = self.parameters.config
            task = config.task.aimed_at(optional(goal.landing_x), optional(goal.landing_height))
            task, aim = aimed_task(self.aim_book, task, self.parameters["aim.from_landings"],
                                   optional(goal.release_x))
            arm = with_gain_scale(config.arm, optional(goal.gain_scale))
            plan = plan_throw(arm, task, config.planner, config.uncertainty,
                              objective=goal.objective or None,
                              release_x=optional(goal.release_x),
                              flight=goal.flight or None)
            perturbations = draw_perturbations(
                goal.trials, goal.initial_angle_std, friction, goal.seed,
                config.uncertainty if goal.model_sources else None)
            program = TorqueProgram.of_plan(plan)
            if goal.model_sources:
                check_model_draws(arm, program, perturbations.model)
            folder = Path(self.parameters["output_dir"]) / campaign_id
            folder.mkdir(parents=True, exist_ok=True)
        except (ValueError, OSError) as error:
            statistics.message = (f"refused: {error}" if isinstance(error, ValueError) else
                                  f"cannot create {error.filename}: {error.strerror}")
            self.get_logger().warning(f"{campaign_id}: {statistics.message}")
            goal_handle.abort()
            result.statistics = statistics
            return result

        result.output_dir = str(folder.resolve())
        self.get_logger().info(f"{campaign_id}: {goal.trials} trials, mode {mode}, release x "
                               f"{plan.release_x:.4f} m ({plan.objective})")
        try:
            if goal.record:
                result.bag_path = self.start_recording(
                    folder / "bag", self.parameters["simulators"] if mode == "simulator" else [])
            run_trials = self.run_batch if mode == "batch" else self.run_simulators
            outcome, done, reason, notes, thrown_by = run_trials(goal_handle, arm, plan,
                                                                 program, perturbations)
        except CampaignError as error:
            outcome, done, reason, notes = None, np.zeros(goal.trials, bool), str(error), []
            thrown_by = []
        except BaseException:
            self.stop_recording_of(result)
            raise

        # The trials that are done (all of them for a complete campaign) and their numbers.
        finished = MonteCarloResult(perturbations, outcome).subset(done) if outcome else None
        summary = (campaign_summary(plan, finished, plan.flight.landing_x, arm,
                                    self.parameters.config.drive_limits)
                   if finished else None)
        self.fill_statistics(statistics, plan, finished, summary, done, reason, notes)
        result.statistics = statistics
        result.landings = (outcome.landing_x.tolist() if outcome
                           else [math.nan] * goal.trials)
        if finished is not None:
            try:
                self.write_outputs(folder, finished, summary, done, statistics,
                                   [thrown_by[k] for k in np.flatnonzero(done)])
            except OSError as error:  # a full disk: the campaign's files are not complete
                statistics.complete = False
                statistics.message = "; ".join(filter(None, [
                    statistics.message, f"trials.csv and summary.json in {folder} not "
                    f"written: {error.strerror or error}"]))
        if not goal.release_x:  # a campaign at a target: its landings against the aim
            statistics.target_x, statistics.target_height = aim.target, task.landing_height
            statistics.aimed_x = plan.flight.landing_x
            if statistics.complete:
                self.aim_book.window = self.parameters["aim.window"]
                self.aim_book.record(aim.target, task.landing_height, statistics.aimed_x,
                                     statistics.landing_mean, statistics.landing_std,
                                     statistics.trials_done - statistics.trials_failed)
        self.statistics_publisher.publish(statistics)
        self.stop_recording_of(result)  # after the statistics, so that the bag has them
        self.get_logger().info(
            f"{campaign_id}: {statistics.trials_done} trials, mean "
            f"{statistics.landing_mean:.4f} m, std {statistics.landing_std:.4f} m "
            f"(predicted {statistics.predicted_landing_std:.4f} m, second order "
            f"{statistics.second_order_landing_std:.4f} m)"
            + (f"; {statistics.message}" if statistics.message else ""))
        if goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif statistics.complete:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

    def check_goal(self, goal) -> tuple[str, float | tuple[float, float]]:
        mode = goal.mode or "batch"
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {goal.mode!r}")
        if goal.trials <= 0:
            raise ValueError("trials must be positive")
        if goal.trials > self.parameters["max_trials"]:
            raise ValueError(f"trials {goal.trials} exceeds max_trials "
                             f"{self.parameters['max_trials']}")
        numbers = [goal.initial_angle_std, *goal.coulomb_friction, *goal.release_x,
                   *goal.landing_x, *goal.landing_height]
        if not all(math.isfinite(v) for v in numbers):
            raise ValueError("goal fields must be finite (got NaN or inf)")
        friction = list(goal.coulomb_friction) or [0.0]
        # the ranges of the uncertainty parameters
        for goal_field, values, name in (
                ("initial_angle_std", [goal.initial_angle_std], "uncertainty.initial_angle_std"),
                ("coulomb_friction", friction, "uncertainty.coulomb_friction")):
            if max(values) > SPECS[name].maximum:
                raise ValueError(f"{goal_field} must be at most {SPECS[name].maximum}, got "
                                 f"{max(values)}")
        if goal.flight and goal.flight not in FLIGHTS:
            raise ValueError(f"flight must be empty, {' or '.join(FLIGHTS)}; "
                             f"got {goal.flight!r}")
        return mode, friction[0] if len(friction) == 1 else tuple(friction)

    # ----------------------------------------------------------------- modes
    def run_batch(self, goal_handle, arm, plan, program, perturbations):
        """In-process batch plant, a chunk at a time."""
        substeps = self.parameters.config.substeps
        chunk = self.parameters["batch_chunk"]
        trials = perturbations.trials
        outcome = empty_outcome(trials)
        done = np.zeros(trials, bool)
        for start in range(0, trials, chunk):
            if goal_handle.is_cancel_requested:
                return outcome, done, "canceled", [], ["batch"] * trials
            part = slice(start, min(start + chunk, trials))
            piece = run_monte_carlo(arm, program, perturbations.subset(part), substeps,
                                    plan.flight.landing_height, self.parameters.config.plant,
                                    np.arange(part.start, part.stop),
                                    self.parameters.config.drive_limits)
            store(outcome, part, piece.outcome)
            done[part] = True
            for k in range(part.start, part.stop):
                publish_stream(self.landing_publisher, self.landing_message(
                    k, outcome, perturbations, plan.flight.landing_height), self.get_logger())
            self.feedback(goal_handle, outcome, done, part.stop, part.stop - part.start)
        return outcome, done, "", [], ["batch"] * trials

    def run_simulators(self, goal_handle, arm, plan, program, perturbations):
        """Every trial through a simulator's execute_trials; lost simulators' trials move."""
        with self.simulators.in_use():
            names = self.parameters["simulators"]
            deadline = time.monotonic() + self.parameters["server_timeout"]
            simulators = [Simulator(name, self.simulators.client(name)) for name in names]
            ready = [s for s in simulators
                     if s.client.wait_for_server(max(0.0, deadline - time.monotonic()))]
            if not ready:
                raise CampaignError("no simulator answered: " + ", ".join(names))
            torques = compact_torques(program.in_joint_values(arm))
            torques.update(controller_kp=list(arm.servo.kp), controller_kd=list(arm.servo.kd))

            def goal_of(trials: list[int]) -> ExecuteTrials.Goal:
                return ExecuteTrials.Goal(
                    **torques, landing_height=plan.flight.landing_height, trial_ids=trials,
                    initial_offsets=array("d", perturbations.initial_offset[trials].tobytes()),
                    coulomb_frictions=array("d", perturbations.coulomb_friction[
                        trials].tobytes()),
                    models=[trial_model(perturbations, k) for k in trials]
                    if perturbations.model else [])

            outcome = empty_outcome(perturbations.trials)
            done = np.zeros(perturbations.trials, bool)
            dispatch = TrialDispatch(ready, goal_of, outcome, done,
                                     self.parameters["goals_per_simulator"],
                                     self.parameters["simulator_timeout"], self.get_logger(),
                                     lambda count, completed: self.feedback(
                                         goal_handle, outcome, done, count, completed),
                                     self.parameters["trials_per_goal"])
            reason = dispatch.run(lambda: goal_handle.is_cancel_requested)
            notes = [f"{s.name} did not answer within server_timeout; not used"
                     for s in simulators if s not in ready] + dispatch.notes
            if goal_handle.is_cancel_requested:
                reason = "canceled"
            return outcome, done, reason, notes, dispatch.thrown_by

    # ------------------------------------------------------------- recording
    def start_recording(self, bag: Path, simulators: list[str]) -> str:
        """Start the recorder's bag; it answers once the streams of the simulators in the
        graph arrive there (those down are not waited for: they get no trials either)."""
        if not self.start_client.wait_for_service(self.parameters["server_timeout"]):
            raise CampaignError(f"record requested but {self.parameters['recorder']} "
                                "does not answer")
        up = [name for name in simulators if self.simulators.client(name).server_is_ready()]
        response = self.call(self.start_client,
                             StartRecording.Request(bag_path=str(bag), publishers=up))
        if not response.success:
            raise CampaignError(f"recorder refused: {response.message}")
        return response.bag_path

    def stop_recording_of(self, result: RunMonteCarlo.Result) -> None:
        """Close the campaign's bag; the result says whether it holds everything."""
        if not result.bag_path:
            return
        try:
            response = self.call(self.stop_client, StopRecording.Request(),
                                 self.parameters["recorder_stop_timeout"])
            result.bag_complete, result.bag_message = response.success, (
                "" if response.success else response.message)
        except CampaignError as error:
            result.bag_complete, result.bag_message = False, f"bag not closed: {error}"
        if not result.bag_complete:
            self.get_logger().error(f"recording {result.bag_path}: {result.bag_message}")

    def call(self, client, request, timeout: float | None = None):
        if not client.service_is_ready():
            raise CampaignError(f"{client.srv_name} is not available")
        event = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: event.set())
        timeout = self.parameters["server_timeout"] if timeout is None else timeout
        if not event.wait(timeout):
            raise CampaignError(f"{client.srv_name} did not answer within {timeout} s")
        return future.result()

    # ---------------------------------------------------------------- output
    def feedback(self, goal_handle, outcome: ThrowOutcome, done: np.ndarray, count: int,
                 completed: int) -> None:
        """Progress when the last `completed` of the `count` trials done pass a 1% mark of
        the campaign, and at its end."""
        step = max(1, len(done) // 100)
        if count // step == (count - completed) // step and count != len(done):
            return
        landed = outcome.landing_x[done & ~outcome.failed]
        goal_handle.publish_feedback(RunMonteCarlo.Feedback(
            trials_done=count, landing_mean=float(np.mean(landed)) if landed.size else math.nan,
            landing_std=float(np.std(landed, ddof=1)) if landed.size > 1 else math.nan))

    def fill_statistics(self, statistics, plan, finished, summary, done, reason,
                        notes) -> None:
        statistics.header = Header(stamp=self.get_clock().now().to_msg())
        statistics.release_x = plan.release_x
        statistics.trials_done = int(done.sum())
        statistics.complete = bool(done.all()) and not reason
        statistics.message = "; ".join([reason, *notes] if reason else notes)
        if finished is None:
            return
        statistics.trials_failed = summary["failed_trials"]
        fill_fields(statistics, summary, (
            "landing_mean", "landing_std", "landing_std_low", "landing_std_high",
            "predicted_landing_mean", "predicted_landing_std", "predicted_std_inside",
            "second_order_landing_mean", "second_order_landing_std",
            "second_order_std_inside", "landing_prediction_mean", "landing_prediction_std",
            "prediction_std_inside"))
        if finished.succeeded.size:
            counts, edges = np.histogram(finished.succeeded, self.parameters["histogram_bins"])
            statistics.histogram_counts = counts.tolist()
            statistics.histogram_edges = edges.tolist()

    def write_outputs(self, folder: Path, finished, summary, done, statistics,
                      thrown_by: list[str]) -> None:
        write_trials_csv(folder / "trials.csv", finished, np.flatnonzero(done), thrown_by)
        summary = {**summary, "campaign_id": statistics.campaign_id, "mode": statistics.mode,
                   "trials_requested": statistics.trials_requested,
                   "trials_done": statistics.trials_done, "complete": statistics.complete,
                   "message": statistics.message}
        (folder / "summary.json").write_text(json.dumps(summary, indent=2))

    def landing_message(self, k: int, outcome: ThrowOutcome, perturbations,
                        landing_height: float) -> Landing:
        failed = bool(outcome.failed[k])
        return Landing(
            header=Header(stamp=self.get_clock().now().to_msg()), trial_id=k,
            landing_height=landing_height,
            success=not failed, message="the trial failed" if failed else "",
            landing_x=float(outcome.landing_x[k]), flight_time=float(outcome.flight_time[k]),
            initial_offset=perturbations.initial_offset[k].tolist(),
            coulomb_friction=float(perturbations.coulomb_friction[k]),
            model=trial_model(perturbations, k))


def trial_model(perturbations: Perturbations, k: int) -> ModelPerturbation:
    """Trial k's model errors as a message (zeros for a campaign of the paper's two)."""
    return model_perturbation({source: values[k]
                               for source, values in perturbations.model.items()})


def empty_outcome(trials: int) -> ThrowOutcome:
    nan = np.full(trials, np.nan)
    return ThrowOutcome(np.full((trials, 2), np.nan), np.full((trials, 2), np.nan), nan.copy(),
                        nan.copy(), np.zeros(trials, bool))


def store(outcome: ThrowOutcome, part: slice, piece: ThrowOutcome) -> None:
    for name in TRIAL_FIELDS:
        getattr(outcome, name)[part] = getattr(piece, name)


def main(args: list[str] | None = None) -> int:
    return run(MonteCarloNode, "monte_carlo_node", args, threads=4)


if __name__ == "__main__":
    sys.exit(main())
