"""The arm's model from recorded throws: least squares on the inverse dynamics' regressor.

The real arm applies (1 + k) tau + o for a commanded torque tau and moves by its own
masses, viscous and Coulomb friction (eq. 17 with eq. 50 per joint):

    (1 + k_j) tau_j + o_j = ID_j(theta, theta_dot, theta_ddot; m, m_p, b) + mu_j sign(theta_dot_j).

ID is linear in the link masses, the payload and the viscous frictions, so with the
nominal model's ID_0, its applied torque A_0 = (1 + k_0) tau + o_0 - mu_0 sign(theta_dot)
(`ArmModel.applied_torque`) and the torque patterns of `model.perturbation`, the residual
of the nominal model is linear in the parameters' errors:

    ID_0 - A_0 = sum_p pattern_p dp - d_mu sign(theta_dot).

One combination is not in the data: scaling every mass, friction, offset and (1 + k)
together moves nothing. The identification fixes k_1 = 0, so what it reports is in
units of joint 1's actuator: masses and frictions over (1 + k_1), torque gains k_j as
(1 + k_j) / (1 + k_1) - 1, offsets over (1 + k_1). A plan computed with these
parameters commands the same torques as one with the true ones (`identifiable_truth`
maps a true arm to them). Link lengths are not identified: the joint data see them only
through the dynamics, where they are indistinguishable from the mass distribution.

The release delay is apart from the dynamics: the ball's release time against the
commanded one, where the throws know it (`ReleaseDelay`).

Accelerations are central differences of the recorded velocities, theta_ddot_i =
(theta_dot_{i+1} - theta_dot_{i-1}) / (2 dt), second order. A sample is used when the
window of two samples either side of it lies on one side of the release (the payload
leaves with the ball) and every joint moves faster than `min_speed` throughout it: near
zero velocity the Coulomb torque switches within a step (a light link chatters about
rest there: the paper's link 3 under 0.5 Nm changes its speed by 0.09 rad/s in a 1 ms
step).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from throw_planner.model.arm import JOINT_COUNT, ArmModel
from throw_planner.model.perturbation import torque_patterns_along

MODEL_PARAMETERS = (*(f"link_mass_{j + 1}" for j in range(JOINT_COUNT)), "payload_mass",
                    *(f"viscous_friction_{j + 1}" for j in range(JOINT_COUNT)))
ACTUATOR_PARAMETERS = ("torque_gain_2", "torque_gain_3",
                       *(f"torque_offset_{j + 1}" for j in range(JOINT_COUNT)),
                       *(f"coulomb_friction_{j + 1}" for j in range(JOINT_COUNT)))
PARAMETERS = (*MODEL_PARAMETERS, *ACTUATOR_PARAMETERS)
"""What the data determine, by the budget's source names (see the module)."""

UNITS = {"link_mass": "kg", "payload_mass": "kg", "viscous_friction": "Nm s/rad",
         "torque_gain": "-", "torque_offset": "Nm", "coulomb_friction": "Nm",
         "release_delay": "s", "release_delay_jitter": "s"}
CONDITION_LIMIT = 1e8  # of the column-scaled regressor: beyond it the data determine
# a combination of parameters no better than the arithmetic does
MIN_SPEED = 0.2  # [rad/s] slower joints leave a sample out (see the module)
SPEED_MARGIN = 2.5  # the covariance covers the estimate's move when the least speed is this
# much higher: with Coulomb friction the slow samples carry its split from the offsets
# (21 throws of the paper's arm at 3, 5, 7 m: link 1's mass 7 stds of the fit alone off)
STAMP_RESOLUTION = 1e-9  # [s]: stamps carry nanoseconds, the least a delay is known to
Z95 = 1.959963984540054  # two-sided 95% quantile of the normal distribution


