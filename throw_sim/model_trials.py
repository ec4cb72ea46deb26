"""Monte-Carlo over every model source of the uncertainty budget.

Each trial is the plant with its own arm (link masses, lengths, viscous friction,
payload off by normal draws), its own actuators (applied torque (1 + k) tau + o per
joint of the servo's command tau, feedback included), its own start (theta(0) offsets,
eq. 59), its own mu_c and its own release moment, run one trial at a time (a trial's arm
is its own dynamics, which the batch kernel shares). The paper's two sources are drawn
as in `montecarlo.draw_perturbations` (the budget's Coulomb term is the paper's
magnitude mu_c^2 (d x_l/d mu_c)^2, not the variance of a random mu_c); the model sources
here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel
from throw_planner.sensitivity.uncertainty import MODEL_SOURCES, Uncertainty
from throw_sim.plant import ThrowOutcome, TorqueProgram, simulate_throws

MODEL_STREAM = 1  # the model draws come from (seed, MODEL_STREAM), apart from eq. 59's
ARM_FIELDS = {"link_mass": "link_masses", "link_length": "link_lengths",
              "viscous_friction": "viscous_friction"}
# Central-difference steps of plant_sensitivity, by source kind. The landing is far from
# linear in the release delay (the end-effector's jerk jumps at the release: a 10 us
# step is 0.5% off the slope), hence its small step.
DIFFERENCE_STEPS = {"link_mass": 1e-4, "link_length": 1e-5, "viscous_friction": 1e-4,
                    "torque_gain": 1e-5, "torque_offset": 1e-4, "payload_mass": 1e-4,
                    "release_delay": 1e-7}


def draw_model_perturbations(uncertainty: Uncertainty, trials: int,
                             seed: int) -> dict[str, np.ndarray]:
    """Normal draws (trials,) of every model source (MODEL_SOURCES; zeros where a std is
    0) from one generator seeded by (seed, MODEL_STREAM): trial k gets the same draws
    whatever engine throws it."""
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}")
    rng = np.random.default_rng([seed, MODEL_STREAM])
    stds = uncertainty.source_stds()
    return {source: rng.normal(0.0, stds[source], trials) if stds[source] > 0 else
            np.zeros(trials) for source in MODEL_SOURCES}


def check_model_draws(arm: ArmModel, program: TorqueProgram,
                      draws: Mapping[str, np.ndarray]) -> None:
    """Every trial's payload must stay a mass and its release within the program;
    ValueError names the parameters if not."""
    lightest = arm.payload_mass + float(np.min(draws["payload_mass"]))
    if lightest < 0:
        raise ValueError(f"a trial's payload would be {lightest:.4g} kg: "
                         "uncertainty.payload_mass_std needs a nominal arm.payload_mass of "
                         "about 4 stds or more, or 0 for a massless ball (the paper's "
                         "arm: config/massless_ball.yaml after config/throw_cell.yaml)")
    delays = draws["release_delay"]
    early, late = -program.release_time, program.end_time - program.release_time
    if np.any((delays < early) | (delays > late)):
        raise ValueError(f"a trial's release delay would be {float(np.max(np.abs(delays))):.4g}"
                         f" s, outside the throw's [{early:.4g}, {late:.4g}] s: "
                         "uncertainty.release_delay_std is too long for the follow-through "
                         "(planner.braking_time_range)")


def perturbed_arm(arm: ArmModel, values: Mapping[str, float]) -> tuple[ArmModel, float]:
    """One trial's arm (its actuators applying (1 + k) tau + o of every command tau) and
    its release delay, from the trial's value of every model source (missing sources: 0)."""
    def per_joint(kind: str) -> np.ndarray:
        return np.array([values.get(f"{kind}_{j + 1}", 0.0) for j in range(JOINT_COUNT)])

    changes = {name: tuple(np.asarray(getattr(arm, name), dtype=float) + per_joint(kind))
               for kind, name in ARM_FIELDS.items()}
    changes["payload_mass"] = arm.payload_mass + values.get("payload_mass", 0.0)
    # the trial's actuators on top of the arm's, on the servo's whole command (the plan's
    # torque and the feedback): (1 + k)((1 + k_arm) tau + o_arm) + o
    gain = 1.0 + per_joint("torque_gain")
    changes["torque_gain"] = tuple(gain * (1.0 + np.asarray(arm.torque_gain)) - 1.0)
    changes["torque_offset"] = tuple(gain * np.asarray(arm.torque_offset)
                                     + per_joint("torque_offset"))
    return replace(arm, **changes), float(values.get("release_delay", 0.0))


def simulate_model_trials(arm: ArmModel, program: TorqueProgram, initial_offset: np.ndarray,
                          coulomb_friction: np.ndarray, draws: Mapping[str, np.ndarray],
                          substeps: int = 1, landing_height: float = 0.0,
                          release_delay: np.ndarray | float = 0.0,
                          torque_limits: np.ndarray | None = None) -> ThrowOutcome:
    """Every trial with its theta(0) offset (K, 3), its mu_c ((K,) or per joint (K, 3))
    and its model draws, one trial at a time (each trial's arm is its own dynamics);
    release_delay (K,) is added to the draws'."""
    check_model_draws(arm, program, draws)
    extra_delay = np.broadcast_to(np.asarray(release_delay, dtype=float), (len(initial_offset),))
    outcomes = []
    for k in range(len(initial_offset)):
        trial_arm, delay = perturbed_arm(
            arm, {source: values[k] for source, values in draws.items()})
        outcomes.append(simulate_throws(trial_arm, program, initial_offset[k:k + 1],
                                        coulomb_friction[k:k + 1], substeps,
                                        landing_height=landing_height,
                                        release_delay=delay + extra_delay[k],
                                        torque_limits=torque_limits))
    return ThrowOutcome.concatenate(outcomes)


def plant_sensitivity(arm: ArmModel, program: TorqueProgram, source: str, substeps: int = 4,
                      landing_height: float = 0.0) -> float:
    """d x_l / dp of the nonlinear plant for one model source, by central differences
    (one-sided, second order, for a payload too light to take the step off)."""
    kind = source if source in DIFFERENCE_STEPS else source.rpartition("_")[0]
    step = DIFFERENCE_STEPS[kind]

    def landing(delta: float) -> float:
        trial_arm, delay = perturbed_arm(arm, {source: delta})
        return float(simulate_throws(trial_arm, program, np.zeros((1, 3)), 0.0, substeps,
                                     landing_height=landing_height,
                                     release_delay=delay).landing_x[0])

    if source == "payload_mass" and arm.payload_mass < step:
        return (-3 * landing(0.0) + 4 * landing(step) - landing(2 * step)) / (2 * step)
    return (landing(step) - landing(-step)) / (2 * step)
