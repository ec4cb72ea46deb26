"""Planar 3-DOF arm: kinematics and rigid-body dynamics (paper Sec. II, eq. 17).

Joint angles are relative (theta1 from +x, theta2 and theta3 from the previous
link); link absolute angles are alpha = cumsum(theta). The end-effector point is the
tip of link 3; its orientation phi_e is measured from the vertical, so phi_e = 0
points link 3 straight up and alpha3 = phi_e + pi/2.

Every function works on arrays whose *leading* axis is the joint index and whose
trailing axes are any batch shape (samples of a trajectory, candidates, trials), so
one implementation serves the planner and the simulator. Matrices are shaped
(3, 3, *batch).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MASS_MODELS = ("uniform_rod", "point_mass")
JOINT_COUNT = 3


def cumulative(values: np.ndarray) -> np.ndarray:
    """Running sum over the leading (joint) axis: absolute angles alpha = S theta."""
    out = values.copy()
    for j in range(1, len(out)):
        out[j] += out[j - 1]
    return out


def reverse_cumsum(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """Sum from index i to the end along axis 0 or 1 (multiplication by S^T)."""
    out = np.array(values, copy=True)
    view = out if axis == 0 else np.swapaxes(out, 0, 1)
    for j in range(len(view) - 2, -1, -1):
        view[j] += view[j + 1]
    return out


def solve3(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve matrix @ x = rhs for batched 3x3 systems by the adjugate.

    matrix is (3, 3, *batch); rhs is (3, *batch) or (3, k, *batch).
    """
    (a, b, c), (d, e, f), (g, h, i) = matrix
    adjugate = np.array([[e * i - f * h, c * h - b * i, b * f - c * e],
                         [f * g - d * i, a * i - c * g, c * d - a * f],
                         [d * h - e * g, b * g - a * h, a * e - b * d]])
    det = a * adjugate[0, 0] + b * adjugate[1, 0] + c * adjugate[2, 0]
    if rhs.ndim == matrix.ndim - 1:
        return matmul3(adjugate, rhs) / det
    return matmul3(adjugate, rhs) / det[None]


def inverse3(matrix: np.ndarray) -> np.ndarray:
    """Batched inverse of (3, 3, *batch) matrices."""
    eye = np.eye(3).reshape((3, 3) + (1,) * (matrix.ndim - 2))
    return solve3(matrix, np.broadcast_to(eye, matrix.shape))


