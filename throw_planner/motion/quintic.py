"""The 5th-order end-effector path from rest to the release state (paper eqs 11, 12).

Plain arithmetic on numpy arrays or on scalars, so that the batched motion planner
and the compiled one (`motion.kernel`) evaluate the same function.
"""

from __future__ import annotations

import numpy as np


def quintic_rest_to_state(start: np.ndarray, end: np.ndarray, end_velocity: np.ndarray,
                          duration: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """5th-order polynomial (eq. 11) at normalized time s = t / t_r in [0, 1].

    Boundary conditions (eq. 12, as the paper's results imply): at rest at s = 0 (zero
    velocity and acceleration); at s = 1 the end position, the end velocity and zero
    acceleration. Returns position, velocity and acceleration in real time.
    """
    delta = end - start
    scaled_velocity = end_velocity * duration
    s2, s3 = s * s, s * s * s
    position = start + delta * s3 * (10 - 15 * s + 6 * s2) + scaled_velocity * s3 * (
        -4 + 7 * s - 3 * s2)
    velocity = (delta * s2 * (30 - 60 * s + 30 * s2)
                + scaled_velocity * s2 * (-12 + 28 * s - 15 * s2)) / duration
    acceleration = (delta * s * (60 - 180 * s + 120 * s2)
                    + scaled_velocity * s * (-24 + 84 * s - 60 * s2)) / duration**2
    return position, velocity, acceleration