@dataclass(frozen=True)
class RecordedThrow:
    """One throw as recorded: the arm's samples at equal steps in planar angles, the
    commanded torques, and when the ball left (inf: it never did)."""

    time_step: float
    theta: np.ndarray  # (N, 3)
    theta_dot: np.ndarray  # (N, 3)
    torque: np.ndarray  # (N, 3), commanded
    release_time: float = float("inf")  # [s] after the first sample
    planned_release_time: float = float("nan")  # the commanded release [s]; NaN: unknown

    def __post_init__(self) -> None:
        for name in ("theta", "theta_dot", "torque"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.ndim != 2 or values.shape[1] != JOINT_COUNT:
                raise ValueError(f"a recorded throw's {name} must be (N, 3), got "
                                 f"{values.shape}")
            if not np.all(np.isfinite(values)):
                raise ValueError(f"a recorded throw's {name} must be finite")
            object.__setattr__(self, name, values)
        if not len(self.theta) == len(self.theta_dot) == len(self.torque):
            raise ValueError("a recorded throw's theta, theta_dot and torque must have the "
                             "same samples")
        if not np.isfinite(self.time_step) or self.time_step <= 0:
            raise ValueError(f"a recorded throw's time_step must be positive, got "
                             f"{self.time_step}")


@dataclass(frozen=True)
class ReleaseDelay:
    """The gripper's delay after the commanded release, over the throws that know both:
    its mean and jitter (std) with their standard errors [s]."""

    mean: float
    mean_std: float
    jitter: float
    jitter_std: float
    throws: int

    @classmethod
    def of(cls, throws: Sequence[RecordedThrow]) -> ReleaseDelay | None:
        """The delay of the throws' releases, None for fewer than two that know both."""
        delays = np.array([t.release_time - t.planned_release_time for t in throws])
        delays = delays[np.isfinite(delays)]
        if len(delays) < 2:
            return None
        jitter = float(np.std(delays, ddof=1))
        return cls(float(np.mean(delays)),
                   max(jitter / np.sqrt(len(delays)), STAMP_RESOLUTION), jitter,
                   max(jitter / np.sqrt(2.0 * (len(delays) - 1)), STAMP_RESOLUTION),
                   len(delays))


@dataclass(frozen=True)
class Identification:
    """Identified parameters (PARAMETERS order) as errors of the nominal arm, their
    covariance and how well the model then explains the recorded torques."""

    nominal: ArmModel
    estimate: np.ndarray  # (P,): identified minus nominal (`nominal_values`)
    covariance: np.ndarray  # (P, P)
    residual_rms: np.ndarray  # (3,): per joint, of the identified model [Nm]
    nominal_residual_rms: np.ndarray  # (3,): of the nominal model [Nm]
    throws: int
    samples: int
    condition: float  # of the column-scaled regressor
    # Coulomb frictions of joints that moved one way only: not in the data apart from
    # the joint's torque offset, which then holds o_j - mu_j sign(theta_dot_j); NaN here.
    one_way: tuple[str, ...] = ()
    release_delay: ReleaseDelay | None = None  # None: the throws do not know their plans'

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def values(self) -> dict[str, float]:
        """The identified value of each parameter (nominal plus its error; NaN for a
        one-way joint's Coulomb friction)."""
        nominal = nominal_values(self.nominal)
        return {name: nominal[name] + float(delta)
                for name, delta in zip(PARAMETERS, self.estimate, strict=True)}

    def intervals(self, z: float = Z95) -> dict[str, tuple[float, float]]:
        """The 95% interval (default) of each parameter's value."""
        return {name: (value - z * std, value + z * std) for (name, value), std in zip(
            self.values().items(), self.std, strict=True)}

    def arm(self) -> ArmModel:
        """The nominal arm with the identified masses, payload, frictions and actuators
        (a one-way joint's Coulomb friction stays the nominal: its offset holds it)."""
        values = {**nominal_values(self.nominal), **{
            name: value for name, value in self.values().items() if np.isfinite(value)}}

        def joints(kind: str, floor: float = -np.inf) -> tuple[float, ...]:
            return tuple(max(values[f"{kind}_{j + 1}"], floor) for j in range(JOINT_COUNT))

        return replace(self.nominal, link_masses=joints("link_mass"),
                       payload_mass=max(values["payload_mass"], 0.0),
                       viscous_friction=joints("viscous_friction", 0.0),
                       torque_gain=joints("torque_gain"), torque_offset=joints("torque_offset"),
                       coulomb_friction=joints("coulomb_friction", 0.0))


def unit(name: str) -> str:
    """The unit of a parameter of PARAMETERS."""
    return UNITS[name.rpartition("_")[0] if name[-1].isdigit() else name]


def nominal_values(arm: ArmModel) -> dict[str, float]:
    """Every parameter's nominal value: the arm's masses, frictions and actuators (torque
    gain k_1 too, which the fit keeps; offsets in planar angles' signs)."""
    values = {"payload_mass": float(arm.payload_mass)}
    for j in range(JOINT_COUNT):
        for name, field in (("link_mass", "link_masses"),
                            ("viscous_friction", "viscous_friction"),
                            ("torque_gain", "torque_gain"), ("torque_offset", "torque_offset"),
                            ("coulomb_friction", "coulomb_friction")):
            values[f"{name}_{j + 1}"] = float(getattr(arm, field)[j])
    return values


def identifiable_truth(arm: ArmModel, values: Mapping[str, float]) -> dict[str, float]:
    """What the identification should find for a true arm: the nominal arm with errors
    `values` (the budget's source names: link_mass_j, payload_mass, viscous_friction_j,
    coulomb_friction_j added; torque_gain_j and torque_offset_j those of actuators in
    front of the arm's own, (1 + k)((1 + k_e) tau + o_e) + o, as `throw_sim` composes
    them), in units of joint 1's actuator (see the module)."""
    nominal = nominal_values(arm)
    scale = 1.0 + values.get("torque_gain_1", 0.0)
    truth = {}
    for name in PARAMETERS:
        kind, _, joint = name.rpartition("_")
        if kind == "torque_gain":
            truth[name] = (1.0 + nominal[name]) * (1.0 + values.get(name, 0.0)) / scale - 1.0
        elif kind == "torque_offset":
            gain = 1.0 + nominal[f"torque_gain_{joint}"]
            truth[name] = (gain * values.get(name, 0.0) + nominal[name]) / scale
        else:
            truth[name] = (nominal[name] + values.get(name, 0.0)) / scale
    return truth


def identify(arm: ArmModel, throws: Sequence[RecordedThrow],
             min_speed: float = MIN_SPEED) -> Identification:
    """Weighted least squares of PARAMETERS on the recorded throws (see the module); the
    weights are each joint's residual variance after an unweighted first pass.

    The covariance is the fit's, for residuals as if independent, plus d d^T for the
    differentiation's error: d is how far the estimate moves when the accelerations'
    differences reach two samples either side instead of one (four times the central
    difference's O(dt^2) error, so d overstates it threefold; it also covers the errors
    that do not shrink with dt), plus f f^T for the samples' selection: f is how far it
    moves when the least speed is SPEED_MARGIN times min_speed.

    A joint that moved one way only (in the samples used) has a Coulomb torque that
    is a constant, as its offset is: the fit leaves its friction out (`one_way`).
    ValueError if no sample is usable or the samples leave a combination of parameters
    undetermined (an arm that never moved, a joint that stood still).
    """
    if not throws:
        raise ValueError("no recorded throws to identify from")
    fine, coarse = ([_regression(arm, throw, min_speed, reach) for throw in throws]
                    for reach in (1, 2))
    faster = [_regression(arm, throw, SPEED_MARGIN * min_speed, 1) for throw in throws]
    used = [k for k, block in enumerate(fine) if block is not None]
    if not used:
        raise ValueError(f"none of the {len(throws)} recorded throws has a usable sample: "
                         f"every joint must move faster than min_speed ({min_speed} rad/s) "
                         "for five samples in a row")
    regressor, target = (np.concatenate([fine[k][n] for k in used], axis=1) for n in (0, 1))
    coarse_regressor, coarse_target = (np.concatenate([coarse[k][n] for k in used], axis=1)
                                       for n in (0, 1))  # the same samples (window 2)
    faster = [block for block in faster if block is not None]
    faster_regressor, faster_target = ((np.concatenate([b[n] for b in faster], axis=1)
                                        for n in (0, 1)) if faster else (None, None))
    fitted = np.ones(len(PARAMETERS), dtype=bool)
    for j in range(JOINT_COUNT):  # its column is -sign(theta_dot_j): one value, an offset's
        column = PARAMETERS.index(f"coulomb_friction_{j + 1}")
        fitted[column] = len(np.unique(regressor[j, :, column])) > 1
    estimate, covariance, residual, condition = _fit(
        regressor[..., fitted], target, coarse_regressor[..., fitted], coarse_target,
        None if faster_regressor is None else (faster_regressor[..., fitted], faster_target),
        [name for name, keep in zip(PARAMETERS, fitted, strict=True) if keep], len(used))
    full_estimate = np.full(len(PARAMETERS), np.nan)
    full_estimate[fitted] = estimate
    full_covariance = np.full((len(PARAMETERS),) * 2, np.nan)
    full_covariance[np.ix_(fitted, fitted)] = covariance
    return Identification(arm, full_estimate, full_covariance,
                          np.sqrt(np.mean(residual**2, axis=1)),
                          np.sqrt(np.mean(target**2, axis=1)), len(used), target.shape[1],
                          condition, tuple(np.array(PARAMETERS)[~fitted].tolist()),
                          ReleaseDelay.of(throws))


def _fit(regressor: np.ndarray, target: np.ndarray, coarse_regressor: np.ndarray,
         coarse_target: np.ndarray, faster: tuple[np.ndarray, np.ndarray] | None,
         names: list[str], throws: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(estimate, covariance, residual, condition) of `identify`'s fit of these columns;
    faster: the regression of the samples above SPEED_MARGIN times the least speed."""
    samples = target.shape[1]
    if (condition := _condition(regressor)) > CONDITION_LIMIT:
        flat = regressor.reshape(-1, len(names))
        scale = np.sqrt(np.sum(flat**2, axis=0))
        raise ValueError(f"the {samples} usable samples of {throws} throws do not "
                         f"determine {_undetermined(flat, scale, names)}: the throws must "
                         "move every joint at changing speeds")
    first = _least_squares(regressor, target, np.ones(JOINT_COUNT))
    weights = 1.0 / np.maximum(np.mean(_residual(regressor, target, first)**2, axis=1), 1e-30)
    estimate = _least_squares(regressor, target, weights)
    residual = _residual(regressor, target, estimate)
    variance = np.mean(residual**2, axis=1) * residual.size / max(
        residual.size - len(PARAMETERS), 1)
    information = np.einsum("jsp,j,jsq->pq", regressor, 1.0 / variance, regressor)
    covariance = np.linalg.inv(information)
    for other in ((coarse_regressor, coarse_target), faster):
        if other is not None and _condition(other[0]) <= CONDITION_LIMIT:
            difference = estimate - _least_squares(*other, weights)
            covariance += np.outer(difference, difference)
    return estimate, covariance, residual, float(condition)


def _condition(regressor: np.ndarray) -> float:
    """Of the column-scaled regressor (inf if a column is zero)."""
    flat = regressor.reshape(-1, regressor.shape[-1])
    scale = np.sqrt(np.sum(flat**2, axis=0))
    return float(np.linalg.cond(flat / scale)) if np.all(scale > 0) else np.inf


def _residual(regressor: np.ndarray, target: np.ndarray, estimate: np.ndarray) -> np.ndarray:
    return target - np.einsum("jsp,p->js", regressor, estimate)


def _least_squares(regressor: np.ndarray, target: np.ndarray,
                   weights: np.ndarray) -> np.ndarray:
    root = np.sqrt(weights)[:, None]
    flat = (regressor * root[..., None]).reshape(-1, regressor.shape[-1])
    scale = np.sqrt(np.sum(flat**2, axis=0))
    solution, *_ = np.linalg.lstsq(flat / scale, (target * root).ravel(), rcond=None)
    return solution / scale


def _undetermined(flat: np.ndarray, scale: np.ndarray, names: list[str]) -> str:
    """The parameters of the combination the data determine least."""
    if np.any(scale == 0):
        return ", ".join(name for name, s in zip(names, scale, strict=True) if s == 0)
    direction = np.linalg.svd(flat / scale)[2][-1]
    weights = np.abs(direction) / np.max(np.abs(direction))
    return "a combination of " + ", ".join(
        name for name, w in zip(names, weights, strict=True) if w > 0.2)


def _regression(arm: ArmModel, throw: RecordedThrow, min_speed: float,
                reach: int, window: int = 2) -> tuple[np.ndarray, ...] | None:
    """(regressor (3, S, P), target ID_0 - tau (3, S)) of a throw's usable samples (those
    whose `window` samples either side qualify), with accelerations from the velocities
    `reach` samples either side."""
    n = len(throw.theta)
    if n < 2 * window + 1:
        return None
    index = np.arange(window, n - window)
    release = throw.release_time / throw.time_step  # in samples
    before, after = index - window, index + window
    loaded = after <= release + 1e-9
    released = before >= release - 1e-9
    speed, signs = np.abs(throw.theta_dot), np.sign(throw.theta_dot)  # (N, 3)
    steady = np.all((signs[before] == signs[index]) & (signs[after] == signs[index])
                    & (np.minimum(np.minimum(speed[before], speed[index]),
                                  speed[after]) > min_speed), axis=1)
    index = index[(loaded | released) & steady]
    if len(index) == 0:
        return None
    theta, theta_dot = throw.theta[index].T, throw.theta_dot[index].T
    theta_ddot = (throw.theta_dot[index + reach] - throw.theta_dot[index - reach]).T / (
        2.0 * reach * throw.time_step)
    torque = throw.torque[index].T
    carrying = index + window <= release + 1e-9
    columns = np.zeros((JOINT_COUNT, len(index), len(PARAMETERS)))
    target = np.empty((JOINT_COUNT, len(index)))
    for part, model in ((carrying, arm), (~carrying, arm.released)):
        if not np.any(part):
            continue
        args = (theta[:, part], theta_dot[:, part], theta_ddot[:, part], torque[:, part])
        applied = model.applied_torque(args[3], args[1]) if model.actuated else args[3]
        target[:, part] = model.inverse_dynamics(*args[:3]) - applied
        patterns = torque_patterns_along(model, *args, sources=_PATTERN_SOURCES)
        for p, name in enumerate(PARAMETERS):
            if name in patterns and (name != "payload_mass" or part is carrying):
                columns[:, part, p] = patterns[name]
    for j in range(JOINT_COUNT):  # -mu_j sign(theta_dot_j) e_j
        columns[j, :, PARAMETERS.index(f"coulomb_friction_{j + 1}")] = -np.sign(theta_dot[j])
    return columns, target


_PATTERN_SOURCES = tuple(name for name in PARAMETERS if not name.startswith("coulomb"))
