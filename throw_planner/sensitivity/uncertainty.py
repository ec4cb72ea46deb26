"""Model uncertainty and the uncertainty budget of a throw.

The paper's two sources (initial joint angles, Coulomb friction; eqs 49, 54, 59) make
the predicted landing std that the objectives weigh and the Monte-Carlo checks. The
arm's other model parameters (`perturbation.SOURCES`) and the moment the gripper
lets go get a std each; the budget lists, per source, d x_l / dp, its std, the
variance it contributes and its share of the landing variance over all sources. The
variance is the linear (d x_l / dp std)^2, except for the release delay: the landing
is far from linear in it (the end-effector's jerk), so its variance is that of the
landing from the planned end-effector state at t_r + delay, delay ~ N(0, std^2)
(Gauss-Hermite quadrature).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel
from throw_planner.model.perturbation import PER_JOINT_SOURCES, SOURCES, kind_and_joint
from throw_planner.motion.ballistics import landing_gradient, landing_x
from throw_planner.motion.follow_through import FollowThrough, nominal_release_state
from throw_planner.sensitivity import kernel as sensitivity_kernel
from throw_planner.sensitivity.linearization import ReleaseEvaluation
from throw_planner.sensitivity.model_sensitivity import parameter_sensitivities

PAPER_SOURCES = (*(f"initial_angle_{j + 1}" for j in range(JOINT_COUNT)), "coulomb_friction")
MODEL_SOURCES = (*SOURCES, "release_delay")  # beyond the paper's two
BUDGET_SOURCES = (*PAPER_SOURCES, *MODEL_SOURCES)
DELAY_NODES = 40  # Gauss-Hermite nodes of the release delay's variance
# (probabilists'; computed once: an eigenvalue problem, more than the rest of the entry)
DELAY_QUADRATURE = np.polynomial.hermite_e.hermegauss(DELAY_NODES)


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
    release_delay_std: float = 0.0  # [s] of the moment the gripper lets go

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
        """The linear landing variance (K,) of the model sources beyond the paper's two,
        the release delay's by the landing's slope at 0."""
        stds = {source: std for source, std in self.source_stds().items()
                if source in SOURCES and std > 0}
        variance = (self.release_delay_std * release_delay_slope(
            arm, evaluation, landing_height)) ** 2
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
        stds["release_delay"] = self.release_delay_std
        return stds


SOURCE_WORDS = {"initial_angle": ("initial angle", "joint"), "link_mass": ("mass", "link"),
                "link_length": ("length", "link"),
                "viscous_friction": ("viscous friction", "joint"),
                "torque_gain": ("torque gain", "joint"),
                "torque_offset": ("torque offset", "joint")}


def source_label(arm: ArmModel, source: str) -> str:
    """A source in the arm's own names: link_mass_2 of a UR5 is 'mass of forearm_link'."""
    kind, joint = kind_and_joint(source)
    if joint is None or kind not in SOURCE_WORDS:
        return source.replace("_", " ")
    quantity, of = SOURCE_WORDS[kind]
    return f"{quantity} of {(arm.link_names if of == 'link' else arm.joint_names)[joint]}"


@dataclass(frozen=True)
class BudgetEntry:
    """One source of the budget: d x_l / dp, the std of p (for the nominal Coulomb
    friction its size mu_c) and the variance of x_l it spreads, or the shift it moves
    every landing by (the nominal Coulomb friction's, eq. 54: not a spread)."""

    source: str
    sensitivity: float
    std: float
    variance: float
    label: str = ""  # the source in the arm's own link and joint names
    shift: float = 0.0  # [m]

    @classmethod
    def linear(cls, source: str, sensitivity: float, std: float,
               label: str = "") -> BudgetEntry:
        if source in SHIFT_SOURCES:
            return cls(source, sensitivity, std, 0.0, label, sensitivity * std)
        return cls(source, sensitivity, std, (sensitivity * std) ** 2, label)


SHIFT_SOURCES = ("coulomb_friction",)
"""Sources of a known size (uncertainty.coulomb_friction, the paper's mu_c), whose first
order moves every landing alike: a bias, kept apart from the spread."""


