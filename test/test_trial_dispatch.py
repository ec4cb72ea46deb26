"""TrialDispatch with stand-in action clients: loss, reassignment, late answers, cancel.

No DDS here: each fake simulator answers from a thread of its own (as an executor
would) after a delay, never, or when the test says: it may accept goals and then fall
silent, or leave its first goal requests unanswered as a node that has just started
does while discovery completes.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from types import SimpleNamespace
from unittest import mock

import numpy as np

from throw_cell import trial_dispatch
from throw_cell.monte_carlo_node import empty_outcome
from throw_cell.trial_dispatch import (
    GOAL_ATTEMPTS,
    GRAPH_GRACE,
    Simulator,
    TrialDispatch,
    trial_runs,
)
from throw_interfaces.msg import Landing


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
    """A simulator's action client: lands trial k at 5 + k/1000 (+ offset), or holds it.

    answers: "all" (accept and land), "accept" (accept, then fall silent: no result),
    "none" (no goal response at all). The first `dropped` goal requests get no answer
    whatever `answers` says, and after `dies_after` requests it answers none (killed).
    `short` results leave the last trial's landing out.
    """

    def __init__(self, answers: str = "all", in_graph: bool = True, offset: float = 0.0,
                 dropped: int = 0, dies_after: int | None = None, short: bool = False):
        self.answers, self.in_graph, self.offset = answers, in_graph, offset
        self.dropped, self.dies_after, self.short = dropped, dies_after, short
        self.delay = 0.002  # [s] per goal
        self.held: list[tuple[list[int], Future]] = []
        self.goals: list[list[int]] = []  # the trials of each goal request, in order
        self.sent: list[int] = []  # the trials of every request
        self.canceled: list[int] = []  # trials of the goals the dispatcher canceled

    def server_is_ready(self) -> bool:
        return self.in_graph

    def send_goal_async(self, goal, feedback_callback=None) -> Future:
        trials = list(goal.trial_ids)
        self.goals.append(trials)
        self.sent += trials
        future = Future()
        dead = self.dies_after is not None and len(self.goals) > self.dies_after
        if len(self.goals) <= self.dropped or self.answers == "none" or dead:
            self.held.append((trials, future))
        else:
            threading.Timer(self.delay, future.set_result, [self.handle(trials)]).start()
        return future

    def handle(self, trials: list[int]):
        result = Future()
        if self.answers != "accept":
            landings = [Landing(trial_id=k, success=True,
                                landing_x=5.0 + k / 1000 + self.offset, flight_time=2.3)
                        for k in trials[:len(trials) - self.short]]
            result.set_result(SimpleNamespace(result=SimpleNamespace(landings=landings)))
        return SimpleNamespace(accepted=True, get_result_async=lambda: result,
                               cancel_goal_async=lambda: self.canceled.extend(trials))

    def answer_late(self) -> None:
        for trials, future in self.held:
            future.set_result(self.handle(trials))


def dispatch(clients: dict[str, FakeClient], trials: int, silence: float = 0.2,
             trials_per_goal: int = 1):
    outcome, done = empty_outcome(trials), np.zeros(trials, bool)
    simulators = [Simulator(name, client) for name, client in clients.items()]
    return TrialDispatch(simulators, lambda ids: SimpleNamespace(trial_ids=list(ids)),
                         outcome, done, per_simulator=2, silence_limit=silence,
                         logger=logging.getLogger("test"), progress=lambda count, completed: None,
                         trials_per_goal=trials_per_goal)


def test_trials_go_out_in_goals_of_trials_per_goal():
    first, second = FakeClient(), FakeClient()
    campaign = dispatch({"first": first, "second": second}, trials=45, trials_per_goal=10)
    heard = []
    campaign.progress = lambda count, completed: heard.append((count, completed))
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    # each goal heard once, its count the trials done with it (counted under the lock)
    assert sorted(completed for _, completed in heard) == [5, 10, 10, 10, 10]
    counts = sorted(heard)
    assert [count for count, _ in counts] == np.cumsum([c for _, c in counts]).tolist()
    assert counts[-1][0] == 45
    assert campaign.done.all() and not campaign.outcome.failed.any()
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(45) / 1000)
    goals = sorted(first.goals + second.goals)
    assert goals == [list(range(k, min(k + 10, 45))) for k in range(0, 45, 10)]
    assert first.goals and second.goals  # both threw


def test_a_lost_simulators_goals_go_whole_to_the_other():
    good, silent = FakeClient(), FakeClient(answers="accept")
    campaign = dispatch({"good": good, "silent": silent}, trials=40, trials_per_goal=5)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(40) / 1000)
    assert len(silent.goals) == 2 and all(len(goal) == 5 for goal in silent.goals)
    assert all(goal in good.goals for goal in silent.goals)  # the same goals, thrown there
    [note] = campaign.notes
    assert note.endswith(f"its trials {trial_runs(sorted(silent.sent))} went to good"), note
    assert sorted(silent.canceled) == sorted(silent.sent)


def test_a_notes_trials_show_runs_of_three_or_more_as_ranges():
    assert trial_runs([0, 1]) == "[0, 1]"
    assert trial_runs([0, 1, 2, 5, 7, 8, 9, 10]) == "[0-2, 5, 7-10]"
    assert trial_runs([]) == "[]"


def test_the_trials_of_a_result_without_a_landing_each_fail():
    """A result whose landings are not one a trial is not trusted for any of them."""
    short = FakeClient(short=True)
    campaign = dispatch({"short": short}, trials=12, trials_per_goal=4)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all() and campaign.outcome.failed.all()
    assert np.isnan(campaign.outcome.landing_x).all()


def test_a_silent_simulator_is_lost_and_its_trials_go_to_the_other():
    good, silent = FakeClient(), FakeClient(answers="accept")
    campaign = dispatch({"good": good, "silent": silent}, trials=40)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all() and not campaign.outcome.failed.any()
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(40) / 1000)
    assert len(silent.sent) == 2  # two accepted, then it fell silent
    [note] = campaign.notes
    assert note.startswith("silent lost (nothing heard for ") and note.endswith(
        f"its trials {sorted(silent.sent)} went to good")
    silent.answer_late()  # a late answer of a lost simulator changes nothing
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(40) / 1000)
    assert sorted(silent.canceled) == sorted(silent.sent)  # it must not throw them later


def test_a_simulator_that_answered_and_then_answers_no_request_is_lost_after_one():
    """Killed just after its last result: only unanswered goal requests are in flight.
    It is lost after silence_limit, not after GOAL_ATTEMPTS of them: a node that has
    answered is past discovery."""
    good, killed = FakeClient(), FakeClient(dies_after=4)
    good.delay = 0.05  # the campaign outlasts silence_limit after the kill
    campaign = dispatch({"good": good, "killed": killed}, trials=40, silence=0.2)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all() and not campaign.outcome.failed.any()
    [note] = campaign.notes
    # its two unanswered goals, and the four it finished just before it fell silent: what
    # it published for those may not have left it (DELIVERY_WINDOW)
    assert re.fullmatch(rf"killed lost \(no answer to its goal request for trials "
                        rf"\[{killed.sent[4]}\] in 0\.[2-9] s, after it answered others\); its "
                        rf"trials {re.escape(trial_runs(sorted(killed.sent)))} went to good",
                        note), note
    assert len(killed.sent) == 6  # its two last requests were not sent again
    assert all([k] in good.goals for k in killed.sent)  # all six thrown by good
    assert {campaign.thrown_by[k] for k in killed.sent} == {"good"}
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(40) / 1000)


def test_only_the_goals_finished_just_before_the_silence_are_thrown_again():
    """A simulator that finished goals long before it fell silent keeps those."""
    good, killed = FakeClient(), FakeClient(dies_after=4)
    good.delay = 0.05
    campaign = dispatch({"good": good, "killed": killed}, trials=40, silence=0.2)
    with mock.patch.object(trial_dispatch, "DELIVERY_WINDOW", 0.0):
        assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all()
    thrown_again = [k for k in killed.sent[:4] if [k] in good.goals]
    assert len(thrown_again) <= 1  # at most the one whose result was the last it sent
    assert {campaign.thrown_by[k] for k in killed.sent[4:]} == {"good"}


def test_a_simulator_out_of_the_graph_for_graph_grace_is_lost():
    good, gone = FakeClient(), FakeClient(answers="none", in_graph=False)
    campaign = dispatch({"good": good, "gone": gone}, trials=10, silence=60.0)
    started = time.monotonic()
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert time.monotonic() - started >= GRAPH_GRACE
    assert campaign.done.all()
    [note] = campaign.notes
    assert note.startswith(f"gone lost (its action server left the ROS graph "
                           f"({GRAPH_GRACE:.1f} s ago)); its trials {sorted(gone.sent)} "
                           "went to good")


def test_a_simulator_out_of_the_graph_for_a_moment_keeps_its_trials():
    """Discovery can hide a live server for a moment (a machine that stalled every node
    for longer than the participants' lease): it comes back and lands its trials."""
    good, blinking = FakeClient(), FakeClient(answers="none", in_graph=False, offset=0.5)

    def back() -> None:
        blinking.in_graph = True
        blinking.answer_late()
        blinking.answers = "all"

    threading.Timer(GRAPH_GRACE / 3, back).start()
    campaign = dispatch({"good": good, "blinking": blinking}, trials=40, silence=60.0)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all() and campaign.notes == []
    landed_by_blinking = np.isin(np.arange(40), blinking.sent)
    assert landed_by_blinking.sum() >= 2 and blinking.canceled == []  # each trial once
    np.testing.assert_allclose(campaign.outcome.landing_x,
                               5.0 + np.arange(40) / 1000 + 0.5 * landed_by_blinking)


def test_with_no_simulator_left_the_campaign_ends_with_the_reason():
    only = FakeClient(answers="accept")
    campaign = dispatch({"only": only}, trials=10)
    reason = campaign.run(canceled=lambda: False, poll=0.01)
    assert reason == "no simulator left; 0 of 10 trials done"
    assert campaign.notes[0].endswith("its trials [0, 1] were not done")
    assert not campaign.done.any()
    assert sorted(only.canceled) == [0, 1]  # its goals, before the campaign ended


def test_cancel_stops_dispatching_and_waits_for_the_trials_in_flight():
    slow = FakeClient(answers="none")
    campaign = dispatch({"slow": slow}, trials=10, silence=60.0)
    threading.Timer(0.1, slow.answer_late).start()  # the two in flight come back later
    assert campaign.run(canceled=lambda: True, poll=0.01) == ""
    assert campaign.done.tolist() == [True, True] + [False] * 8
    assert slow.sent == [0, 1]


SILENCE = 0.5  # [s] the dispatcher's silence limit where a test counts the requests sent


def test_goal_requests_a_new_simulator_leaves_unanswered_are_sent_again():
    """The restarted simulator's case: its first answers are lost; it is not lost."""
    fresh = FakeClient(dropped=2)
    # silence: far above a loaded machine's scheduling delays (at 0.05 s, a busy core once
    # held an answered goal's callback that long and its trial was sent again)
    campaign = dispatch({"fresh": fresh}, trials=10, silence=SILENCE)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.notes == []
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(10) / 1000)
    assert fresh.sent[:4] == [0, 1, 0, 1]  # both requests again, then on as usual
    assert sorted(fresh.sent) == sorted([0, 1, *range(10)])
    assert fresh.canceled == []
    fresh.answer_late()  # the first requests' answers after all: nothing changes ...
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(10) / 1000)
    assert fresh.canceled == [0, 1]  # ... but those goals are canceled: thrown once only


