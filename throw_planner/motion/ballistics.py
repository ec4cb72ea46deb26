"""The ball's flight: the task, the release state on its parabola, and the landing.

Paper Sec. II (eqs 4-10, 13) and Sec. IV-A.2 (eqs 37-46). Functions are vectorized
over release candidates (trailing batch axes).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

MAX_LANDING_HEIGHT = 10.0  # [m]: a bin, not the sky


@dataclass(frozen=True)
class ThrowTask:
    """Where and how the ball must land, and where the end-effector starts (eqs 55, 56)."""

    landing_x: float = 5.0
    landing_velocity: tuple[float, float] = (2.0, -12.0)
    landing_time: float = 2.5
    start_position: tuple[float, float] = (0.0, 0.5)
    start_orientation: float = 0.0
    landing_height: float = 0.0  # y_l: the ball descends through (x_l, y_l)
    # The cell's floor (a plane y = floor_height; None: none) and the margin that every
    # joint axis and the tool keep above it along the throw and its follow-through [m].
    floor_height: float | None = None
    floor_clearance: float = 0.0

    def __post_init__(self) -> None:
        values = [self.landing_x, *self.landing_velocity, self.landing_time,
                  *self.start_position, self.start_orientation, self.landing_height]
        if len(self.landing_velocity) != 2 or len(self.start_position) != 2:
            raise ValueError("task.landing_velocity and task.start_position must be [x, y] pairs")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"task parameters must be finite, got {values}")
        if self.landing_velocity[0] <= 0:
            raise ValueError(
                f"task.landing_velocity: v_x must be positive, got {self.landing_velocity[0]}")
        if self.landing_velocity[1] >= 0:
            raise ValueError(
                f"task.landing_velocity: v_y must be negative (descending), "
                f"got {self.landing_velocity[1]}")
        if self.landing_time <= 0:
            raise ValueError(f"task.landing_time must be positive, got {self.landing_time}")
        if not 0.0 <= self.landing_height <= MAX_LANDING_HEIGHT:
            raise ValueError(f"task.landing_height must be in [0, {MAX_LANDING_HEIGHT:g}] m, "
                             f"got {self.landing_height}")
        if self.floor_height is not None and not (
                np.isfinite(self.floor_height) and self.floor_height <= self.landing_height):
            raise ValueError(f"cell.floor_height must be finite and at most task.landing_height "
                             f"({self.landing_height}), got {self.floor_height}")
        if not (np.isfinite(self.floor_clearance) and self.floor_clearance >= 0):
            raise ValueError(f"planner.floor_clearance must be non-negative, "
                             f"got {self.floor_clearance}")

    @property
    def landing_point(self) -> tuple[float, float]:
        return self.landing_x, self.landing_height

    def aimed_at(self, landing_x: float | None = None,
                 landing_height: float | None = None) -> ThrowTask:
        """The task with another target; None keeps the task's own value."""
        changes = {name: value for name, value in (("landing_x", landing_x),
                                                    ("landing_height", landing_height))
                   if value is not None}
        return replace(self, **changes)


@dataclass(frozen=True)
class ReleaseState:
    """Ball state at release for each candidate release x (eqs 9, 10, 13)."""

    position: np.ndarray  # (2, *batch): x_r, y_r
    velocity: np.ndarray  # (2, *batch)
    time: np.ndarray  # t_r
    orientation: np.ndarray  # phi_r, from the vertical

    def take(self, k: int) -> ReleaseState:
        """Candidate k alone, keeping a batch axis of length 1."""
        pick = slice(k, k + 1)
        return ReleaseState(self.position[:, pick], self.velocity[:, pick], self.time[pick],
                            self.orientation[pick])


def parabola_coefficients(x: np.ndarray, x_dot: np.ndarray, y: np.ndarray, y_dot: np.ndarray,
                          gravity: float) -> np.ndarray:
    """[a, b, c] of y = a x^2 + b x + c through a point with a velocity (eqs 8, 37-39).

    X [a, b, c] = Y (eqs 38, 39) is triangular: 2 a x_dot^2 = -g, (2 a x + b) x_dot =
    y_dot, a x^2 + b x + c = y, solved here in that order (test_ballistics holds it
    equal to X^-1 Y formed literally)."""
    a = -gravity / (2.0 * np.asarray(x_dot, dtype=float) ** 2)
    b = y_dot / x_dot - 2.0 * a * x
    return np.stack([a, b, y - a * x * x - b * x])


