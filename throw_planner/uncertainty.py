"""Model uncertainty and the uncertainty budget of a throw.

The paper's two sources (initial joint angles, Coulomb friction; eqs 49, 54, 59) make
the predicted landing std that the objectives weigh and the Monte-Carlo checks. The
arm's other model parameters (`model_sensitivity.SOURCES`) get a std each; the budget
lists, per source, d x_l / dp, its std, the variance (d x_l / dp std)^2 of the linear
prediction and its share of the landing variance over all sources.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from throw_planner.arm import JOINT_COUNT, ArmModel
from throw_planner.model_sensitivity import PER_JOINT_SOURCES, SOURCES, parameter_sensitivities
from throw_planner.sensitivity import ReleaseEvaluation

PAPER_SOURCES = (*(f"initial_angle_{j + 1}" for j in range(JOINT_COUNT)), "coulomb_friction")
BUDGET_SOURCES = PAPER_SOURCES + SOURCES


@dataclass(frozen=True)
class Uncertainty:
    """Model uncertainty the plan should be robust to (parameters uncertainty.*)."""

    initial_angle_std: float = 0.005  # sigma of theta(0) [rad], eq. 59
    coulomb_friction: float = 1.0  # magnitude of the unknown mu_c [Nm], eq. 50
    link_mass_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [kg]
    link_length_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    viscous_friction_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [Nm s/rad]
    torque_gain_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # of (1 + k) tau [-]
    torque_offset_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [Nm]
    payload_mass_std: float = 0.0  # [kg] at the end-effector during the throw

    def __post_init__(self) -> None:
        for item in fields(self):
            value = getattr(self, item.name)
            values = np.atleast_1d(np.asarray(value, dtype=float))
            if isinstance(value, tuple) and len(value) != JOINT_COUNT:
                raise ValueError(f"uncertainty.{item.name} must have {JOINT_COUNT} entries "
                                 f"(one per joint), got {list(value)}")
            if not np.all(np.isfinite(values)) or np.any(values < 0):
                raise ValueError(f"uncertainty.{item.name} must be non-negative, got "
                                 f"{value if np.ndim(value) == 0 else list(value)}")

    def landing_variance(self, evaluation: ReleaseEvaluation) -> np.ndarray:
        """Predicted variance sigma^2 I_init^2 + mu_c^2 (d x_l/d mu_c)^2."""
        return (self.initial_angle_std * evaluation.initial_angle_index) ** 2 + (
            self.coulomb_friction * evaluation.coulomb_sensitivity) ** 2

    def model_variance(self, arm: ArmModel, evaluation: ReleaseEvaluation,
                       landing_height: float = 0.0) -> np.ndarray:
        """The linear landing variance (K,) of the model sources beyond the paper's two."""
        stds = {source: std for source, std in self.source_stds().items()
                if source in SOURCES and std > 0}
        variance = np.zeros(len(evaluation.landing_x))
        for source, values in parameter_sensitivities(arm, evaluation, landing_height,
                                                      sources=tuple(stds)).items():
            variance = variance + (values * stds[source]) ** 2
        return variance

    @property
    def friction_range(self) -> tuple[float, float]:
        """The second-order law of mu_c: anywhere in [0, mu_c] (the paper varies 0..1)."""
        return 0.0, self.coulomb_friction

    def objective_friction(self, objective: str) -> tuple[float, float]:
        """The mu_c range an objective weighs (initial_angle: none; coulomb: mu_c alone)."""
        return (0.0, 0.0) if objective == "initial_angle" else self.friction_range

    def objective_angle_std(self, objective: str) -> float:
        return 0.0 if objective == "coulomb" else self.initial_angle_std

    def source_stds(self) -> dict[str, float]:
        """The std of every budget source; mu_c for Coulomb friction, as in eq. 59."""
        stds = {f"initial_angle_{j + 1}": self.initial_angle_std for j in range(JOINT_COUNT)}
        stds["coulomb_friction"] = self.coulomb_friction
        for kind in PER_JOINT_SOURCES:
            for j, std in enumerate(getattr(self, f"{kind}_std")):
                stds[f"{kind}_{j + 1}"] = float(std)
        stds["payload_mass"] = self.payload_mass_std
        return stds


@dataclass(frozen=True)
class BudgetEntry:
    """One source of the budget: d x_l / dp and the std of p."""

    source: str
    sensitivity: float
    std: float

    @property
    def variance(self) -> float:
        return (self.sensitivity * self.std) ** 2


@dataclass(frozen=True)
class UncertaintyBudget:
    """Per source of BUDGET_SOURCES, the linear landing variance it contributes."""

    entries: tuple[BudgetEntry, ...]

    @classmethod
    def of(cls, arm: ArmModel, evaluation: ReleaseEvaluation, uncertainty: Uncertainty,
           landing_height: float = 0.0) -> UncertaintyBudget:
        """The budget of one throw (K = 1)."""
        sensitivities = {f"initial_angle_{j + 1}": evaluation.initial_angle_sensitivity[0, j]
                         for j in range(JOINT_COUNT)}
        sensitivities["coulomb_friction"] = evaluation.coulomb_sensitivity[0]
        sensitivities.update({source: values[0] for source, values in
                              parameter_sensitivities(arm, evaluation, landing_height).items()})
        stds = uncertainty.source_stds()
        return cls(tuple(BudgetEntry(source, float(sensitivities[source]), stds[source])
                         for source in BUDGET_SOURCES))

    @property
    def variance(self) -> float:
        """The landing variance over all sources (independent, linear)."""
        return float(sum(entry.variance for entry in self.entries))

    @property
    def landing_std(self) -> float:
        return float(np.sqrt(self.variance))

    def rows(self) -> list[dict]:
        """source, sensitivity, std, variance and share of every entry (plain types)."""
        total = self.variance
        return [{"source": e.source, "sensitivity": e.sensitivity, "std": e.std,
                 "variance": e.variance, "share": e.variance / total if total > 0 else 0.0}
                for e in self.entries]
