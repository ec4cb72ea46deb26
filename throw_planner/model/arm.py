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

from dataclasses import dataclass, field, replace

import numpy as np

from throw_planner.model.servo import JointServo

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


def effective_inertias(mass: np.ndarray) -> np.ndarray:
    """1 / (M^-1)_jj (3, *batch) of batched symmetric (3, 3, *batch) mass matrices: det M
    over the cofactor of the diagonal element."""
    (a, b, c), (_, e, f), (_, _, i) = mass
    cofactors = np.array([e * i - f * f, a * i - c * c, a * e - b * b])
    return (a * cofactors[0] - b * (b * i - f * c) + c * (b * f - e * c)) / cofactors


def matmul3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched product of (3, 3, *batch) with (3, 3, *batch) or (3, *batch)."""
    if b.ndim == a.ndim - 1:
        return np.einsum("ij...,j...->i...", a, b)
    return np.einsum("ij...,jk...->ik...", a, b)


def link_distribution(link_lengths, mass_model: str) -> tuple[np.ndarray, np.ndarray]:
    """Each link's centre of mass (3, 2: along and across its joint-to-joint line) and
    squared radius of gyration about its joint axis (3,) for the paper's mass models."""
    lengths = np.asarray(link_lengths, dtype=float)
    if mass_model == "uniform_rod":
        along, gyration = 0.5 * lengths, lengths**2 / 3.0  # I = m l^2/12 + m (l/2)^2
    else:
        along, gyration = lengths.copy(), lengths**2
    return np.stack([along, np.zeros(JOINT_COUNT)], axis=1), gyration


def dynamic_parameters(link_lengths, link_masses, payload_mass: float, mass_model: str,
                       link_com=None, link_gyration=None) -> tuple[np.ndarray, ...]:
    """The couplings P, Q (3, 3) and gravity moments w, u (3,) that the dynamics depend on
    (eq. 17 in absolute angles a_j of the links' joint-to-joint lines):
    M_jk = P_jk cos(a_j - a_k) + Q_jk sin(a_j - a_k), potential g sum_j (w_j sin a_j +
    u_j cos a_j). With h_k the first moment about joint k of link k and all beyond it
    (payload included), in link k's frame: w + i u = h, P_jk + i Q_jk = l_j h_k for j < k
    (P symmetric, Q antisymmetric), P_jj = I_j + l_j^2 (mass beyond link j). The paper's
    straight links have u = Q = 0. Linear in the masses."""
    lengths = np.asarray(link_lengths, dtype=float)
    masses = np.asarray(link_masses, dtype=float)
    com, gyration = link_distribution(lengths, mass_model)
    if link_com is not None:
        com = np.asarray(link_com, dtype=float).reshape(JOINT_COUNT, 2)
    if link_gyration is not None:
        gyration = np.asarray(link_gyration, dtype=float)
    beyond = np.cumsum(masses[::-1])[::-1] - masses + payload_mass  # mass past link j
    moment = masses[:, None] * com
    moment[:, 0] += beyond * lengths  # h_j, (3, 2)
    upper = np.triu(np.ones((JOINT_COUNT, JOINT_COUNT)), 1)
    coupling = upper * np.outer(lengths, moment[:, 0])
    coupling_sine = upper * np.outer(lengths, moment[:, 1])
    coupling = coupling + coupling.T + np.diag(masses * gyration + beyond * lengths**2)
    return coupling, coupling_sine - coupling_sine.T, moment[:, 0].copy(), moment[:, 1].copy()


UNLIMITED = (float("-inf"), float("inf"))