def matmul3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched product of (3, 3, *batch) with (3, 3, *batch) or (3, *batch)."""
    if b.ndim == a.ndim - 1:
        return np.einsum("ij...,j...->i...", a, b)
    return np.einsum("ij...,jk...->ik...", a, b)


def dynamic_parameters(link_lengths, link_masses, payload_mass: float,
                       mass_model: str) -> tuple[np.ndarray, np.ndarray]:
    """The coupling P (3, 3) and gravity moments w (3,) that the dynamics depend on
    (eq. 17 in absolute angles): M_jk = P_jk cos(alpha_j - alpha_k), w_j = sum_k m_k r_kj.
    Linear in the masses, quadratic in the lengths."""
    lengths = np.asarray(link_lengths, dtype=float)
    masses = np.asarray(link_masses, dtype=float)
    if mass_model == "uniform_rod":
        com, inertia = 0.5 * lengths, masses * lengths**2 / 12.0
    else:
        com, inertia = lengths.copy(), np.zeros(JOINT_COUNT)
    # lever[k, j]: distance along link j that moves the centre of mass of link k.
    lever = np.where(np.arange(3)[:, None] > np.arange(3)[None, :], lengths[None, :], 0.0)
    lever[np.diag_indices(3)] = com
    # Inertia in absolute angles: M_jk = P_jk cos(alpha_j - alpha_k) + delta_jk I_j;
    # a payload at the end-effector is one more point mass, moved by every link.
    coupling = (np.einsum("k,kj,kl->jl", masses, lever, lever) + np.diag(inertia)
                + payload_mass * np.outer(lengths, lengths))
    return coupling, masses @ lever + payload_mass * lengths


@dataclass(frozen=True)
class ArmModel:
    """Physical parameters of the arm (paper Table I) and the model choices."""

    link_lengths: tuple[float, float, float] = (1.0, 1.0, 0.2)
    link_masses: tuple[float, float, float] = (0.5, 0.5, 0.4)
    viscous_friction: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gravity: float = 9.81
    mass_model: str = "uniform_rod"
    elbow_up: bool = True  # elbow branch theta2 > 0
    joint_names: tuple[str, str, str] = ("joint1", "joint2", "joint3")
    payload_mass: float = 0.0  # point mass at the end-effector during the throw [kg]
    lengths: np.ndarray = field(init=False, repr=False, compare=False)
    coupling: np.ndarray = field(init=False, repr=False, compare=False)
    gravity_moment: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("link_lengths", "link_masses", "viscous_friction", "joint_names"):
            if len(getattr(self, name)) != JOINT_COUNT:
                raise ValueError(f"arm.{name} must have {JOINT_COUNT} entries")
            object.__setattr__(self, name, tuple(getattr(self, name)))  # hashable: cached
        if any(not np.isfinite(v) or v <= 0 for v in self.link_lengths):
            raise ValueError(f"arm.link_lengths must be positive, got {list(self.link_lengths)}")
        if any(not np.isfinite(v) or v <= 0 for v in self.link_masses):
            raise ValueError(f"arm.link_masses must be positive, got {list(self.link_masses)}")
        if any(not np.isfinite(v) or v < 0 for v in self.viscous_friction):
            raise ValueError(
                f"arm.viscous_friction must be non-negative, got {list(self.viscous_friction)}")
        if not np.isfinite(self.gravity) or self.gravity <= 0:
            raise ValueError(f"arm.gravity must be positive, got {self.gravity}")
        if not np.isfinite(self.payload_mass) or self.payload_mass < 0:
            raise ValueError(f"arm.payload_mass must be non-negative, got {self.payload_mass}")
        if self.mass_model not in MASS_MODELS:
            raise ValueError(f"arm.mass_model must be one of {', '.join(MASS_MODELS)}, "
                             f"got {self.mass_model!r}")
        coupling, gravity_moment = dynamic_parameters(self.link_lengths, self.link_masses,
                                                      self.payload_mass, self.mass_model)
        object.__setattr__(self, "lengths", np.asarray(self.link_lengths, dtype=float))
        object.__setattr__(self, "coupling", coupling)
        object.__setattr__(self, "gravity_moment", gravity_moment)

    # ----------------------------------------------------------------- kinematics
    def tip_position(self, theta: np.ndarray) -> np.ndarray:
        """End-effector (ball) position x_e = F(theta) (eq. 34), shape (2, *batch)."""
        alpha = cumulative(theta)
        return _tip_position(self._column(self.lengths, theta), np.cos(alpha), np.sin(alpha))

    def tip_jacobian(self, theta: np.ndarray) -> np.ndarray:
        """dF/dtheta, shape (2, 3, *batch)."""
        alpha = cumulative(theta)
        return _tip_jacobian(self._column(self.lengths, theta), np.cos(alpha), np.sin(alpha))

    def tip_velocity_jacobian(self, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """d(dF/dtheta theta_dot)/dtheta (eq. 36), shape (2, 3, *batch)."""
        alpha = cumulative(theta)
        return _tip_velocity_jacobian(self._column(self.lengths, theta), np.cos(alpha),
                                      np.sin(alpha), cumulative(theta_dot))

    def tip_state(self, theta: np.ndarray,
                  theta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """tip_position, tip_jacobian and tip_velocity_jacobian from one trigonometry."""
        alpha = cumulative(theta)
        lengths, cos, sin = self._column(self.lengths, theta), np.cos(alpha), np.sin(alpha)
        return (_tip_position(lengths, cos, sin), _tip_jacobian(lengths, cos, sin),
                _tip_velocity_jacobian(lengths, cos, sin, cumulative(theta_dot)))

    def pose(self, theta: np.ndarray) -> np.ndarray:
        """End-effector pose [x_e, y_e, phi_e], shape (3, *batch)."""
        phi = np.sum(theta, axis=0) - 0.5 * np.pi
        return np.concatenate([self.tip_position(theta), phi[None]])

    def pose_jacobian(self, theta: np.ndarray) -> np.ndarray:
        """d[x_e, y_e, phi_e]/dtheta, shape (3, 3, *batch)."""
        ones = np.ones((1, 3, *theta.shape[1:]))
        return np.concatenate([self.tip_jacobian(theta), ones])

    def _wrist(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wrist position (x, y) and cos(theta_2) for poses [x, y, phi]."""
        l1, l2, l3 = self.lengths
        alpha3 = pose[2] + 0.5 * np.pi
        wrist_x = pose[0] - l3 * np.cos(alpha3)
        wrist_y = pose[1] - l3 * np.sin(alpha3)
        return wrist_x, wrist_y, (wrist_x**2 + wrist_y**2 - l1**2 - l2**2) / (2.0 * l1 * l2)

    def elbow_clearance(self, pose: np.ndarray) -> np.ndarray:
        """1 - cos^2(theta_2) for poses: sin^2 of the elbow angle within reach, negative
        beyond it, 0 at a singular (stretched or folded) configuration."""
        return 1.0 - self._wrist(pose)[2] ** 2

    def inverse_kinematics(self, pose: np.ndarray) -> np.ndarray:
        """Joint angles for poses [x, y, phi] (3, *batch); NaN where out of reach."""
        l1, l2, _ = self.lengths
        alpha3 = pose[2] + 0.5 * np.pi
        wrist_x, wrist_y, cos_elbow = self._wrist(pose)
        with np.errstate(invalid="ignore"):
            theta2 = np.arccos(np.where(np.abs(cos_elbow) <= 1.0, cos_elbow, np.nan))
        if not self.elbow_up:
            theta2 = -theta2
        theta1 = np.arctan2(wrist_y, wrist_x) - np.arctan2(l2 * np.sin(theta2),
                                                           l1 + l2 * np.cos(theta2))
        theta3 = alpha3 - theta1 - theta2
        return np.stack([theta1, theta2, theta3])

    # ------------------------------------------------------------------- dynamics
    def mass_matrix(self, theta: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(theta) (eq. 17), shape (3, 3, *batch)."""
        return self._mass_matrix(_Configuration(theta))

    def inverse_dynamics(self, theta: np.ndarray, theta_dot: np.ndarray,
                         theta_ddot: np.ndarray) -> np.ndarray:
        """tau = M theta_ddot + C + K + b theta_dot (eq. 17 with viscous friction)."""
        config = _Configuration(theta)
        return reverse_cumsum(self._absolute_force(config, theta_dot, theta_ddot)) + (
            self._friction(theta) * theta_dot)

    def forward_dynamics(self, theta: np.ndarray, theta_dot: np.ndarray,
                         tau: np.ndarray) -> np.ndarray:
        """theta_ddot = M^-1 (tau - C - K - b theta_dot) (eq. 18)."""
        config = _Configuration(theta)
        bias = reverse_cumsum(self._absolute_force(config, theta_dot, None)) + (
            self._friction(theta) * theta_dot)
        return solve3(self._mass_matrix(config), tau - bias)

    def inverse_dynamics_derivatives(self, theta: np.ndarray, theta_dot: np.ndarray,
                                     theta_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic d tau/d theta and d tau/d theta_dot of inverse_dynamics, (3, 3, *batch)."""
        config = _Configuration(theta)
        alpha_dot, alpha_ddot = cumulative(theta_dot), cumulative(theta_ddot)
        coupling = self._matrix(self.coupling, theta)
        # E_j = sum_k P_jk [cos(a_j-a_k) a''_k + sin(a_j-a_k) a'_k^2] + g w_j cos(a_j);
        # d/d a_k of the sums, and -sum over k of the same terms on the diagonal.
        cross = coupling * (config.sin_diff * alpha_ddot[None]
                            - config.cos_diff * alpha_dot[None] ** 2)
        diagonal = -np.sum(cross, axis=1) - self.gravity * self._column(
            self.gravity_moment, theta) * config.sin
        d_alpha = cross + _diag(diagonal)
        d_alpha_dot = 2.0 * coupling * config.sin_diff * alpha_dot[None]
        friction = _diag(self._friction(theta) * np.ones_like(theta))
        return self._to_joint_space(d_alpha), self._to_joint_space(d_alpha_dot) + friction

    def inverse_dynamics_parameter_derivatives(
            self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
            d_coupling: np.ndarray, d_gravity_moment: np.ndarray) -> np.ndarray:
        """d tau / dp of inverse_dynamics for parameters p that move P and w by d_coupling
        (P, 3, 3) and d_gravity_moment (P, 3), (P, 3, *batch): tau is linear in P and w,
        and its viscous term depends on neither."""
        config = _Configuration(theta)
        force = (np.einsum("pjk,jk...->pj...", np.asarray(d_coupling),
                           _force_terms(config, theta_dot, theta_ddot))
                 + self.gravity * np.einsum("pj,j...->pj...", np.asarray(d_gravity_moment),
                                            config.cos))
        return reverse_cumsum(force, axis=1)

    def energy(self, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """Kinetic plus potential energy of the arm."""
        config = _Configuration(theta)
        kinetic = 0.5 * np.einsum("i...,ij...,j...->...", theta_dot,
                                  self._mass_matrix(config), theta_dot)
        potential = self.gravity * np.sum(
            self._column(self.gravity_moment, theta) * config.sin, axis=0)
        return kinetic + potential

    # -------------------------------------------------------------------- helpers
    def _mass_matrix(self, config: _Configuration) -> np.ndarray:
        # Absolute angles: M_jk = P_jk cos(alpha_j - alpha_k); joint space S^T M S.
        return self._to_joint_space(self._matrix(self.coupling, config.cos) * config.cos_diff)

    def _absolute_force(self, config: _Configuration, theta_dot: np.ndarray,
                        theta_ddot: np.ndarray | None) -> np.ndarray:
        """Generalized force in absolute angles E(alpha, alpha', alpha'')."""
        coupling = self._matrix(self.coupling, config.cos)
        return (np.sum(coupling * _force_terms(config, theta_dot, theta_ddot), axis=1)
                + self.gravity * self._column(self.gravity_moment, config.cos) * config.cos)

    def _friction(self, like: np.ndarray) -> np.ndarray:
        return self._column(np.asarray(self.viscous_friction), like)

    @staticmethod
    def _to_joint_space(matrix: np.ndarray) -> np.ndarray:
        """S^T X S for a matrix X in absolute angles."""
        return reverse_cumsum(reverse_cumsum(matrix, axis=0), axis=1)

    @staticmethod
    def _column(values: np.ndarray, like: np.ndarray) -> np.ndarray:
        return values.reshape((-1,) + (1,) * (like.ndim - 1))

    @staticmethod
    def _matrix(values: np.ndarray, like: np.ndarray) -> np.ndarray:
        return values.reshape((3, 3) + (1,) * (like.ndim - 1))


class _Configuration:
    """Trigonometry of the absolute link angles, computed once per configuration."""

    def __init__(self, theta: np.ndarray) -> None:
        alpha = cumulative(theta)
        self.cos, self.sin = np.cos(alpha), np.sin(alpha)
        c, s = self.cos, self.sin
        self.cos_diff = c[:, None] * c[None] + s[:, None] * s[None]  # cos(a_j - a_k)
        self.sin_diff = s[:, None] * c[None] - c[:, None] * s[None]  # sin(a_j - a_k)


def _force_terms(config: _Configuration, theta_dot: np.ndarray,
                 theta_ddot: np.ndarray | None) -> np.ndarray:
    """T (3, 3, *batch) with E_j = sum_k P_jk T_jk + g w_j cos(alpha_j):
    T_jk = sin(a_j - a_k) a'_k^2 + cos(a_j - a_k) a''_k (without a'' if None)."""
    terms = config.sin_diff * cumulative(theta_dot)[None] ** 2
    if theta_ddot is not None:
        terms = terms + config.cos_diff * cumulative(theta_ddot)[None]
    return terms


def _tip_position(lengths: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    """x_e = sum_j l_j (cos alpha_j, sin alpha_j) (eq. 34)."""
    return np.stack([np.sum(lengths * cos, 0), np.sum(lengths * sin, 0)])


def _tip_jacobian(lengths: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
    d_alpha = np.stack([-lengths * sin, lengths * cos])
    return reverse_cumsum(d_alpha, axis=1)  # d/dtheta = d/dalpha @ S


def _tip_velocity_jacobian(lengths: np.ndarray, cos: np.ndarray, sin: np.ndarray,
                           alpha_dot: np.ndarray) -> np.ndarray:
    d_alpha = np.stack([-lengths * cos * alpha_dot, -lengths * sin * alpha_dot])
    return reverse_cumsum(d_alpha, axis=1)


def _diag(vector: np.ndarray) -> np.ndarray:
    """(3, *batch) -> diagonal matrices (3, 3, *batch)."""
    return np.eye(3).reshape((3, 3) + (1,) * (vector.ndim - 1)) * vector[:, None]
