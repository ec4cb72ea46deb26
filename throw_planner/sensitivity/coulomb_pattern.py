"""The Coulomb friction's torque pattern delta_i along a motion (eqs 51, 52).

The paper samples delta_i = -sign(theta_dot_i). The trapezoidal model (eq. 25) takes a
pattern as linear between samples, so a velocity that changes sign inside an interval
is integrated as if it switched in the middle: an error of up to a sample's friction
torque, O(dT). A robust plan, whose Coulomb sensitivity is a small residual, shows it
(6% of the closed loop's at the paper's 5 m). Here the sample nearer a switch takes the
value that makes the two intervals beside it integrate the switched pattern exactly:
with the linearly interpolated velocity crossing zero at the fraction f of [i, i+1],

    f < 1/2: delta_i = -2 f sign(theta_dot_i),
    f > 1/2: delta_{i+1} = -2 (1 - f) sign(theta_dot_{i+1}),

continuous in the switch time (a switch at a sample gives 0 there, as sign(0) = 0). A
joint leaving rest at its first sample takes the sign it leaves with. One scalar
function: compiled into the sweeps, and as a ufunc for the numpy path.
"""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize


def coulomb_value(previous: float, now: float, following: float) -> float:
    """delta at a sample from theta_dot there and at its neighbours (a missing
    neighbour: pass `now`)."""
    if now == 0.0 and previous == 0.0:  # at rest before: the sign it leaves with
        return -np.sign(following)
    value = -np.sign(now)
    if now * following < 0.0:
        fraction = now / (now - following)
        if fraction < 0.5:
            value *= 2.0 * fraction
    if previous * now < 0.0:
        fraction = previous / (previous - now)
        if fraction > 0.5:
            value *= 2.0 * (1.0 - fraction)
    return value


compiled_coulomb_value = njit(cache=True, inline="always", error_model="numpy")(coulomb_value)
_coulomb_values = vectorize(["float64(float64, float64, float64)"], cache=True)(coulomb_value)


def coulomb_pattern(theta_dot: np.ndarray) -> np.ndarray:
    """delta_i of every sample (3, K, Nmax) of joint velocities (3, K, Nmax) (samples
    before a candidate's first are at rest)."""
    previous = np.concatenate([theta_dot[..., :1], theta_dot[..., :-1]], axis=-1)
    following = np.concatenate([theta_dot[..., 1:], theta_dot[..., -1:]], axis=-1)
    # the compiled ufunc may divide before its branch is taken: the flags are not results
    with np.errstate(divide="ignore", invalid="ignore"):
        return _coulomb_values(previous, theta_dot, following)