@dataclass(frozen=True)
class ArmModel:
    """Physical parameters of the arm (paper Table I, or a robot description reduced to
    its three planar joints) and the model choices.

    The planner works in planar joint angles theta: link j's joint-to-joint line (the
    last link's: joint 3 to the tool point) is at the absolute angle
    a_j = theta_1 + ... + theta_j from the horizontal throwing direction, in the vertical
    plane whose origin is the description's root frame. A robot's own joint values are
    q = joint_signs * (theta - joint_offsets) (`joint_positions`); the paper's arm has
    q = theta.
    """

    link_lengths: tuple[float, float, float] = (1.0, 1.0, 0.2)
    link_masses: tuple[float, float, float] = (0.5, 0.5, 0.4)
    viscous_friction: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gravity: float = 9.81
    mass_model: str = "uniform_rod"
    elbow_up: bool = True  # elbow branch theta2 > 0
    joint_names: tuple[str, str, str] = ("joint1", "joint2", "joint3")
    payload_mass: float = 0.0  # point mass at the end-effector during the throw [kg]
    # A described link's centre of mass along and across its joint-to-joint line [m] and
    # its squared radius of gyration about its joint axis (inertia / mass) [m^2]; None:
    # from mass_model.
    link_com: tuple | None = None
    link_gyration: tuple | None = None
    base_position: tuple[float, float] = (0.0, 0.0)  # joint 1's axis in the plane [m]
    joint_signs: tuple[float, float, float] = (1.0, 1.0, 1.0)
    joint_offsets: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_limits: tuple = (UNLIMITED,) * 3  # [lower, upper] of q per joint [rad]
    velocity_limits: tuple[float, float, float] = (float("inf"),) * 3  # |q_dot| [rad/s]
    link_names: tuple[str, str, str] = ("link1", "link2", "link3")
    # The actuators and joint friction as known (identified): a commanded torque tau
    # moves the joint by (1 + k) tau + o - mu sign(theta_dot) (eq. 50 per joint); plans
    # command what makes that the inverse dynamics' torque. Zeros: the paper's ideal arm.
    torque_gain: tuple[float, float, float] = (0.0, 0.0, 0.0)  # k [-]
    torque_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # o [Nm]
    coulomb_friction: tuple[float, float, float] = (0.0, 0.0, 0.0)  # mu [Nm]
    # The joint servo around the plan (controller.*); its default is the paper's open loop.
    servo: JointServo = field(default_factory=JointServo)
    lengths: np.ndarray = field(init=False, repr=False, compare=False)
    geometry: np.ndarray = field(init=False, repr=False, compare=False)  # l1..l3, base x, y
    coupling: np.ndarray = field(init=False, repr=False, compare=False)
    coupling_sine: np.ndarray = field(init=False, repr=False, compare=False)
    gravity_moment: np.ndarray = field(init=False, repr=False, compare=False)
    gravity_moment_sine: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("link_lengths", "link_masses", "viscous_friction", "joint_names",
                     "joint_signs", "joint_offsets", "velocity_limits", "link_names",
                     "torque_gain", "torque_offset", "coulomb_friction"):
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
        if any(not np.isfinite(v) or v <= -1 for v in self.torque_gain):
            raise ValueError(f"arm.torque_gain must be finite and above -1, got "
                             f"{list(self.torque_gain)}")
        if not all(np.isfinite(v) for v in self.torque_offset):
            raise ValueError(f"arm.torque_offset must be finite, got {list(self.torque_offset)}")
        if any(not np.isfinite(v) or v < 0 for v in self.coulomb_friction):
            raise ValueError(f"arm.coulomb_friction must be non-negative, got "
                             f"{list(self.coulomb_friction)}")
        if not isinstance(self.servo, JointServo):
            raise ValueError(f"arm.servo must be a JointServo, got {self.servo!r}")
        if not np.isfinite(self.gravity) or self.gravity <= 0:
            raise ValueError(f"arm.gravity must be positive, got {self.gravity}")
        if not np.isfinite(self.payload_mass) or self.payload_mass < 0:
            raise ValueError(f"arm.payload_mass must be non-negative, got {self.payload_mass}")
        if self.mass_model not in MASS_MODELS:
            raise ValueError(f"arm.mass_model must be one of {', '.join(MASS_MODELS)}, "
                             f"got {self.mass_model!r}")
        for name, size in (("link_com", 2 * JOINT_COUNT), ("link_gyration", JOINT_COUNT)):
            value = getattr(self, name)
            if value is not None:
                flat = tuple(float(v) for v in np.ravel(value))
                if len(flat) != size or not np.all(np.isfinite(flat)):
                    raise ValueError(f"arm.{name} must have {size} finite values")
                object.__setattr__(self, name, flat)
        if self.link_gyration is not None and min(self.link_gyration) <= 0:
            raise ValueError(f"arm.link_gyration must be positive, got {self.link_gyration}")
        if any(abs(s) != 1.0 for s in self.joint_signs):
            raise ValueError(f"arm.joint_signs must be +1 or -1, got {self.joint_signs}")
        limits = tuple(tuple(float(v) for v in pair) for pair in self.position_limits)
        if len(limits) != JOINT_COUNT or any(len(p) != 2 or not p[0] < p[1] for p in limits):
            raise ValueError(f"arm.position_limits must be {JOINT_COUNT} [lower, upper] pairs "
                             f"with lower < upper, got {self.position_limits}")
        object.__setattr__(self, "position_limits", limits)
        if any(not v > 0 for v in self.velocity_limits):
            raise ValueError(f"arm.velocity_limits must be positive, got {self.velocity_limits}")
        object.__setattr__(self, "base_position", tuple(float(v) for v in self.base_position))
        parameters = dynamic_parameters(self.link_lengths, self.link_masses, self.payload_mass,
                                        self.mass_model, self.link_com, self.link_gyration)
        object.__setattr__(self, "lengths", np.asarray(self.link_lengths, dtype=float))
        object.__setattr__(self, "geometry", np.array([*self.link_lengths, *self.base_position]))
        for name, value in zip(("coupling", "coupling_sine", "gravity_moment",
                                "gravity_moment_sine"), parameters, strict=True):
            object.__setattr__(self, name, value)

    # ------------------------------------------------------------ joint values
    @property
    def released(self) -> ArmModel:
        """The arm after the release: the payload leaves with the ball (itself if none)."""
        return replace(self, payload_mass=0.0) if self.payload_mass else self

    def joint_positions(self, theta: np.ndarray) -> np.ndarray:
        """The robot's joint values q of planar angles theta (3, *batch)."""
        return self._column(np.asarray(self.joint_signs), theta) * (
            theta - self._column(np.asarray(self.joint_offsets), theta))

    def planar_angles(self, positions: np.ndarray) -> np.ndarray:
        """Planar angles theta of the robot's joint values q (3, *batch)."""
        positions = np.asarray(positions, dtype=float)
        return (self._column(np.asarray(self.joint_signs), positions) * positions
                + self._column(np.asarray(self.joint_offsets), positions))

    def joint_rates(self, rates: np.ndarray) -> np.ndarray:
        """Joint velocities, accelerations or torques between planar and robot values (the
        map is its own inverse)."""
        rates = np.asarray(rates, dtype=float)
        return self._column(np.asarray(self.joint_signs), rates) * rates

    @property
    def planar_position_limits(self) -> np.ndarray:
        """The position limits as planar angles, (3, 2) [lower, upper]."""
        lower, upper = np.array(self.position_limits).T
        return np.sort(np.stack([self.planar_angles(lower), self.planar_angles(upper)]),
                       axis=0).T

    # ----------------------------------------------------------------- kinematics
    def tip_position(self, theta: np.ndarray) -> np.ndarray:
        """End-effector (ball) position x_e = F(theta) (eq. 34), shape (2, *batch)."""
        alpha = cumulative(theta)
        return _tip_position(self._column(self.lengths, theta), np.cos(alpha),
                             np.sin(alpha)) + self._column(np.asarray(self.base_position), theta)

    def joint_points(self, theta: np.ndarray) -> np.ndarray:
        """Joint 1's, 2's and 3's axes and the tool point in the plane, (2, 4, *batch)."""
        alpha = cumulative(theta)
        lengths = self._column(self.lengths, theta)
        steps = np.stack([lengths * np.cos(alpha), lengths * np.sin(alpha)])  # (2, 3, ...)
        base = np.asarray(self.base_position).reshape((2, 1) + (1,) * (theta.ndim - 1))
        return base + np.concatenate([np.zeros_like(steps[:, :1]),
                                      np.cumsum(steps, axis=1)], axis=1)

    def joint_heights(self, theta: np.ndarray) -> np.ndarray:
        """Joint 2's and 3's axes' and the tool point's heights, (3, *batch): joint_points'
        y without its x, as the floor checks take them on every sample."""
        heights = cumulative(theta)
        np.sin(heights, out=heights)
        heights *= self._column(self.lengths, theta)
        return cumulative(heights) + self.base_position[1]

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
        base = self._column(np.asarray(self.base_position), theta)
        return (_tip_position(lengths, cos, sin) + base, _tip_jacobian(lengths, cos, sin),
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
        wrist_x = pose[0] - self.base_position[0] - l3 * np.cos(alpha3)
        wrist_y = pose[1] - self.base_position[1] - l3 * np.sin(alpha3)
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

    # ------------------------------------------------------------------ actuators
    @property
    def actuated(self) -> bool:
        """True if the actuators or the joint friction differ from the ideal arm's."""
        return any(self.torque_gain) or any(self.torque_offset) or any(self.coulomb_friction)

    def commanded_torque(self, torque: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """The command (3, *batch) that moves the joints by `torque` (the inverse
        dynamics'): (tau + mu sign(theta_dot) - o) / (1 + k)."""
        return (torque + self._column(np.asarray(self.coulomb_friction), torque)
                * np.sign(theta_dot) - self._column(np.asarray(self.torque_offset), torque)
                ) / (1.0 + self._column(np.asarray(self.torque_gain), torque))

    def applied_torque(self, command: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """The torque (3, *batch) a command moves the joints by: (1 + k) tau + o -
        mu sign(theta_dot), the inverse of `commanded_torque`."""
        return ((1.0 + self._column(np.asarray(self.torque_gain), command)) * command
                + self._column(np.asarray(self.torque_offset), command)
                - self._column(np.asarray(self.coulomb_friction), command) * np.sign(theta_dot))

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
        inertia, coriolis = self._rotated_couplings(config)
        # E_j = sum_k [A_jk a''_k + B_jk a'_k^2] + g (w_j cos a_j - u_j sin a_j), with
        # dA_jk/da_k = B_jk and dB_jk/da_k = -A_jk; on the diagonal minus the row's others.
        cross = coriolis * alpha_ddot[None] - inertia * alpha_dot[None] ** 2
        diagonal = -np.sum(cross, axis=1) - self.gravity * (
            self._column(self.gravity_moment, theta) * config.sin
            + self._column(self.gravity_moment_sine, theta) * config.cos)
        d_alpha = cross + _diag(diagonal)
        d_alpha_dot = 2.0 * coriolis * alpha_dot[None]
        friction = _diag(self._friction(theta) * np.ones_like(theta))
        return self._to_joint_space(d_alpha), self._to_joint_space(d_alpha_dot) + friction

    def inverse_dynamics_parameter_derivatives(
            self, theta: np.ndarray, theta_dot: np.ndarray, theta_ddot: np.ndarray,
            derivatives: tuple) -> np.ndarray:
        """d tau / dp of inverse_dynamics for parameters p that move P, Q, w and u by
        derivatives = (dP (S, 3, 3), dQ (S, 3, 3), dw (S, 3), du (S, 3)), (S, 3, *batch):
        tau is linear in them, and its viscous term depends on none."""
        config = _Configuration(theta)
        d_coupling, d_coupling_sine, d_moment, d_moment_sine = (np.asarray(d)
                                                                 for d in derivatives)
        terms, sine_terms = _force_terms(config, theta_dot, theta_ddot)
        force = (np.einsum("pjk,jk...->pj...", d_coupling, terms)
                 + np.einsum("pjk,jk...->pj...", d_coupling_sine, sine_terms)
                 + self.gravity * (np.einsum("pj,j...->pj...", d_moment, config.cos)
                                   - np.einsum("pj,j...->pj...", d_moment_sine, config.sin)))
        return reverse_cumsum(force, axis=1)

    def energy(self, theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
        """Kinetic plus potential energy of the arm."""
        config = _Configuration(theta)
        kinetic = 0.5 * np.einsum("i...,ij...,j...->...", theta_dot,
                                  self._mass_matrix(config), theta_dot)
        potential = self.gravity * np.sum(
            self._column(self.gravity_moment, theta) * config.sin
            + self._column(self.gravity_moment_sine, theta) * config.cos, axis=0)
        return kinetic + potential

    # -------------------------------------------------------------------- helpers
    def _rotated_couplings(self, config: _Configuration) -> tuple[np.ndarray, np.ndarray]:
        """A = P cos(a_j - a_k) + Q sin(a_j - a_k), the inertia in absolute angles, and
        B = P sin(a_j - a_k) - Q cos(a_j - a_k), its Coriolis factor, (3, 3, *batch)."""
        coupling = self._matrix(self.coupling, config.cos)
        coupling_sine = self._matrix(self.coupling_sine, config.cos)
        return (coupling * config.cos_diff + coupling_sine * config.sin_diff,
                coupling * config.sin_diff - coupling_sine * config.cos_diff)

    def _mass_matrix(self, config: _Configuration) -> np.ndarray:
        # Absolute angles: M_jk = A_jk; joint space S^T M S.
        return self._to_joint_space(self._rotated_couplings(config)[0])

    def _absolute_force(self, config: _Configuration, theta_dot: np.ndarray,
                        theta_ddot: np.ndarray | None) -> np.ndarray:
        """Generalized force in absolute angles E(alpha, alpha', alpha'')."""
        inertia, coriolis = self._rotated_couplings(config)
        force = np.sum(coriolis * cumulative(theta_dot)[None] ** 2, axis=1)
        if theta_ddot is not None:
            force = force + np.sum(inertia * cumulative(theta_ddot)[None], axis=1)
        return force + self.gravity * (
            self._column(self.gravity_moment, config.cos) * config.cos
            - self._column(self.gravity_moment_sine, config.cos) * config.sin)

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
                 theta_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T, T' (3, 3, *batch) with E_j = sum_k (P_jk T_jk + Q_jk T'_jk) + g (w_j cos a_j -
    u_j sin a_j): T_jk = sin(a_j - a_k) a'_k^2 + cos(a_j - a_k) a''_k and
    T'_jk = sin(a_j - a_k) a''_k - cos(a_j - a_k) a'_k^2."""
    rate_squared, acceleration = cumulative(theta_dot)[None] ** 2, cumulative(theta_ddot)[None]
    return (config.sin_diff * rate_squared + config.cos_diff * acceleration,
            config.sin_diff * acceleration - config.cos_diff * rate_squared)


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
