"""Trials of a campaign spread over simulator action servers (ROS-free logic).

The trials go out in goals of `trials_per_goal` each (a simulator's `execute_trials`
action), so the cell spends its time on the throws rather than on one goal's exchange
a trial. The Monte-Carlo node hands this dispatcher one action client per simulator; the
dispatcher only uses what an rclpy ActionClient offers (send_goal_async with
feedback, futures with done callbacks, server_is_ready), so it is tested with
stand-in clients and no DDS (test/test_trial_dispatch.py). Between campaigns the
clients do not listen (`SimulatorClients`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from throw_sim.plant import ThrowOutcome

# [s] a lost simulator's goals that finished this long before it was last heard are thrown
# again: their results came, but what it published just before them (landings, joint
# states, sent after the result by DDS's sending thread) may not have left its host
DELIVERY_WINDOW = 1.0
GOAL_ATTEMPTS = 3  # requests for a trial's goal before a simulator that answers none is lost
GRAPH_GRACE = 1.0  # [s] a simulator whose action server is out of the graph this long is
# lost (discovery can hide a live server for a moment: a machine that stalled every node)
UNANSWERED_GRACE = 10.0  # [s] after the last campaign, a client whose requests are not all
# answered stops listening all the same (a killed simulator answers none)


class SimulatorClients:
    """The simulators' action clients by name, listening only while a campaign uses them
    and until their last requests are answered.

    A client that listens is in its node's wait set, and every client of a server gets
    the status and feedback of every goal: an idle Monte-Carlo node spent more CPU on
    each throw that another client sent than the simulator did. Each client is made once
    (by `make`, an rclpy ActionClient with LockedActionClient's `listen` and `quiet`), so
    that it is discovered long before its campaign; `settle` is called periodically.
    """

    def __init__(self, make: Callable[[str], Any]) -> None:
        self.make = make
        self.clients: dict[str, Any] = {}
        self.campaigns = 0  # running campaigns that use the clients
        self.last_ended = -math.inf  # [monotonic s]
        self.lock = threading.Lock()

    def client(self, name: str) -> Any:
        """The client of simulator `name`, made on the first call."""
        with self.lock:
            if name not in self.clients:
                self.clients[name] = self.make(name)
                self.clients[name].listen(self.campaigns > 0)
            return self.clients[name]

    @contextmanager
    def in_use(self) -> Iterator[None]:
        """Every client listens while a campaign runs in this context."""
        with self.lock:
            self.campaigns += 1
            for client in self.clients.values():
                client.listen(True)
        try:
            yield
        finally:
            with self.lock:
                self.campaigns -= 1
                self.last_ended = time.monotonic()

    def settle(self, now: float) -> None:
        """With no campaign running, the quiet clients stop listening (all of them, once
        UNANSWERED_GRACE has passed since the last campaign ended)."""
        with self.lock:
            if self.campaigns:
                return
            for client in self.clients.values():
                if now - self.last_ended > UNANSWERED_GRACE or client.quiet():
                    client.listen(False)


@dataclass(eq=False)
class Simulator:
    """One simulator's part in a campaign: its goals in flight (by their index among the
    campaign's goals) and when it last spoke."""

    name: str
    client: Any  # an rclpy ActionClient of ExecuteTrials (LockedActionClient)
    in_flight: set[int] = field(default_factory=set)  # goals sent to it
    accepted: dict[int, Any] = field(default_factory=dict)  # of those, its goal handles
    # The others, whose goal it has not answered yet: (requests sent, when the last went).
    requested: dict[int, tuple[int, float]] = field(default_factory=dict)
    last_heard: float = 0.0
    answered: bool = False  # it has answered a goal request of this campaign
    out_of_graph_since: float | None = None  # [monotonic s] while its server is not seen
    finished: dict[int, float] = field(default_factory=dict)  # goal: when its result came
    lost: bool = False


class TrialDispatch:
    """Trials spread over simulators in goals of `trials_per_goal` trials (`goal_of` makes
    a goal of trial indices; its result's `landings` are theirs, in order),
    `per_simulator` goals in flight on each; `progress(count, completed)` hears each
    finished goal: the trials done with it, and how many it completed.

    A simulator is lost when its action server is out of the ROS graph for GRAPH_GRACE,
    or when it sends nothing (goal response, feedback, result) for `silence_limit`
    seconds while it runs trials it accepted: its goals go back, whole, to the queue for
    the others. A goal request it has not answered within `silence_limit` is sent again if
    it has answered none yet (DDS drops the answers of a node that has only just
    started until discovery completes; the node never runs such a goal), and it is
    lost when it answers none of GOAL_ATTEMPTS requests; one that has answered others
    is lost at once (killed just after a result, it has only requests in flight).
    Late answers of a lost simulator, or to a repeated request, are ignored, and a
    goal they accepted is canceled, as are the goals of a simulator given up: a
    simulator that was only slow must not throw those trials a second time. The
    campaign ends when every trial is done, when it is canceled (after the trials in
    flight), or when no simulator is left.
    """

    def __init__(self, simulators: list[Simulator], goal_of: Callable[[list[int]], Any],
                 outcome: ThrowOutcome, done: np.ndarray, per_simulator: int,
                 silence_limit: float, logger, progress: Callable[[int, int], None],
                 trials_per_goal: int = 1) -> None:
        self.simulators, self.goal_of = simulators, goal_of
        self.outcome, self.done = outcome, done
        self.per_simulator, self.silence_limit = per_simulator, silence_limit
        self.logger, self.progress = logger, progress
        self.goals = [list(range(first, min(first + trials_per_goal, len(done))))
                      for first in range(0, len(done), trials_per_goal)]
        self.pending = deque(range(len(self.goals)))
        self.owner: dict[int, Simulator] = {}
        self.thrown_by = [""] * len(done)  # the simulator whose landing of a trial counts
        self.lock = threading.Lock()
        self.stopping = False
        self.notes: list[str] = []
        self.superfluous: list[Any] = []  # goal handles to cancel, outside the lock

    def run(self, canceled: Callable[[], bool], poll: float = 0.05) -> str:
        """Dispatch until the campaign ends; the reason it is incomplete, or ''."""
        self.fill()
        while True:
            time.sleep(poll)
            with self.lock:
                self.stopping = self.stopping or canceled()
                resend = [(simulator, k) for simulator in self.alive()
                          for k in self.check(simulator, time.monotonic())]
                if not self.alive():
                    ended = (f"no simulator left; {int(self.done.sum())} of "
                             f"{len(self.done)} trials done")
                elif not self.owner and (self.stopping or not self.pending):
                    ended = ""
                else:
                    ended = None
            self.cancel_superfluous()
            if ended is not None:
                return ended
            for simulator, k in resend:
                self.send(simulator, k)
            self.fill()  # survivors take the trials of the lost

    def check(self, simulator: Simulator, now: float) -> list[int]:
        """With the lock held: lose the simulator, or the trials to request again."""
        if simulator.in_flight and not simulator.client.server_is_ready():
            if simulator.out_of_graph_since is None:
                simulator.out_of_graph_since = now
            if now - simulator.out_of_graph_since >= GRAPH_GRACE:
                self.lose(simulator, f"its action server left the ROS graph "
                                     f"({now - simulator.out_of_graph_since:.1f} s ago)")
                return []
        else:
            simulator.out_of_graph_since = None
        silent = now - simulator.last_heard
        if simulator.accepted and silent > self.silence_limit:
            self.lose(simulator, f"nothing heard for {silent:.1f} s")
            return []
        unanswered = [u for u, (_, sent) in simulator.requested.items()
                      if now - sent > self.silence_limit]
        if unanswered and simulator.answered:  # past discovery: it is gone (killed)
            u = unanswered[0]
            self.lose(simulator, f"no answer to its goal request for {self.named(u)} in "
                                 f"{now - simulator.requested[u][1]:.1f} s, after it "
                                 "answered others")
            return []
        exhausted = [u for u in unanswered if simulator.requested[u][0] >= GOAL_ATTEMPTS]
        if exhausted:
            self.lose(simulator, f"it answered none of {GOAL_ATTEMPTS} goal requests for "
                                 f"{self.named(exhausted[0])}")
            return []
        for u in unanswered:
            attempts, sent = simulator.requested[u]
            self.logger.warning(f"{self.named(u)}: {simulator.name} has not answered its goal "
                                f"request for {now - sent:.1f} s; sending it again (request "
                                f"{attempts + 1} of {GOAL_ATTEMPTS})")
        return unanswered

    def named(self, u: int) -> str:
        """Goal u's trials for a log line."""
        return f"trials {trial_runs(self.goals[u])}"

    def alive(self) -> list[Simulator]:
        return [s for s in self.simulators if not s.lost]

    def fill(self) -> None:
        for simulator in self.alive():
            while self.dispatch(simulator):
                pass

    def dispatch(self, simulator: Simulator) -> bool:
        """Send the next goal to the simulator if it has room; whether one was sent."""
        with self.lock:
            if (self.stopping or not self.pending or simulator.lost
                    or len(simulator.in_flight) >= self.per_simulator):
                return False
            u = self.pending.popleft()
            if not simulator.accepted:
                simulator.last_heard = time.monotonic()  # its silence counts from now
            simulator.in_flight.add(u)
            self.owner[u] = simulator
        self.send(simulator, u)
        return True

    def send(self, simulator: Simulator, u: int) -> None:
        """A goal request for goal u (again, if an earlier one went unanswered)."""
        with self.lock:
            if self.owner.get(u) is not simulator or u in simulator.accepted:
                return
            attempts, _ = simulator.requested.get(u, (0, 0.0))
            simulator.requested[u] = (attempts + 1, time.monotonic())
        future = simulator.client.send_goal_async(
            self.goal_of(self.goals[u]), feedback_callback=lambda _: self.heard(simulator))
        future.add_done_callback(lambda f: self.answered(simulator, u, f))

    @staticmethod
    def heard(simulator: Simulator) -> None:
        simulator.last_heard = time.monotonic()

    def answered(self, simulator: Simulator, u: int, future) -> None:
        """The simulator's goal response for goal u."""
        handle = future.result()
        with self.lock:
            self.heard(simulator)
            simulator.answered = True
            late = self.owner.get(u) is not simulator or u in simulator.accepted
            if not late:
                del simulator.requested[u]
                if handle.accepted:
                    simulator.accepted[u] = handle
            elif handle.accepted:  # a lost simulator's, or a repeated request's
                self.logger.warning(f"{self.named(u)}: {simulator.name} accepted a goal "
                                    "request that was sent again or given up; canceling "
                                    "that goal")
                self.superfluous.append(handle)
        if late:
            self.cancel_superfluous()
            return
        if not handle.accepted:
            self.complete(simulator, u, None)
            return
        handle.get_result_async().add_done_callback(
            lambda result: self.complete(simulator, u, result.result().result.landings))

    def complete(self, simulator: Simulator, u: int, landings: list | None) -> None:
        """Goal u's landings (None, or not one a trial: its trials failed)."""
        trials = self.goals[u]
        with self.lock:
            if self.owner.get(u) is not simulator:
                return  # a lost simulator's late answer: the trials went elsewhere
            del self.owner[u]
            simulator.in_flight.discard(u)
            simulator.accepted.pop(u, None)
            self.heard(simulator)
            if landings is None or len(landings) != len(trials):
                self.outcome.failed[trials] = True
            else:
                for k, landing in zip(trials, landings, strict=True):
                    store_landing(self.outcome, k, landing)
            for k in trials:
                self.thrown_by[k] = simulator.name
            simulator.finished[u] = simulator.last_heard
            self.done[trials] = True
            count = int(self.done.sum())  # under the lock: each goal's count its own
        self.progress(count, len(trials))
        self.dispatch(simulator)

    def cancel_superfluous(self) -> None:
        """Cancel the goals no trial waits for (action clients are not called under the
        lock: their response callbacks take it)."""
        with self.lock:
            handles, self.superfluous = self.superfluous, []
        for handle in handles:
            handle.cancel_goal_async()

    def lose(self, simulator: Simulator, why: str) -> None:
        """With the lock held: give up on a simulator and queue its goals again, with those
        it finished within DELIVERY_WINDOW of falling silent."""
        survivors = [s for s in self.alive() if s is not simulator]
        recent = sorted(u for u, at in simulator.finished.items()
                        if survivors and at >= simulator.last_heard - DELIVERY_WINDOW
                        and self.thrown_by[self.goals[u][0]] == simulator.name)
        for u in recent:  # not done until another simulator has thrown them
            forget_trials(self.outcome, self.goals[u])
            self.done[self.goals[u]] = False
        for u in simulator.in_flight:
            del self.owner[u]
        goals = sorted([*simulator.in_flight, *recent])
        trials = [k for u in goals for k in self.goals[u]]
        self.superfluous += simulator.accepted.values()
        simulator.lost = True
        simulator.in_flight.clear()
        simulator.accepted.clear()
        simulator.requested.clear()
        self.pending.extendleft(reversed(goals))
        others = [s.name for s in self.alive()]
        note = (f"{simulator.name} lost ({why}); its trials {trial_runs(trials)} "
                + (f"went to {', '.join(others)}" if others else "were not done"))
        self.notes.append(note)
        self.logger.warning(note)


def trial_runs(trials) -> str:
    """Trial indices for a log line or note, runs of three or more as first-last:
    "[0, 1, 5-9]"."""
    runs: list[list[int]] = []
    for k in map(int, trials):
        if runs and k == runs[-1][-1] + 1:
            runs[-1].append(k)
        else:
            runs.append([k])
    return "[" + ", ".join(f"{run[0]}-{run[-1]}" if len(run) >= 3 else
                           ", ".join(map(str, run)) for run in runs) + "]"


def forget_trials(outcome: ThrowOutcome, trials: list[int]) -> None:
    """The trials' results back to not known (NaN, not failed)."""
    outcome.release_position[trials] = math.nan
    outcome.release_velocity[trials] = math.nan
    outcome.landing_x[trials] = math.nan
    outcome.flight_time[trials] = math.nan
    outcome.failed[trials] = False


def store_landing(outcome: ThrowOutcome, k: int, landing: Any) -> None:
    """A throw_interfaces Landing into trial k of the outcome."""
    outcome.release_position[k] = (landing.release_position.x, landing.release_position.y)
    outcome.release_velocity[k] = (landing.release_velocity.x, landing.release_velocity.y)
    outcome.landing_x[k] = landing.landing_x if landing.success else math.nan
    outcome.flight_time[k] = landing.flight_time
    outcome.failed[k] = not landing.success
