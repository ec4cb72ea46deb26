"""The emulated robot: how the simulated arm differs from the planner's model (plant.*).

A real cell's arm has one set of masses, frictions and actuator gains, and shows them
in every throw; the planner knows only its model. `PlantError` is that persistent
difference: the model sources of `model.perturbation` (added to the arm; a torque gain
and offset act on the commanded torques), each joint's Coulomb friction, and the
gripper's release delay, a mean and a jitter. Every simulated throw has it, and a
goal's own perturbation on top (its masses added, its gain and offset applied to the
arm's actuators, its mu_c added on every joint, its delay added).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel
from throw_sim.model_trials import perturbed_arm

JITTER_STREAM = 2  # the release jitter's draws come from (seed, JITTER_STREAM)


@dataclass(frozen=True)
class PlantError:
    """The simulated arm's own errors: model sources by the budget's names (link_mass_j,
    link_length_j, viscous_friction_j, torque_gain_j, torque_offset_j, payload_mass,
    release_delay), Coulomb friction per joint [Nm] and a release jitter std [s]."""

    model: Mapping[str, float] | tuple = ()  # kept as sorted (name, value) pairs: hashable
    coulomb_friction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    release_delay_jitter: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        pairs = tuple(sorted((str(k), float(v)) for k, v in dict(self.model).items() if v))
        if not all(np.isfinite(v) for _, v in pairs):
            raise ValueError("plant errors must be finite")
        object.__setattr__(self, "model", pairs)
        friction = tuple(float(v) for v in self.coulomb_friction)
        if len(friction) != JOINT_COUNT or not all(np.isfinite(v) and v >= 0 for v in friction):
            raise ValueError(f"plant.coulomb_friction must be {JOINT_COUNT} non-negative "
                             f"values, got {list(self.coulomb_friction)}")
        object.__setattr__(self, "coulomb_friction", friction)
        if not np.isfinite(self.release_delay_jitter) or self.release_delay_jitter < 0:
            raise ValueError(f"plant.release_delay_jitter must be non-negative, got "
                             f"{self.release_delay_jitter}")

    @property
    def errors(self) -> dict[str, float]:
        """The model sources' errors by name (those not zero)."""
        return dict(self.model)

    @property
    def nominal(self) -> bool:
        """True for an arm exactly as the planner's model (every error zero)."""
        return not self.model and not any(self.coulomb_friction) and (
            self.release_delay_jitter == 0)

    def check(self, arm: ArmModel) -> None:
        """ValueError if the errors make an impossible arm of this one."""
        self.true_arm(arm)

    def true_arm(self, arm: ArmModel) -> tuple[ArmModel, float]:
        """The true arm (its actuators' errors on every command) and its mean release
        delay [s]; ValueError if the errors make an impossible arm."""
        if not self.model:  # the model's arm: no copy of it on every throw
            return arm, 0.0
        try:
            return perturbed_arm(arm, self.errors)
        except ValueError as error:
            raise ValueError(f"plant.* makes an impossible arm: {error}") from None

    def trial_arm(self, arm: ArmModel, goal: Mapping[str, float],
                  trial_id: int) -> tuple[ArmModel, float]:
        """One trial's arm and its release delay: the true arm's with the goal's model
        errors (`model_trials.perturbed_arm`) on top, and the jitter."""
        true_arm, delay = self.true_arm(arm)
        trial_arm, goal_delay = perturbed_arm(true_arm, goal)
        return trial_arm, delay + goal_delay + float(self.release_jitter(
            np.array([trial_id]))[0])

    def coulomb(self, trial_friction: np.ndarray | float) -> np.ndarray:
        """Each trial's mu_c per joint (K, 3): the arm's plus the trial's on every joint."""
        trial = np.atleast_1d(np.asarray(trial_friction, dtype=float))
        return trial[:, None] + np.asarray(self.coulomb_friction)[None, :]

    def release_jitter(self, trial_ids: np.ndarray) -> np.ndarray:
        """Each trial's release jitter [s], the same for trial k whatever engine throws it."""
        ids = np.asarray(trial_ids, dtype=np.int64)
        if self.release_delay_jitter == 0 or ids.size == 0:
            return np.zeros(ids.shape)
        if np.any(ids < 0):
            raise ValueError("trial ids must be non-negative")
        return _jitter_draws(self.seed, self.release_delay_jitter, int(ids.max()) + 1)[ids]


_JITTER_DRAWS: dict[tuple[int, float], np.ndarray] = {}  # by (seed, std): trial k's at [k]


def _jitter_draws(seed: int, std: float, count: int) -> np.ndarray:
    """At least `count` jitter draws of (seed, JITTER_STREAM), kept: a simulator asks
    for one trial's a throw. A longer draw of the same generator begins with a shorter
    one's numbers, so a trial's never changes as the draws grow."""
    draws = _JITTER_DRAWS.get((seed, std))
    if draws is None or len(draws) < count:
        size = max(count, 2 * (0 if draws is None else len(draws)))
        draws = np.random.default_rng([seed, JITTER_STREAM]).normal(0.0, std, size)
        _JITTER_DRAWS[(seed, std)] = draws
    return draws


def draw_plant_error(arm: ArmModel, stds: Mapping[str, float], seed: int, scale: float = 3.0,
                     coulomb_range: tuple[float, float] = (0.2, 1.0)) -> PlantError:
    """A true arm off the model by `scale` times the budget's stds (`stds` by source:
    masses, viscous frictions kept positive, torque gains and offsets; the payload too if
    the arm carries one), with Coulomb friction uniform in coulomb_range per joint."""
    rng = np.random.default_rng(seed)
    model = {}
    for kind in ("link_mass", "viscous_friction", "torque_gain", "torque_offset"):
        for j in range(JOINT_COUNT):
            source = f"{kind}_{j + 1}"
            model[source] = scale * rng.normal(0.0, stds.get(source, 0.0))
    for j in range(JOINT_COUNT):  # a friction stays a friction
        source = f"viscous_friction_{j + 1}"
        model[source] = max(model[source], -0.9 * arm.viscous_friction[j])
    if arm.payload_mass > 0:
        model["payload_mass"] = max(scale * rng.normal(0.0, stds.get("payload_mass", 0.0)),
                                    -0.9 * arm.payload_mass)
    return PlantError(model, tuple(rng.uniform(*coulomb_range, JOINT_COUNT)))

