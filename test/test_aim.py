"""Aiming from the landings: the bias of each target's campaigns, against numpy's."""

import numpy as np
import pytest

from throw_planner.motion.ballistics import ThrowTask
from throw_planner.search.aim import AimBook, aimed_task


def test_the_aim_cancels_the_throw_weighted_mean_error_of_a_targets_campaigns():
    rng = np.random.default_rng(4)
    book = AimBook(window=1000)
    campaigns = [(5.0, rng.normal(5.03, 0.01, 40)), (4.97, rng.normal(5.0, 0.01, 25))]
    for aimed, landings in campaigns:
        book.record(5.0, 0.0, aimed, landings.mean(), landings.std(ddof=1), len(landings))
    book.record(6.0, 0.0, 6.0, 6.5, 0.01, 10)  # another target's
    errors = np.concatenate([landings - aimed for aimed, landings in campaigns])
    aim = book.aim(5.0, 0.0)
    assert aim.throws == 65
    assert aim.bias == pytest.approx(errors.mean(), abs=1e-12)
    pooled = sum((len(x) - 1) * x.var(ddof=1) for _, x in campaigns) / 63
    assert aim.bias_std == pytest.approx(np.sqrt(pooled / 65), rel=1e-12)
    assert aim.aimed == pytest.approx(5.0 - errors.mean(), abs=1e-12)
    low, high = aim.interval
    assert low < aim.bias < high and high - low == pytest.approx(2 * 1.96 * aim.bias_std,
                                                                 rel=1e-3)
    assert book.aim(5.0, 0.2).throws == 0 and book.aim(5.0, 0.2).aimed == 5.0


def test_the_window_keeps_the_latest_landings():
    book = AimBook(window=50)
    for k in range(5):
        book.record(5.0, 0.0, 5.0, 5.0 + 0.01 * k, 0.0, 20)
    aim = book.aim(5.0, 0.0)
    assert aim.throws == 60  # the last three: 50 or more, the oldest gone first
    assert aim.bias == pytest.approx(0.03, abs=1e-12)


def test_a_fixed_release_or_a_book_left_off_aims_at_the_target():
    book = AimBook()
    book.record(5.0, 0.0, 5.0, 5.02, 0.01, 10)
    task = ThrowTask(landing_x=5.0)
    assert aimed_task(book, task, True)[0].landing_x == pytest.approx(4.98)
    assert aimed_task(book, task, False)[0] == task
    assert aimed_task(book, task, True, release_x=0.26)[0] == task
