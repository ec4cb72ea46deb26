"""Release state and landing (eqs 7-10, 13, 37-46) against the paper and closed forms."""

import numpy as np
import pytest

from throw_planner.model.arm import inverse3, matmul3
from throw_planner.motion.ballistics import (
    ThrowTask,
    landing_gradient,
    landing_x,
    parabola_coefficients,
    release_state,
)
from throw_sim.plant import ballistic_landing

G = 9.81


@pytest.mark.parametrize(("release_x", "release_y", "release_time"), [
    (0.264, 0.912, 0.132), (0.180, 0.431, 0.090),  # Table II
    (0.284, 1.023, 0.142), (0.330, 1.277, 0.165),  # Table III
])
def test_release_state_matches_paper_tables(task, release_x, release_y, release_time):
    state = release_state(task, np.array([release_x]), G)
    assert state.position[1, 0] == pytest.approx(release_y, abs=5e-4)
    assert state.time[0] == pytest.approx(release_time, abs=5e-4)
    assert state.velocity[0, 0] == 2.0  # eq. 9


def test_release_lies_on_the_flight_to_the_landing_point(task):
    state = release_state(task, np.linspace(0.11, 0.47, 10), G)
    flight_time, landing = ballistic_landing(state.position, state.velocity, G)
    np.testing.assert_allclose(landing, task.landing_x, atol=1e-12)
    np.testing.assert_allclose(state.time + flight_time, task.landing_time, atol=1e-12)
    # and arrives with the landing velocity
    np.testing.assert_allclose(state.velocity[1] - G * flight_time, task.landing_velocity[1],
                               atol=1e-12)
    np.testing.assert_allclose(landing_x(state.position, state.velocity, G), 5.0, atol=1e-12)


def test_orientation_points_link3_along_the_release_velocity(task):
    state = release_state(task, np.array([0.2, 0.4]), G)
    direction = np.stack([-np.sin(state.orientation), np.cos(state.orientation)])
    unit = state.velocity / np.linalg.norm(state.velocity, axis=0)
    np.testing.assert_allclose(direction, unit, atol=1e-12)
    # eq. 13 as printed, for the ascending release of the paper
    np.testing.assert_allclose(state.orientation,
                               -np.arctan(state.velocity[0] / state.velocity[1]), atol=1e-12)


def closed_form_landing(state: np.ndarray) -> float:
    x, y, vx, vy = state
    return x + vx * (vy + np.sqrt(vy * vy + 2 * G * y)) / G


def test_landing_gradient_matches_differentiated_closed_form():
    rng = np.random.default_rng(1)
    for _ in range(20):
        state = np.array([rng.uniform(-1, 1), rng.uniform(0.1, 2), rng.uniform(0.5, 4),
                          rng.uniform(-3, 12)])
        d_position, d_velocity = landing_gradient(state[:2, None], state[2:, None], G)
        analytic = np.concatenate([d_position[:, 0], d_velocity[:, 0]])
        # complex step: exact to rounding, no step-size trade-off
        numeric = [closed_form_landing(state + 1e-30j * e).imag / 1e-30 for e in np.eye(4)]
        np.testing.assert_allclose(analytic, numeric, rtol=1e-9)


def paper_parabola(x, x_dot, y, y_dot):
    """[a, b, c] = X^-1 Y with X, Y of eqs 38, 39 formed literally."""
    one, zero = np.ones_like(x), np.zeros_like(x)
    flight = np.stack([np.stack([x * x, x, one]), np.stack([2 * x * x_dot, x_dot, zero]),
                       np.stack([2 * x_dot**2, zero, zero])])  # eq. 38
    return matmul3(inverse3(flight), np.stack([y, y_dot, np.full_like(y, -G)]))  # eq. 39


def paper_landing(position, velocity, height=0.0):
    """x_l by eq. 40, the descending root of the parabola of eqs 37-39."""
    a, b, c = paper_parabola(position[0], velocity[0], position[1] - height, velocity[1])
    return (-b - np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)


def paper_landing_gradient(position, velocity, height=0.0):
    """Eqs 41-46 formed literally: d x_l / d (a, b, c) and d (a, b, c) / d s by
    dX^-1/ds Y = -X^-1 dX/ds a, with X, Y of eqs 38, 39."""
    x, y = position[0], position[1] - height
    x_dot, y_dot = velocity
    one, zero = np.ones_like(x), np.zeros_like(x)
    flight = np.stack([np.stack([x * x, x, one]), np.stack([2 * x * x_dot, x_dot, zero]),
                       np.stack([2 * x_dot**2, zero, zero])])  # eq. 38
    x_inv = inverse3(flight)
    coeffs = matmul3(x_inv, np.stack([y, y_dot, np.full_like(y, -G)]))  # eq. 39
    a, b, c = coeffs
    disc = np.sqrt(b * b - 4.0 * a * c)  # eq. 43
    dxl_da = np.stack([(b * b - 2.0 * a * c + b * disc) / (2.0 * a * a * disc),
                       -(b + disc) / (2.0 * a * disc), 1.0 / disc])  # eq. 42
    dX_dx = np.stack([np.stack([2 * x, one, zero]), np.stack([2 * x_dot, zero, zero]),
                      np.stack([zero, zero, zero])])
    dX_dxdot = np.stack([np.stack([zero, zero, zero]), np.stack([2 * x, one, zero]),
                         np.stack([4 * x_dot, zero, zero])])
    da = [-matmul3(x_inv, matmul3(dX_dx, coeffs)), x_inv[:, 0],  # eqs 44-46
          -matmul3(x_inv, matmul3(dX_dxdot, coeffs)), x_inv[:, 1]]
    return np.stack([np.sum(dxl_da * d, axis=0) for d in da])  # eq. 41


@pytest.mark.parametrize("height", [0.0, 0.6])
def test_parabola_landing_and_gradient_equal_eqs_37_to_46_formed_literally(height):
    rng = np.random.default_rng(2)
    position = np.stack([rng.uniform(-1, 1, 50), rng.uniform(0.7, 2, 50)])
    velocity = np.stack([rng.uniform(0.5, 4, 50), rng.uniform(-3, 12, 50)])
    np.testing.assert_allclose(
        parabola_coefficients(position[0], velocity[0], position[1], velocity[1], G),
        paper_parabola(position[0], velocity[0], position[1], velocity[1]), rtol=1e-10)
    np.testing.assert_allclose(landing_x(position, velocity, G, height),
                               paper_landing(position, velocity, height), rtol=1e-12)
    d_position, d_velocity = landing_gradient(position, velocity, G, height)
    np.testing.assert_allclose(np.concatenate([d_position, d_velocity]),
                               paper_landing_gradient(position, velocity, height),
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"landing_velocity": (0.0, -12.0)}, "v_x must be positive"),
    ({"landing_velocity": (2.0, 1.0)}, "v_y must be negative"),
    ({"landing_time": -1.0}, "task.landing_time must be positive"),
    ({"landing_x": float("nan")}, "must be finite"),
])
def test_bad_task_is_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ThrowTask(**kwargs)


def test_a_task_aimed_elsewhere_keeps_everything_else():
    task = ThrowTask(landing_velocity=(3.0, -8.0), landing_height=0.4)
    assert task.aimed_at() == task
    moved = task.aimed_at(3.0)
    assert (moved.landing_x, moved.landing_height) == (3.0, 0.4)
    assert moved.landing_velocity == (3.0, -8.0)
    assert task.aimed_at(None, 0.0).landing_point == (task.landing_x, 0.0)
    with pytest.raises(ValueError, match="landing_height"):
        task.aimed_at(4.0, -0.1)
