"""Monte-Carlo over every model source of the uncertainty budget.

Each trial is the plant with its own arm (link masses, lengths, viscous friction,
payload off by normal draws), its own actuators (applied torque (1 + k) tau + o per
joint), its own start (theta(0) offsets) and its own release moment, run one trial at
a time (a trial's arm is its own dynamics, which the batch kernel shares). Coulomb
friction is left out: the budget's term for it is the paper's magnitude mu_c^2
(d x_l/d mu_c)^2 (eq. 59), not the variance of a random mu_c.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import stats

from throw_planner.arm import JOINT_COUNT, ArmModel
from throw_planner.uncertainty import BUDGET_SOURCES, Uncertainty
from throw_sim.plant import TorqueProgram, simulate_throws

ARM_FIELDS = {"link_mass": "link_masses", "link_length": "link_lengths",
              "viscous_friction": "viscous_friction"}


def draw_model_perturbations(uncertainty: Uncertainty, trials: int,
                             seed: int) -> dict[str, np.ndarray]:
    """Normal draws (trials,) of every budget source but Coulomb friction, in the order
    of BUDGET_SOURCES (zeros where a std is 0), from one seeded generator."""
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}")
    rng = np.random.default_rng(seed)
    stds = uncertainty.source_stds()
    return {source: rng.normal(0.0, stds[source], trials) if stds[source] > 0 else
            np.zeros(trials) for source in BUDGET_SOURCES if source != "coulomb_friction"}


def simulate_model_trials(arm: ArmModel, program: TorqueProgram,
                          draws: dict[str, np.ndarray], substeps: int = 1,
                          landing_height: float = 0.0) -> np.ndarray:
    """The landing x of each trial (NaN where it failed)."""
    trials = len(draws["release_delay"])
    lightest = arm.payload_mass + float(np.min(draws["payload_mass"]))
    if lightest < 0:
        raise ValueError(f"a trial's payload would be {lightest:.4g} kg: the payload std needs "
                         "a nominal arm.payload_mass of about 4 stds or more")
    landings = np.empty(trials)
    for k in range(trials):
        changes = {}
        for kind, name in ARM_FIELDS.items():
            nominal = np.asarray(getattr(arm, name), dtype=float)
            changes[name] = tuple(nominal + [draws[f"{kind}_{j + 1}"][k]
                                             for j in range(JOINT_COUNT)])
        changes["payload_mass"] = arm.payload_mass + draws["payload_mass"][k]
        gains = np.array([draws[f"torque_gain_{j + 1}"][k] for j in range(JOINT_COUNT)])
        offsets = np.array([draws[f"torque_offset_{j + 1}"][k] for j in range(JOINT_COUNT)])
        applied = replace(program, torque=program.torque * (1.0 + gains) + offsets)
        start = np.array([[draws[f"initial_angle_{j + 1}"][k] for j in range(JOINT_COUNT)]])
        outcome = simulate_throws(replace(arm, **changes), applied, start, 0.0, substeps,
                                  landing_height=landing_height,
                                  release_delay=draws["release_delay"][k])
        landings[k] = outcome.landing_x[0]
    return landings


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