def test_a_simulator_that_answers_no_goal_request_is_lost_after_the_attempts():
    good, mute = FakeClient(), FakeClient(answers="none")
    campaign = dispatch({"mute": mute, "good": good}, trials=20, silence=SILENCE)
    assert campaign.run(canceled=lambda: False, poll=0.01) == ""
    assert campaign.done.all() and not campaign.outcome.failed.any()
    np.testing.assert_allclose(campaign.outcome.landing_x, 5.0 + np.arange(20) / 1000)
    assert mute.sent == [0, 1] * GOAL_ATTEMPTS
    [note] = campaign.notes
    assert note == (f"mute lost (it answered none of {GOAL_ATTEMPTS} goal requests for "
                    "trials [0]); its trials [0, 1] went to good")


class ListeningClient:
    """A simulator's client as SimulatorClients sees it: whether it listens, and whether
    its requests are all answered."""

    def __init__(self) -> None:
        self.listening, self.unanswered = True, 0  # rclpy's clients start in the wait set

    def listen(self, listening: bool) -> None:
        self.listening = listening

    def quiet(self) -> bool:
        return self.unanswered == 0


def test_simulator_clients_listen_only_while_a_campaign_uses_them():
    from throw_cell.trial_dispatch import UNANSWERED_GRACE, SimulatorClients

    clients = SimulatorClients(lambda name: ListeningClient())
    first = clients.client("simulator_node")
    assert clients.client("simulator_node") is first and not first.listening
    with clients.in_use():
        assert first.listening
        second = clients.client("simulator_node_2")  # made during a campaign
        assert second.listening
        with clients.in_use():  # a second campaign, which ends first
            pass
        clients.settle(float("inf"))
        assert first.listening and second.listening
    second.unanswered = 1  # a cancel request sent at the end, say
    ended = clients.last_ended
    clients.settle(ended + UNANSWERED_GRACE / 2)
    assert not first.listening and second.listening
    clients.settle(ended + 2 * UNANSWERED_GRACE)  # its simulator died: it never answers
    assert not second.listening
    with clients.in_use():
        assert first.listening and second.listening


def test_the_last_simulator_keeps_its_finished_goals_when_lost():
    """With no simulator left to throw them again, the trials whose results came stay
    done: the campaign reports them, and only the unanswered ones as not done."""
    killed = FakeClient(dies_after=4)
    campaign = dispatch({"killed": killed}, trials=40, silence=0.2)
    assert campaign.run(canceled=lambda: False, poll=0.01) != ""
    done = np.flatnonzero(campaign.done).tolist()
    assert done == sorted(killed.sent[:4])
    np.testing.assert_allclose(campaign.outcome.landing_x[done], 5.0 + np.array(done) / 1000)
    assert np.isnan(np.delete(campaign.outcome.landing_x, done)).all()