@dataclass(frozen=True)
class UncertaintyBudget:
    """Per source of BUDGET_SOURCES, the landing variance it contributes."""

    entries: tuple[BudgetEntry, ...]

    @classmethod
    def of(cls, arm: ArmModel, evaluation: ReleaseEvaluation, uncertainty: Uncertainty,
           braking: FollowThrough, landing_height: float = 0.0) -> UncertaintyBudget:
        """The budget of one throw (K = 1) with its follow-through."""
        sensitivities = {f"initial_angle_{j + 1}": evaluation.initial_angle_sensitivity[0, j]
                         for j in range(JOINT_COUNT)}
        sensitivities["coulomb_friction"] = evaluation.coulomb_sensitivity[0]
        sensitivities.update({source: values[0] for source, values in
                              parameter_sensitivities(arm, evaluation, landing_height).items()})
        stds = uncertainty.source_stds()
        entries = [BudgetEntry.linear(source, float(sensitivities[source]), stds[source],
                                      source_label(arm, source))
                   for source in BUDGET_SOURCES[:-1]]
        entries.append(release_delay_entry(arm, evaluation, braking, stds["release_delay"],
                                           landing_height))
        return cls(tuple(entries))

    @property
    def variance(self) -> float:
        """The landing variance over all sources (independent)."""
        return float(sum(entry.variance for entry in self.entries))

    @property
    def landing_std(self) -> float:
        return float(np.sqrt(self.variance))

    @property
    def landing_shift(self) -> float:
        """The landings' deterministic shift [m] (the nominal Coulomb friction's)."""
        return float(sum(entry.shift for entry in self.entries))

    @property
    def mean_square_error(self) -> float:
        """The expected squared miss of the target, shift^2 + variance (what `combined`
        minimizes at first order; the paper's eq. 59 with the model sources)."""
        return self.landing_shift**2 + self.variance

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(self.mean_square_error))

    def variance_of(self, sources: tuple[str, ...]) -> float:
        """The landing variance of these sources alone."""
        return float(sum(entry.variance for entry in self.entries if entry.source in sources))

    def rows(self) -> list[dict]:
        """source, sensitivity, std, variance, shift and share of the mean square error of
        every entry (plain types)."""
        total = sum(e.variance + e.shift**2 for e in self.entries)
        return [{"source": e.source, "label": e.label, "sensitivity": e.sensitivity,
                 "std": e.std, "variance": e.variance, "shift": e.shift,
                 "share": (e.variance + e.shift**2) / total if total > 0 else 0.0}
                for e in self.entries]


def release_delay_slope(arm: ArmModel, evaluation: ReleaseEvaluation,
                        landing_height: float = 0.0, compiled: bool = True) -> np.ndarray:
    """d x_l / d delay at 0 (K,): the ball leaves later from where the end-effector moves
    on to, d x_l/d x_r . x_r_dot (its acceleration at the release is the quintic's 0);
    compiled (`sensitivity_kernel.release_delay_slopes`) equal to this to 1e-12."""
    release = evaluation.motion.release
    if compiled:
        return sensitivity_kernel.release_delay_slopes(release, arm.gravity, landing_height)
    by_position, _ = landing_gradient(release.position, release.velocity, arm.gravity,
                                      landing_height)
    return np.sum(by_position * release.velocity, axis=0)


def release_delay_entry(arm: ArmModel, evaluation: ReleaseEvaluation, braking: FollowThrough,
                        std: float, landing_height: float = 0.0,
                        compiled: bool = True) -> BudgetEntry:
    """d x_l / d delay at 0 and the variance of x_l for delay ~ N(0, std^2); the compiled
    landings (`sensitivity_kernel.delayed_landings`) equal the numpy ones to 1e-12."""
    def landing(delays: np.ndarray) -> np.ndarray:
        if compiled:
            return sensitivity_kernel.delayed_landings(arm, evaluation.motion, braking, delays,
                                                       landing_height)
        position, velocity = nominal_release_state(arm, evaluation.motion, braking, delays)
        return landing_x(position, velocity, arm.gravity, landing_height)

    slope = release_delay_slope(arm, evaluation, landing_height, compiled)[0]
    variance = 0.0
    if std > 0:
        nodes, weights = DELAY_QUADRATURE
        # only delays within the motion (the planner asks for 4 stds of room)
        within = (std * nodes >= -float(evaluation.motion.release.time[0])) & (
            std * nodes <= braking.duration)
        weights = weights[within] / weights[within].sum()
        values = landing(std * nodes[within])
        variance = float(weights @ (values - weights @ values) ** 2)
    return BudgetEntry("release_delay", float(slope), std, variance,
                       source_label(arm, "release_delay"))