def release_state(task: ThrowTask, release_x: np.ndarray, gravity: float) -> ReleaseState:
    """Release on the parabola through the landing point for given x_r (eqs 9, 10, 13)."""
    release_x = np.asarray(release_x, dtype=float)
    vx, vy = task.landing_velocity
    # one parabola, the task's, for every candidate
    a, b, c = parabola_coefficients(task.landing_x, vx, task.landing_height, vy, gravity)
    x_dot = np.full_like(release_x, vx)  # eq. 9
    time = task.landing_time - (task.landing_x - release_x) / x_dot  # eq. 9
    y = a * release_x**2 + b * release_x + c  # eq. 10
    y_dot = (2.0 * a * release_x + b) * x_dot  # eq. 10
    # eq. 13, phi_r = -atan(x_dot / y_dot), written with atan2 so that link 3 points
    # along the release velocity on the descending branch too.
    orientation = np.arctan2(-x_dot, y_dot)
    return ReleaseState(np.array([release_x, y]), np.array([x_dot, y_dot]), time, orientation)


def free_release_state(landing_point: tuple[float, float], release_position: np.ndarray,
                       flight_time: np.ndarray, release_time: np.ndarray,
                       gravity: float) -> ReleaseState:
    """Release at a point that reaches the landing point after a flight time.

    The free flight's counterpart of release_state: x_dot = (x_l - x_r) / T and
    y_l = y_r + y_dot T - g T^2 / 2 give the velocity; phi_r as in eq. 13.
    """
    # np.array, not np.stack: a quarter of the cost, and a search asks for a few throws
    # at a time hundreds of times
    position = np.array(release_position, dtype=float)
    x, y = position
    flight_time = np.asarray(flight_time, dtype=float)
    x_dot = (landing_point[0] - x) / flight_time
    y_dot = (landing_point[1] - y) / flight_time + 0.5 * gravity * flight_time
    time = np.empty_like(x)
    time[...] = release_time
    return ReleaseState(position, np.array([x_dot, y_dot]), time, np.arctan2(-x_dot, y_dot))


def flight_time(position: np.ndarray, velocity: np.ndarray, gravity: float,
                height: float = 0.0) -> np.ndarray:
    """Time from release until the ball descends through y = height; NaN if it never does."""
    with np.errstate(invalid="ignore"):
        return (velocity[1] + np.sqrt(velocity[1] ** 2 + 2.0 * gravity * (position[1] - height))
                ) / gravity


def landing_x(position: np.ndarray, velocity: np.ndarray, gravity: float,
              height: float = 0.0) -> np.ndarray:
    """Landing x_l for a release state at y = height; NaN where never reached.

    Eq. 40's root of the parabola (eqs 37-39), written as x_r + x_r_dot T with the
    flight time T: the same number without forming the parabola's coefficients."""
    return position[0] + velocity[0] * flight_time(position, velocity, gravity, height)


def landing_gradient(position: np.ndarray, velocity: np.ndarray, gravity: float,
                     height: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """d x_l / d x_r and d x_l / d x_r_dot at y = height, each (2, *batch) (eqs 41-46).

    Eqs 41-46 differentiate the parabola's coefficients; with x_l = x_r + x_r_dot T,
    T = (y_r_dot + D) / g and D = sqrt(y_r_dot^2 + 2 g (y_r - height)) the same
    derivatives are x_l,x = 1, x_l,y = x_dot / D, x_l,x_dot = T, x_l,y_dot = x_dot T / D
    (test_ballistics holds them equal to eqs 41-46 formed literally)."""
    x_dot, y_dot = velocity
    with np.errstate(invalid="ignore"):
        root = np.sqrt(y_dot**2 + 2.0 * gravity * (position[1] - height))
    time = (y_dot + root) / gravity
    return (np.stack([1.0 + 0.0 * root, x_dot / root]),  # all NaN where never reached
            np.stack([time, x_dot * time / root]))
