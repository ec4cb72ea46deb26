"""Seeded Monte-Carlo throws of one plan (paper Sec. VI)."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import stats

from throw_planner.model.arm import ArmModel
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES, Uncertainty
from throw_sim.model_trials import draw_model_perturbations, simulate_model_trials
from throw_sim.plant import ThrowOutcome, TorqueProgram, simulate_throws
from throw_sim.plant_error import PlantError
from throw_sim.prediction import landing_prediction


@dataclass(frozen=True)
class Perturbations:
    """What each trial changes: theta(0) offsets (K, 3) and mu_c (K,), and their law;
    with `model`, every model source's draws (K,) too (empty: the paper's two only)."""

    initial_offset: np.ndarray
    coulomb_friction: np.ndarray
    initial_angle_std: float = 0.0
    coulomb_range: tuple[float, float] = (0.0, 0.0)
    seed: int | None = None
    model: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def trials(self) -> int:
        return len(self.coulomb_friction)

    def subset(self, mask: np.ndarray) -> Perturbations:
        """The trials that the mask selects, with the same law."""
        return replace(self, initial_offset=self.initial_offset[mask],
                       coulomb_friction=self.coulomb_friction[mask],
                       model={source: values[mask] for source, values in self.model.items()})


def draw_perturbations(trials: int, initial_angle_std: float,
                       coulomb_friction: float | tuple[float, float], seed: int,
                       model_uncertainty: Uncertainty | None = None) -> Perturbations:
    """theta(0) = theta_0 + N(0, sigma^2) per joint (eq. 59); mu_c fixed or uniform in [a, b];
    with model_uncertainty, normal draws of every model source with its std too.

    Trial k gets the same draw whatever engine runs it, so a campaign spread over
    simulator processes equals the in-process batch trial by trial.
    """
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}")
    if not np.isfinite(initial_angle_std) or initial_angle_std < 0:
        raise ValueError(f"initial_angle_std must be non-negative, got {initial_angle_std}")
    low, high = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (2,))
    if not (np.isfinite(low) and np.isfinite(high)) or low < 0 or high < low:
        raise ValueError("coulomb_friction must be a non-negative value or range [min, max], "
                         f"got {coulomb_friction}")
    rng = np.random.default_rng(seed)
    offsets = rng.normal(0.0, initial_angle_std, size=(trials, 3))
    friction = rng.uniform(low, high, size=trials) if high > low else np.full(trials, low)
    model = ({} if model_uncertainty is None else
             draw_model_perturbations(model_uncertainty, trials, seed))
    return Perturbations(offsets, friction, float(initial_angle_std),
                         (float(low), float(high)), seed, model)


@dataclass(frozen=True)
class MonteCarloResult:
    perturbations: Perturbations
    outcome: ThrowOutcome

    @property
    def landings(self) -> np.ndarray:
        return self.outcome.landing_x

    @property
    def succeeded(self) -> np.ndarray:
        return self.landings[~self.outcome.failed]

    @property
    def landing_mean(self) -> float:
        return float(np.mean(self.succeeded)) if self.succeeded.size else float("nan")

    @property
    def landing_std(self) -> float:
        """Sample standard deviation of the landings (ddof = 1)."""
        return float(np.std(self.succeeded, ddof=1)) if self.succeeded.size > 1 else float("nan")

    def subset(self, mask: np.ndarray) -> MonteCarloResult:
        """The trials that the mask selects."""
        return MonteCarloResult(self.perturbations.subset(mask), self.outcome.select(mask))


def std_interval(samples: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """The confidence interval of the std of normal samples (chi-square)."""
    samples = samples[np.isfinite(samples)]
    n = len(samples)
    if n < 2:
        raise ValueError(f"a std interval needs at least 2 samples, got {n}")
    scale = (n - 1) * np.var(samples, ddof=1)
    tail = 0.5 * (1.0 - confidence)
    return (float(np.sqrt(scale / stats.chi2.ppf(1.0 - tail, n - 1))),
            float(np.sqrt(scale / stats.chi2.ppf(tail, n - 1))))


def predicted_landing_spread(initial_angle_index: float, coulomb_sensitivity: float,
                             initial_angle_std: float,
                             coulomb_friction: float | tuple[float, float]) -> tuple[float, float]:
    """Linearized mean shift and std of the landing for the perturbation distribution.

    Shift mu_mean d x_l/d mu_c; variance sigma^2 I_init^2 + var(mu_c) (d x_l/d mu_c)^2.
    """
    low, high = np.broadcast_to(np.asarray(coulomb_friction, dtype=float), (2,))
    shift = 0.5 * (low + high) * coulomb_sensitivity
    variance = (initial_angle_std * initial_angle_index) ** 2 + (
        (high - low) ** 2 / 12.0) * coulomb_sensitivity**2
    return float(shift), float(np.sqrt(variance))


def campaign_summary(plan, result: MonteCarloResult, target_landing_x: float,
                     arm: ArmModel | None = None,
                     torque_limits: np.ndarray | None = None) -> dict:
    """The numbers of a campaign of a ThrowPlan, in plain Python types (summary.json); with
    the plan's arm, the cell's prediction (`prediction.landing_prediction`) too.

    With model draws, every prediction has the model sources too (the plan's uncertainty
    has the stds the draws used): the budget's linear variance for eq. 59's and the
    second order's, the sources' own nodes for the cell's."""
    p = result.perturbations
    index = float(plan.evaluation.initial_angle_index[0])
    coulomb = float(plan.evaluation.coulomb_sensitivity[0])
    shift, spread = predicted_landing_spread(index, coulomb, p.initial_angle_std,
                                             p.coulomb_range)
    low, high = p.coulomb_range
    second_shift, second_variance = plan.expansion.moments(p.initial_angle_std, p.coulomb_range)
    model_variance = plan.budget.variance_of(MODEL_SOURCES) if p.model else 0.0
    spread = float(np.sqrt(spread**2 + model_variance))
    second_spread = float(np.sqrt(second_variance + model_variance))
    std_low, std_high = (std_interval(result.succeeded) if result.succeeded.size > 1
                         else (float("nan"), float("nan")))
    predicted = {}
    if arm is not None:
        prediction = landing_prediction(arm, plan, p.initial_angle_std, p.coulomb_range,
                                        torque_limits, plan.uncertainty if p.model else None)
        predicted = {"landing_prediction_mean": target_landing_x + prediction.shift,
                     "landing_prediction_std": prediction.std,
                     "prediction_std_inside": bool(std_low <= prediction.std <= std_high)}
    return {
        "release_x": plan.release_x,
        "objective": plan.objective,
        "flight": plan.flight.mode,
        "landing_height": plan.flight.landing_height,
        "trials": p.trials,
        "failed_trials": int(np.sum(result.outcome.failed)),
        "initial_angle_std": p.initial_angle_std,
        "coulomb_friction": low if low == high else [low, high],
        "seed": p.seed,
        "landing_mean": result.landing_mean,
        "landing_std": result.landing_std,
        "landing_std_low": std_low,
        "landing_std_high": std_high,
        "model_sources": bool(p.model),
        "predicted_landing_mean": target_landing_x + shift,
        "predicted_landing_std": spread,
        "predicted_std_inside": bool(std_low <= spread <= std_high),
        "second_order_landing_mean": target_landing_x + second_shift,
        "second_order_landing_std": second_spread,
        "second_order_std_inside": bool(std_low <= second_spread <= std_high),
        "initial_angle_index": index,
        "coulomb_sensitivity": coulomb,
        **predicted,
    }


