"""Aiming from the landings: a residual on the target that cancels the mean landing error.

What the model cannot explain (after identification: link lengths, the release delay,
a friction the excitation never reversed) shows as a bias in every throw at a target.
Campaigns report their landings against the x the plan aimed at; the bias is their
throw-weighted mean error b = sum n_i (mean_i - aimed_i) / sum n_i over the last
`window` throws, its std sqrt(s^2 / sum n_i) with s^2 the pooled landing variance. A
target x_l is then aimed at x_l - b. The correction is per target (and landing height),
so that no target's bias is applied to another.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from throw_planner.model.identification import Z95
from throw_planner.motion.ballistics import ThrowTask

KEY_DIGITS = 6  # targets equal to a micrometre share their landings


@dataclass(frozen=True)
class Aim:
    """Where to aim for a target, and the landings behind it."""

    target: float  # x_l [m]
    bias: float = 0.0  # mean landing error of the throws aimed so far [m]
    bias_std: float = float("inf")  # its standard error [m]
    throws: int = 0
    landing_std: float = float("nan")  # the pooled landing std [m]

    @property
    def aimed(self) -> float:
        """The x to plan for: the target less the bias."""
        return self.target - self.bias

    @property
    def interval(self) -> tuple[float, float]:
        """The bias's 95% interval [m]."""
        return self.bias - Z95 * self.bias_std, self.bias + Z95 * self.bias_std


@dataclass(frozen=True)
class CampaignLandings:
    """One campaign's landings at a target: the x its plan aimed at, their mean, variance
    and number."""

    aimed: float
    mean: float
    variance: float
    count: int


@dataclass
class AimBook:
    """The campaigns' landings per target, and the aim they call for."""

    window: int = 1000  # throws per target the bias is taken over, the latest
    campaigns: dict[tuple[float, float], list[CampaignLandings]] = field(default_factory=dict)

    def record(self, target: float, height: float, aimed: float, mean: float, std: float,
               count: int) -> None:
        """A campaign of `count` landings aimed at `aimed` for the target (x_l, y_l)."""
        if count < 1 or not all(np.isfinite([target, height, aimed, mean])):
            return
        variance = std**2 if count > 1 and np.isfinite(std) else 0.0
        rows = self.campaigns.setdefault(_key(target, height), [])
        rows.append(CampaignLandings(aimed, mean, variance, count))
        while sum(row.count for row in rows) - rows[0].count >= self.window:
            rows.pop(0)

    def aim(self, target: float, height: float) -> Aim:
        """The aim for the target: its campaigns' bias, or none without campaigns."""
        rows = self.campaigns.get(_key(target, height), [])
        throws = sum(row.count for row in rows)
        if not throws:
            return Aim(target)
        bias = sum(row.count * (row.mean - row.aimed) for row in rows) / throws
        dof = sum(row.count - 1 for row in rows)
        variance = (sum((row.count - 1) * row.variance for row in rows) / dof if dof
                    else float("nan"))
        return Aim(target, bias, float(np.sqrt(variance / throws)) if dof else float("inf"),
                   throws, float(np.sqrt(variance)) if dof else float("nan"))


def _key(target: float, height: float) -> tuple[float, float]:
    return round(float(target), KEY_DIGITS), round(float(height), KEY_DIGITS)


def aimed_task(book: AimBook, task: ThrowTask, enabled: bool,
               release_x: float | None = None) -> tuple[ThrowTask, Aim]:
    """The task aimed as the book says (when enabled and the plan chooses its release;
    a fixed release_x throws where it throws), and the aim."""
    if not enabled or release_x is not None:
        return task, Aim(task.landing_x)
    aim = book.aim(task.landing_x, task.landing_height)
    return (task.aimed_at(aim.aimed) if aim.throws else task), aim

