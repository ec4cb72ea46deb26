"""TrialDispatch with stand-in action clients: loss, reassignment, late answers, cancel.

No DDS here: each fake simulator answers from a thread of its own (as an executor
would) after a delay, never, or when the test says.
"""

from __future__ import annotations

import logging
import threading
from types import SimpleNamespace

import numpy as np

from throw_interfaces.msg import Landing
from throw_sim.monte_carlo_node import Simulator, TrialDispatch, empty_outcome


class Future:
    """The part of an rclpy future that the dispatch uses."""

    def __init__(self) -> None:
        self.callbacks, self.value, self.done = [], None, False

    def add_done_callback(self, callback) -> None:
        if self.done:
            callback(self)
        else:
            self.callbacks.append(callback)

    def set_result(self, value) -> None:
        self.value, self.done = value, True
        for callback in self.callbacks:
            callback(self)

    def result(self):
        return self.value


class FakeClient:
    """A simulator's action client: lands trial k at 5 + k/1000 (+ offset), or holds it."""

    def __init__(self, answers: bool = True, in_graph: bool = True, offset: float = 0.0):
        self.answers, self.in_graph, self.offset = answers, in_graph, offset
        self.delay = 0.002  # [s] per goal
        self.held: list[tuple[int, Future]] = []
        self.sent: list[int] = []

    def server_is_ready(self) -> bool:
        return self.in_graph

    def send_goal_async(self, goal, feedback_callback=None) -> Future:
        self.sent.append(goal.trial_id)
        future = Future()
        if self.answers:
            threading.Timer(self.delay, future.set_result,
                            [self.handle(goal.trial_id)]).start()
        else:
            self.held.append((goal.trial_id, future))
        return future

    def handle(self, k: int):
        result = Future()
        landing = Landing(trial_id=k, success=True, landing_x=5.0 + k / 1000 + self.offset,
                          flight_time=2.3)
        result.set_result(SimpleNamespace(result=SimpleNamespace(landing=landing)))
        return SimpleNamespace(accepted=True, get_result_async=lambda: result)

    def answer_late(self) -> None:
        for k, future in self.held:
            future.set_result(self.handle(k))


def dispatch(clients: dict[str, FakeClient], trials: int, silence: float = 0.2):
    outcome, done = empty_outcome(trials), np.zeros(trials, bool)
    simulators = [Simulator(name, client) for name, client in clients.items()]
    return TrialDispatch(simulators, lambda k: SimpleNamespace(trial_id=k), outcome, done,
                         per_simulator=2, silence_limit=silence,
                         logger=logging.getLogger("test"), progress=lambda: None)


def test_a_silent_simulator_is_lost_and_its_trials_go_to_the_other():
    good, silent = FakeClient(), FakeClient(answers=False)
    campaign = dispatch({"good": good, "silent": silent}, trials=40)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all() and not campaign.outcome.failed.any()
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(40) / 1000)
    assert len(silent.sent) == 2  # two in flight, then it fell silent
    [note] = campaign.notes
    assert note.startswith("silent lost (nothing heard for ") and note.endswith(
        f"its trials {sorted(silent.sent)} went to good")
    silent.answer_late()  # a late answer of a lost simulator changes nothing
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(40) / 1000)


def test_a_simulator_that_leaves_the_graph_is_lost_at_once():
    good, gone = FakeClient(), FakeClient(answers=False, in_graph=False)
    campaign = dispatch({"good": good, "gone": gone}, trials=10, silence=60.0)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all()
    assert "gone lost (its action server left the ROS graph)" in campaign.notes[0]


def test_with_no_simulator_left_the_campaign_ends_with_the_reason():
    campaign = dispatch({"only": FakeClient(answers=False)}, trials=10)
    reason = campaign.run(canceled=lambda: False, poll=0.01)
    assert reason == "no simulator left; 0 of 10 trials done"
    assert campaign.notes[0].endswith("its trials [0, 1] were not done")
    assert not campaign.done.any()


def test_cancel_stops_dispatching_and_waits_for_the_trials_in_flight():
    slow = FakeClient(answers=False)
    campaign = dispatch({"slow": slow}, trials=10, silence=60.0)
    threading.Timer(0.1, slow.answer_late).start()  # the two in flight come back later
    assert campaign.run(canceled=lambda: True, poll=0.01) == ""
    assert campaign.done.tolist() == [True, True] + [False] * 8
    assert slow.sent == [0, 1]