def run_monte_carlo(arm: ArmModel, program: TorqueProgram, perturbations: Perturbations,
                    substeps: int = 1, landing_height: float = 0.0,
                    plant: PlantError | None = None,
                    trial_ids: np.ndarray | None = None,
                    torque_limits: np.ndarray | None = None) -> MonteCarloResult:
    """Throw every perturbed trial through the nonlinear plant, on the arm of `plant`
    (default: the model's) with its release jitter by trial id (default 0..K-1): in one
    batch, or one trial at a time when each trial has its own arm (model draws); the
    arm's servo saturates at torque_limits (None: no limit)."""
    plant = plant or PlantError()
    ids = np.arange(perturbations.trials) if trial_ids is None else trial_ids
    true_arm, delay = plant.true_arm(arm)
    delays = delay + plant.release_jitter(ids)
    coulomb = plant.coulomb(perturbations.coulomb_friction)
    if perturbations.model:
        outcome = simulate_model_trials(true_arm, program, perturbations.initial_offset,
                                        coulomb, perturbations.model, substeps,
                                        landing_height, delays, torque_limits)
    else:
        outcome = simulate_throws(true_arm, program, perturbations.initial_offset,
                                  coulomb, substeps, landing_height=landing_height,
                                  release_delay=delays, torque_limits=torque_limits)
    return MonteCarloResult(perturbations, outcome)


def write_trials_csv(path: Path, result: MonteCarloResult,
                     trial_ids: np.ndarray | None = None,
                     thrown_by: list[str] | None = None) -> None:
    """One row per trial: the perturbation applied, where the ball landed and, given
    thrown_by, which simulator threw it (the landing that counts, where a trial was
    thrown twice)."""
    ids = np.arange(result.perturbations.trials) if trial_ids is None else trial_ids
    p, o = result.perturbations, result.outcome
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["trial", "theta1_offset", "theta2_offset", "theta3_offset",
                         "coulomb_friction", *p.model, "release_x", "release_y",
                         "release_vx", "release_vy", "flight_time", "landing_x", "failed",
                         *(["thrown_by"] if thrown_by is not None else [])])
        for k in range(p.trials):
            writer.writerow([int(ids[k]), *p.initial_offset[k].tolist(),
                             float(p.coulomb_friction[k]),
                             *(float(values[k]) for values in p.model.values()),
                             *o.release_position[k].tolist(), *o.release_velocity[k].tolist(),
                             float(o.flight_time[k]), float(o.landing_x[k]),
                             int(o.failed[k]),
                             *([thrown_by[k]] if thrown_by is not None else [])])
