"""Four-mecanum-wheel robot (FMWR): kinematics, dynamics, integration and torque update.

Pure functions of numpy float64 arrays and a frozen :class:`FMWRParams` (MODEL.md §1-4, §7.5). Every
function is batched over any leading axes ``...``; nothing here holds state, reads a config or draws
random numbers.

Conventions (MODEL.md §1):

* generalised coordinates ``q = (x, y, phi)`` in the inertial frame [m, m, rad], velocities
  ``qdot = (xdot, ydot, phidot)`` [m/s, m/s, rad/s]; ``phi`` is never wrapped;
* body twist ``nu = (v_x, v_y, omega)`` [m/s, m/s, rad/s], X_r forward, Y_r to the left;
* wheels in the order FL, FR, RL, RR; positive wheel speed [rad/s] and positive torque [N·m] push the
  robot towards +X_r; X-configuration rollers.

The dynamics are written once, in :func:`_zdot`: Eqs. (4)-(9) rotated into body coordinates, where the
mass matrix is constant and no trigonometry is needed. :func:`accelerations` (the boxed inertial form of
§3.5) rotates its result back; :func:`step` integrates it with RK4. The explicit matrices of Eqs. (5)-(7)
(:func:`mass_matrix`, :func:`coriolis_matrix`, :func:`input_matrix`) are there for users and tests, which
check the two forms against each other. Internally the hot path works on component-first ``(k, N)``
arrays with the constant matrices built once per parameter set, because at B = 32-64 robots numpy's
per-call overhead, not arithmetic, is the cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numba import njit

from idc.errors import require

__all__ = [
    "YAW_MODES",
    "FMWRParams",
    "accelerations",
    "body_to_world",
    "body_wrench",
    "coriolis_matrix",
    "disturbance",
    "forward_kinematics",
    "input_matrix",
    "inverse_kinematics",
    "kinetic_energy",
    "mass_matrix",
    "motor_torque",
    "step",
    "update_torque",
    "wheel_friction",
    "wheel_speeds",
    "world_force",
    "world_to_body",
    "yaw_free_projection",
]

YAW_MODES = ("project", "penalty", "observe", "none")
#: Yaw pattern y: M_z = (L/r) y·tau (MODEL.md §3.7, §7.5).
_YAW = np.array([-1.0, 1.0, -1.0, 1.0])
_YAW.flags.writeable = False


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.flags.writeable = False
    return a


class _RHS(NamedTuple):
    G: np.ndarray  # (12, 4): z -> [wheel speeds / eps (4); viscous + phi_dot (4); gyroscopic (4)]
    drive: np.ndarray  # (4, 4): tau -> M_b^-1 J_bᵀ tau (padded)
    coulomb: np.ndarray  # (4, 4): tanh(.) -> tau_c M_b^-1 J_bᵀ tanh(.)
    centrifugal: np.ndarray  # (4, 1): times omega², eccentric centroid
    external: np.ndarray  # (4, 3): body-frame external force -> -M_b^-1 (.)


@dataclass(frozen=True)
class FMWRParams:
    """Physical constants of the FMWR (MODEL.md §3.7 defaults). SI units throughout.

    ``delta_m_b``, ``delta_I_b`` and ``eccentricity`` are the Eq. (9) disturbance parameters (load change
    and platform-centroid offset ``d = (d_x, d_y)`` in the body frame); all zero by default (§3.4, A5).
    ``omega_nl`` switches on the optional linear motor derate of §3.7 (None = off, the paper's model).
    """

    m_b: float = 30.0  # kg, platform (nominal m_b0)
    m_w: float = 1.0  # kg, each wheel
    r: float = 0.075  # m, wheel radius
    a: float = 0.20  # m, half wheelbase (along X_r)
    b: float = 0.20  # m, half track (along Y_r)
    I_w: float = 4.0e-3  # kg·m², wheel spin inertia incl. reflected rotor
    I_b: float = 1.3  # kg·m², platform yaw inertia about G (wheel yaw inertia lumped in)
    I_wz: float = 0.0  # kg·m², wheel yaw inertia about its own centre (lumped into I_b by default)
    b_v: float = 0.01  # N·m·s/rad, wheel viscous friction
    tau_c: float = 0.20  # N·m, wheel Coulomb friction
    eps: float = 0.1  # rad/s, tanh smoothing of sgn
    dtau_max: float = 1.0  # N·m per control step (torque rate 50 N·m/s at 0.02 s) [Q]
    tau_max: float = 2.0  # N·m, absolute per-wheel torque limit
    dt_control: float = 0.02  # s, control step the rate limit dtau_max refers to [Q]
    radius: float = 0.36  # m, collision disc r_R
    delta_m_b: float = 0.0  # kg, unknown load (Eq. 9)
    delta_I_b: float = 0.0  # kg·m², unknown yaw inertia (Eq. 9)
    eccentricity: tuple[float, float] = (0.0, 0.0)  # m, platform centroid offset d in the body frame
    omega_nl: float | None = None  # rad/s, motor no-load speed of the optional derate (35 in §3.7)

    def __post_init__(self) -> None:
        object.__setattr__(self, "eccentricity", tuple(float(v) for v in self.eccentricity))
        require(len(self.eccentricity) == 2, f"FMWRParams.eccentricity must be (d_x, d_y), got {self.eccentricity}")
        for name in ("m_b", "r", "a", "b", "I_w", "I_b", "eps", "dtau_max", "tau_max", "dt_control"):
            require(getattr(self, name) > 0, f"FMWRParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("m_w", "I_wz", "b_v", "tau_c", "radius"):  # radius 0: a point learner (GOED replay)
            require(getattr(self, name) >= 0, f"FMWRParams.{name} must be >= 0, got {getattr(self, name)}")
        require(self.omega_nl is None or self.omega_nl > 0,
                f"FMWRParams.omega_nl must be None or > 0, got {self.omega_nl}")
        require(self.m_b + self.delta_m_b > 0 and self.I_b + self.delta_I_b > 0,
                f"FMWRParams: the disturbed platform mass m_b + delta_m_b = {self.m_b + self.delta_m_b} and "
                f"inertia I_b + delta_I_b = {self.I_b + self.delta_I_b} must be > 0")

    # ---- derived scalars (MODEL.md §1, §3.1, §3.7 derived table) ----
    @cached_property
    def L(self) -> float:
        """Kinematic lever arm a + b [m]."""
        return self.a + self.b

    @cached_property
    def l(self) -> float:
        """Distance wheel centre to G, sqrt(a² + b²) [m]."""
        return math.hypot(self.a, self.b)

    @cached_property
    def alpha(self) -> float:
        """Installation angle atan2(b, a) [rad]."""
        return math.atan2(self.b, self.a)

    @cached_property
    def m_p(self) -> float:
        """Platform plus wheel mass m_b + 4 m_w [kg]."""
        return self.m_b + 4.0 * self.m_w

    @cached_property
    def I_p(self) -> float:
        """Yaw inertia I_b + 4 I_wz + 4 m_w (a² + b²) [kg·m²]."""
        return self.I_b + 4.0 * self.I_wz + 4.0 * self.m_w * (self.a**2 + self.b**2)

    @cached_property
    def k_w(self) -> float:
        """Reflected wheel-spin mass 4 I_w / r² [kg]."""
        return 4.0 * self.I_w / self.r**2

    @cached_property
    def m_bar(self) -> float:
        """Effective translational mass m_p + k_w [kg] (Eq. 5)."""
        return self.m_p + self.k_w

    @cached_property
    def I_bar(self) -> float:
        """Effective yaw inertia I_p + k_w L² [kg·m²] (Eq. 5)."""
        return self.I_p + self.k_w * self.L**2

    @cached_property
    def torque_rate_max(self) -> float:
        """Torque rate limit dtau_max / dt_control [N·m/s] (50 by default) [Q]."""
        return self.dtau_max / self.dt_control

    @cached_property
    def is_nominal(self) -> bool:
        """True when the Eq. (9) model terms are off (Δm_b = ΔI_b = 0, d = 0): M is constant diagonal."""
        return self.delta_m_b == 0 and self.delta_I_b == 0 and self.eccentricity == (0.0, 0.0)

    # ---- constant matrices, built once per params ----
    @cached_property
    def J_b(self) -> np.ndarray:
        """Body-frame inverse kinematics (4, 3): wheel speeds = J_b @ nu (MODEL.md §2.2)."""
        L = self.L
        return _frozen(np.array([[1, -1, -L], [1, 1, L], [1, 1, -L], [1, -1, L]]) / self.r)

    @cached_property
    def J_b_pinv(self) -> np.ndarray:
        """Forward kinematics J_b^+ = (J_bᵀJ_b)^-1 J_bᵀ (3, 4) (MODEL.md §2.4)."""
        L = self.L
        return _frozen(self.r / 4 * np.array([[1, 1, 1, 1], [-1, 1, 1, -1], [-1 / L, 1 / L, -1 / L, 1 / L]]))

    @cached_property
    def _J_bT(self) -> np.ndarray:
        return _frozen(self.J_b.T)

    @cached_property
    def _J_b_pinvT(self) -> np.ndarray:
        return _frozen(self.J_b_pinv.T)

    @cached_property
    def _m_ecc(self) -> float:
        """Mass carried at the centroid offset: the whole platform m_b + Δm_b (§3.4)."""
        return self.m_b + self.delta_m_b

    @cached_property
    def M_body(self) -> np.ndarray:
        """Mass matrix in body coordinates (3, 3), R(phi)ᵀ M(phi) R(phi): constant even when eccentric."""
        dx, dy = self.eccentricity
        m, dm = self._m_ecc, self.delta_m_b
        M = np.diag([self.m_bar + dm, self.m_bar + dm, self.I_bar + self.delta_I_b + m * (dx * dx + dy * dy)])
        M[0, 2] = M[2, 0] = -m * dy
        M[1, 2] = M[2, 1] = m * dx
        return _frozen(M)

    @cached_property
    def _rhs(self) -> _RHS:
        """Constant matrices of the extended body-frame state equation (see :func:`_zdot`), built once."""
        Mi = np.linalg.inv(self.M_body)
        S = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # S nu = (-v_y, v_x, 0)
        F = self.b_v * self.J_b.T @ self.J_b  # viscous friction matrix of §3.3, (4 b_v / r²) diag(1, 1, L²)
        A = Mi @ self.J_b.T
        G = np.zeros((12, 4))
        G[0:4, 0:3] = self.J_b / self.eps  # wheel speeds / eps
        G[4:7, 0:3] = -Mi @ F  # viscous part, linear in nu
        G[7, 2] = 1.0  # phi_dot = omega
        G[8:11, 0:3] = -Mi @ (self.M_body - self.k_w * np.eye(3)) @ S  # gyroscopic/centripetal, times omega
        dx, dy = self.eccentricity
        pad = np.zeros((1, 4))
        return _RHS(
            G=_frozen(G),
            drive=_frozen(np.vstack([A, pad])),
            coulomb=_frozen(np.vstack([self.tau_c * A, pad])),
            centrifugal=_frozen(np.append(Mi @ (self._m_ecc * np.array([dx, dy, 0.0])), 0.0)[:, None]),
            external=_frozen(np.vstack([-Mi, pad[:, :3]])),
        )

    @cached_property
    def _kernel_args(self) -> tuple:
        """(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, eccentric) for the compiled kernels (:func:`_zdot1`)."""
        rhs = self._rhs
        return (rhs.G, rhs.drive, rhs.coulomb, np.ascontiguousarray(rhs.centrifugal[:, 0]), rhs.external,
                float(self.omega_nl or 0.0), float(self.tau_max), float(self.eps),
                self.eccentricity != (0.0, 0.0))


# --------------------------------------------------------------------------- kinematics (§2)


def _rotation(phi):
    """R(phi) of §1, shape (..., 3, 3)."""
    phi = np.asarray(phi, dtype=np.float64)
    c, s = np.cos(phi), np.sin(phi)
    R = np.zeros(phi.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def world_to_body(phi, vec):
    """Rotate (..., 3) world-frame vectors (X, Y, yaw) into the body frame: R(phi)ᵀ vec (§1)."""
    vec = np.asarray(vec, dtype=np.float64)
    c, s = np.cos(phi), np.sin(phi)
    x, y = vec[..., 0], vec[..., 1]
    return np.stack(np.broadcast_arrays(c * x + s * y, c * y - s * x, vec[..., 2]), axis=-1)


def body_to_world(phi, vec):
    """Rotate (..., 3) body-frame vectors into the world frame: R(phi) vec (§1)."""
    vec = np.asarray(vec, dtype=np.float64)
    c, s = np.cos(phi), np.sin(phi)
    x, y = vec[..., 0], vec[..., 1]
    return np.stack(np.broadcast_arrays(c * x - s * y, s * x + c * y, vec[..., 2]), axis=-1)


def inverse_kinematics(params: FMWRParams, twist_body):
    """Body twist (..., 3) = (v_x, v_y, omega) -> wheel speeds (..., 4) [rad/s]: J_b nu (§2.2)."""
    return np.asarray(twist_body, dtype=np.float64) @ params._J_bT


def forward_kinematics(params: FMWRParams, wheel_speeds_):
    """Wheel speeds (..., 4) [rad/s] -> body twist (..., 3): J_b^+ theta_dot (§2.4).

    Least squares when the speeds violate the compatibility condition
    theta_FL + theta_FR - theta_RL - theta_RR = 0: the squeeze component (1, 1, -1, -1) is discarded.
    """
    return np.asarray(wheel_speeds_, dtype=np.float64) @ params._J_b_pinvT


def wheel_speeds(params: FMWRParams, phi, qdot):
    """Wheel speeds (..., 4) from inertial velocities (..., 3) at heading phi (...): Eq. (1), = Bᵀ(phi) qdot."""
    return inverse_kinematics(params, world_to_body(phi, qdot))


# --------------------------------------------------------------------------- forces (§3.3, §6)


def body_wrench(params: FMWRParams, torques):
    """Wheel torques (..., 4) [N·m] -> body wrench (F_x, F_y, M_z) (..., 3) [N, N, N·m] = J_bᵀ tau.

    F_x = (tau1+tau2+tau3+tau4)/r (Eq. 14), F_y = (-tau1+tau2+tau3-tau4)/r (Eq. 15),
    M_z = L/r (-tau1+tau2-tau3+tau4) (§6). Virtual work: tau · theta_dot = wrench · nu.
    """
    return np.asarray(torques, dtype=np.float64) @ params.J_b


def input_matrix(params: FMWRParams, phi):
    """B(phi) = R(phi) J_bᵀ, shape (..., 3, 4) (Eq. 7). Bᵀ(phi) qdot is the wheel-speed vector."""
    return _rotation(phi) @ params._J_bT


def world_force(params: FMWRParams, phi, torques):
    """Tractive generalised force F_d = B(phi) tau = (F_X, F_Y, M_z) (..., 3) in the world frame (Eq. 12)."""
    return body_to_world(phi, body_wrench(params, torques))


def wheel_friction(params: FMWRParams, wheel_speeds_):
    """Per-wheel friction torque (..., 4) [N·m]: b_v theta_dot + tau_c tanh(theta_dot / eps) (§3.3)."""
    w = np.asarray(wheel_speeds_, dtype=np.float64)
    return params.b_v * w + params.tau_c * np.tanh(w * (1.0 / params.eps))


def motor_torque(params: FMWRParams, tau, wheel_speeds_):
    """Torque the motors deliver (..., 4) [N·m] for commanded tau at the given wheel speeds (§3.7).

    Identity when ``params.omega_nl`` is None (default, the paper's model). Otherwise the optional linear
    derate: while motoring (tau_i theta_dot_i > 0) |tau_i| <= tau_max (1 - |theta_dot_i| / omega_nl)^+;
    braking torque keeps the full tau_max (MODEL.md states the derate without the quadrant; a DC motor
    brakes with full torque, so we derate the motoring quadrant only).
    """
    tau = np.asarray(tau, dtype=np.float64)
    if params.omega_nl is None:
        return tau
    w = np.asarray(wheel_speeds_, dtype=np.float64)
    derated = params.tau_max * np.clip(1.0 - np.abs(w) / params.omega_nl, 0.0, 1.0)
    limit = np.where(tau * w > 0, derated, params.tau_max)
    return np.clip(tau, -limit, limit)


# --------------------------------------------------------------------------- dynamics (§3)


def mass_matrix(params: FMWRParams, phi=None, *, nominal: bool = False):
    """Mass matrix M (3, 3), or (..., 3, 3) when it depends on phi (Eq. 5, §3.4).

    Nominal: diag(m_bar, m_bar, I_bar). With the Eq. (9) terms set it adds diag(Δm_b, Δm_b, ΔI_b) and the
    eccentric-centroid terms M13 = -m e_y, M23 = m e_x, M33 += m |d|², e = R(phi) d, m = m_b + Δm_b
    (i.e. R(phi) M_body R(phi)ᵀ); phi is then required. ``nominal=True`` returns M_0 of Eq. (8).
    """
    if nominal or params.is_nominal:
        return np.diag([params.m_bar, params.m_bar, params.I_bar])
    if params.eccentricity == (0.0, 0.0):
        return params.M_body.copy()
    if phi is None:
        raise ValueError("mass_matrix: phi is required when the centroid is eccentric")
    R = _rotation(phi)
    return R @ params.M_body @ np.swapaxes(R, -1, -2)


def coriolis_matrix(params: FMWRParams, qdot):
    """C(qdot) = k_w phidot [[0, 1, 0], [-1, 0, 0], [0, 0, 0]], shape (..., 3, 3) (Eq. 6).

    Skew-symmetric, so it does no work; C qdot = k_w phidot (ydot, -xdot, 0). It is the gyroscopic term of
    the non-holonomic wheel constraint (§3.2): with omega != 0 it turns the world-frame velocity at the
    rate (k_w / m_bar) omega.
    """
    wd = np.asarray(qdot, dtype=np.float64)[..., 2]
    C = np.zeros(wd.shape + (3, 3))
    C[..., 0, 1] = params.k_w * wd
    C[..., 1, 0] = -params.k_w * wd
    return C


def _centrifugal(params: FMWRParams, c, s, wd):
    """Velocity terms h of the eccentric centroid (..., 3): m phidot² (-e_x, -e_y, 0) (§3.4)."""
    dx, dy = params.eccentricity
    k = -params._m_ecc * wd * wd
    return np.stack(np.broadcast_arrays(k * (c * dx - s * dy), k * (s * dx + c * dy), 0.0 * k), axis=-1)


def disturbance(params: FMWRParams, q, qdot, qddot, tau_ext=None):
    """Lumped disturbance tau_d (..., 3) of Eq. (9) relative to the nominal model M_0 of Eq. (8).

    tau_d = (M(phi) - M_0) qddot + h(phi, phidot) + tau_ext, where h holds the eccentric centrifugal terms
    and ``tau_ext`` (..., 3) is any extra external generalised force (slip, pushes) that enters on the
    left-hand side like tau_d. Zero for the default parameters with no ``tau_ext``; then
    M_0 qddot + C qdot + F qdot + f(qdot) + tau_d = B tau holds along :func:`accelerations`.
    """
    q = np.asarray(q, dtype=np.float64)
    qdot = np.asarray(qdot, dtype=np.float64)
    qddot = np.asarray(qddot, dtype=np.float64)
    phi = q[..., 2]
    out = np.zeros(np.broadcast_shapes(phi.shape, qdot.shape[:-1], qddot.shape[:-1]) + (3,))
    if not params.is_nominal:
        dM = mass_matrix(params, phi) - mass_matrix(params, nominal=True)
        out = out + (dM @ qddot[..., None])[..., 0]
        if params.eccentricity != (0.0, 0.0):
            out = out + _centrifugal(params, np.cos(phi), np.sin(phi), qdot[..., 2])
    if tau_ext is not None:
        out = out + tau_ext
    return out


def _consts(params: FMWRParams) -> tuple:
    """The arguments of the compiled kernels that come from ``params`` (built once per parameter set)."""
    return params._kernel_args


@njit(cache=True)
def _zdot1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, z, T, D, has_d, out):
    """The one copy of the dynamics, for one robot: Eqs. (4)-(9) in body coordinates.

    z (4,) is the extended state (v_x, v_y, omega, phi) with nu = (v_x, v_y, omega) = R(phi)ᵀ qdot, T (4,) the
    wheel torques (held over the step), D (3,) the optional external generalised force (world frame, used
    when ``has_d``). Writes z_dot = (nu_dot, omega) into ``out`` from

        M_b nu_dot = J_bᵀ tau - F nu - J_bᵀ tau_c tanh(J_b nu / eps) - omega (M_b - k_w I) S nu
                     + m omega² (d_x, d_y, 0) - R(phi)ᵀ D,

    which is R(phi)ᵀ of the boxed inertial form of §3.5 with qddot = R (nu_dot + omega S nu):
    M_b = Rᵀ M(phi) R is constant (§3.4), Rᵀ C R = C = -k_w omega S (Eq. 6), F = b_v J_bᵀ J_b and the
    Coulomb term are the wheel friction of §3.3, Rᵀ h = -m omega² (d_x, d_y, 0) the eccentric centrifugal
    term of Eq. (9). Nominally: m_bar v̇_x = F_x - ... + m_p omega v_y, m_bar v̇_y = F_y - ... - m_p omega v_x,
    I_bar omegȧ = M_z - ... (the body form of §3.5). G (12, 4) maps z to [wheel speeds / eps; viscous terms
    and phi_dot (row 7); gyroscopic terms / omega]; DR, CO (4, 4) map torques and tanh(.) through M_b^-1 J_bᵀ.
    """
    g0 = G[0, 0] * z[0] + G[0, 1] * z[1] + G[0, 2] * z[2]
    g1 = G[1, 0] * z[0] + G[1, 1] * z[1] + G[1, 2] * z[2]
    g2 = G[2, 0] * z[0] + G[2, 1] * z[1] + G[2, 2] * z[2]
    g3 = G[3, 0] * z[0] + G[3, 1] * z[1] + G[3, 2] * z[2]
    t0, t1, t2, t3 = T[0], T[1], T[2], T[3]
    if omega_nl > 0.0:  # the optional motor derate of §3.7 (see motor_torque), motoring quadrant only
        t0 = _derate(t0, eps * g0, omega_nl, tau_max)
        t1 = _derate(t1, eps * g1, omega_nl, tau_max)
        t2 = _derate(t2, eps * g2, omega_nl, tau_max)
        t3 = _derate(t3, eps * g3, omega_nl, tau_max)
    h0, h1, h2, h3 = math.tanh(g0), math.tanh(g1), math.tanh(g2), math.tanh(g3)
    w = z[2]
    if has_d:
        c, s = math.cos(z[3]), math.sin(z[3])
        dx, dy = c * D[0] + s * D[1], c * D[1] - s * D[0]
    for r in range(4):
        lin = G[4 + r, 0] * z[0] + G[4 + r, 1] * z[1] + G[4 + r, 2] * z[2]
        gyr = G[8 + r, 0] * z[0] + G[8 + r, 1] * z[1] + G[8 + r, 2] * z[2]
        v = (DR[r, 0] * t0 + DR[r, 1] * t1 + DR[r, 2] * t2 + DR[r, 3] * t3) \
            - (CO[r, 0] * h0 + CO[r, 1] * h1 + CO[r, 2] * h2 + CO[r, 3] * h3) + lin + w * gyr
        if ecc:
            v += CEN[r] * (w * w)
        if has_d:
            v += EX[r, 0] * dx + EX[r, 1] * dy + EX[r, 2] * D[2]
        out[r] = v


@njit(cache=True)
def _derate(tau, w, omega_nl, tau_max):
    lim = tau_max
    if tau * w > 0.0:
        lim = tau_max * min(max(1.0 - abs(w) / omega_nl, 0.0), 1.0)
    return min(max(tau, -lim), lim)


@njit(cache=True)
def _accel_rows(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, Q, V, T, D, has_d, out):
    """Inertial accelerations (N, 3) of N robots (q, qdot, tau, D rows) into ``out``."""
    z = np.empty(4)
    a = np.empty(4)
    for n in range(Q.shape[0]):
        c, s = math.cos(Q[n, 2]), math.sin(Q[n, 2])
        z[0], z[1] = c * V[n, 0] + s * V[n, 1], c * V[n, 1] - s * V[n, 0]
        z[2], z[3] = V[n, 2], Q[n, 2]
        _zdot1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, z, T[n], D[n], has_d, a)
        ax, ay = a[0] - z[2] * z[1], a[1] + z[2] * z[0]  # nu_dot + omega S nu
        out[n, 0], out[n, 1], out[n, 2] = c * ax - s * ay, s * ax + c * ay, a[2]


@njit(cache=True)
def _rk4_1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, q, qd, T, D, has_d, h, substeps, z, zs, k1, k2,
           k3, k4):
    """One robot: (q, qdot) (3,) each, in place, advanced by ``substeps`` RK4 steps of h with T held.

    The state integrated is (x, y, z) with z = (v_x, v_y, omega, phi) (:func:`_zdot1`); z's dynamics do not
    depend on x, y, so each stage adds its weighted position increment R(phi_i) (v_x, v_y)_i: the same
    arithmetic as classical RK4 on the full state."""
    c, s = math.cos(q[2]), math.sin(q[2])
    z[0], z[1], z[2], z[3] = c * qd[0] + s * qd[1], c * qd[1] - s * qd[0], qd[2], q[2]
    h2, h6 = 0.5 * h, h / 6.0
    dx = 0.0
    dy = 0.0
    for _ in range(substeps):
        _zdot1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, z, T, D, has_d, k1)
        for i in range(4):
            zs[i] = z[i] + h2 * k1[i]
        c, s = math.cos(z[3]), math.sin(z[3])
        dx += h6 * (c * z[0] - s * z[1])
        dy += h6 * (s * z[0] + c * z[1])
        _zdot1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, zs, T, D, has_d, k2)
        c, s = math.cos(zs[3]), math.sin(zs[3])
        dx += 2.0 * h6 * (c * zs[0] - s * zs[1])
        dy += 2.0 * h6 * (s * zs[0] + c * zs[1])
        for i in range(4):
            zs[i] = z[i] + h2 * k2[i]
        _zdot1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, zs, T, D, has_d, k3)
        c, s = math.cos(zs[3]), math.sin(zs[3])
        dx += 2.0 * h6 * (c * zs[0] - s * zs[1])
        dy += 2.0 * h6 * (s * zs[0] + c * zs[1])
        for i in range(4):
            zs[i] = z[i] + h * k3[i]
        _zdot1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, zs, T, D, has_d, k4)
        c, s = math.cos(zs[3]), math.sin(zs[3])
        dx += h6 * (c * zs[0] - s * zs[1])
        dy += h6 * (s * zs[0] + c * zs[1])
        for i in range(4):
            z[i] = z[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    c, s = math.cos(z[3]), math.sin(z[3])
    q[0] += dx
    q[1] += dy
    q[2] = z[3]
    qd[0], qd[1], qd[2] = c * z[0] - s * z[1], s * z[0] + c * z[1], z[2]


@njit(cache=True)
def _rk4_rows(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, Q, V, T, D, has_d, h, substeps):
    """:func:`_rk4_1` over the N rows of Q, V (N, 3) (in place), T (N, 4), D (N, 3)."""
    z, zs = np.empty(4), np.empty(4)
    k1, k2, k3, k4 = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    for n in range(Q.shape[0]):
        _rk4_1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, Q[n], V[n], T[n], D[n], has_d, h, substeps,
               z, zs, k1, k2, k3, k4)


def _rows(x, batch: tuple, k: int) -> np.ndarray:
    """(..., k) array broadcast to batch + (k,) -> a fresh contiguous (N, k) float64 array."""
    return np.ascontiguousarray(np.broadcast_to(x, batch + (k,)).reshape(-1, k), dtype=np.float64).copy()


def _batch(q, qdot, tau, tau_d):
    """Broadcast the inputs of step/accelerations; return the batch shape and (N, k) rows."""
    q = np.asarray(q, dtype=np.float64)
    qdot = np.asarray(qdot, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    shapes = [q.shape[:-1], qdot.shape[:-1], tau.shape[:-1]]
    if tau_d is not None:
        tau_d = np.asarray(tau_d, dtype=np.float64)
        shapes.append(tau_d.shape[:-1])
    batch = np.broadcast_shapes(*shapes)
    D = np.zeros((1, 3)) if tau_d is None else _rows(tau_d, batch, 3)
    return batch, _rows(q, batch, 3), _rows(qdot, batch, 3), _rows(tau, batch, 4), D


def accelerations(params: FMWRParams, q, qdot, tau, tau_d=None):
    """Inertial accelerations qddot (..., 3) (boxed form of §3.5, Eqs. 4-9).

    qddot = M(phi)^-1 (B(phi) [tau - tau_f(theta_dot)] - C(qdot) qdot - h - tau_d), theta_dot = Bᵀ(phi) qdot,
    with M(phi), h the Eq. (9) model terms when set in ``params`` (zero by default) and ``tau_d`` (..., 3)
    an optional extra external generalised force [N, N, N·m] entering like tau_d in Eq. (8). q (..., 3),
    qdot (..., 3), tau (..., 4) [N·m] broadcast; only phi = q[..., 2] enters. Computed as
    R(phi) (nu_dot + omega S nu) from the body-frame form :func:`_zdot1` (one copy of the dynamics).
    """
    batch, Q, Vw, T, D = _batch(q, qdot, tau, tau_d)
    if tau_d is None:
        D = np.zeros((Q.shape[0], 3))
    out = np.empty((Q.shape[0], 3))
    _accel_rows(*_consts(params), Q, Vw, T, D, tau_d is not None, out)
    return out.reshape(batch + (3,))


def step(params: FMWRParams, q, qdot, tau, dt: float = 0.02, substeps: int = 4, tau_d=None):
    """Advance (q, qdot) by dt [s] with classical RK4, torque held constant (zero-order hold) (§4).

    ``substeps`` RK4 steps of h = dt / substeps (4 × 0.005 s by default). q, qdot (..., 3), tau (..., 4)
    and the optional external tau_d (..., 3, also held) broadcast; returns the new (q, qdot), each (..., 3).
    Compiled (:func:`_rk4_1`); the simulator calls the same kernel on its state arrays directly.
    """
    batch, Q, Vw, T, D = _batch(q, qdot, tau, tau_d)
    if tau_d is None:
        D = np.zeros((Q.shape[0], 3))
    _rk4_rows(*_consts(params), Q, Vw, T, D, tau_d is not None, dt / substeps, int(substeps))
    return Q.reshape(batch + (3,)), Vw.reshape(batch + (3,))


def kinetic_energy(params: FMWRParams, qdot, phi=None):
    """Kinetic energy ½ qdotᵀ M qdot (...,) [J] (Eq. 2 reduced, §3.1). phi needed only when eccentric."""
    qdot = np.asarray(qdot, dtype=np.float64)
    M = mass_matrix(params, phi)
    return 0.5 * np.einsum("...i,...ij,...j->...", qdot, M, qdot)


# --------------------------------------------------------------------------- torque update (§4, §7.5)


def yaw_free_projection(dtau):
    """Project torques (..., 4) onto the yaw-free subspace: (I - ¼ y yᵀ) dtau, y = (-1, 1, -1, 1) (§7.5).

    The result produces M_z = 0 (up to rounding); forces F_x, F_y and the squeeze mode are unchanged.
    """
    dtau = np.asarray(dtau, dtype=np.float64)
    return dtau - (0.25 * (dtau @ _YAW))[..., None] * _YAW


def _shrink(peak, bound: float):
    """Factor min(1, bound / peak) with a trailing axis, safe at peak = 0."""
    return (bound / np.maximum(peak, bound))[..., None]


def update_torque(params: FMWRParams, tau, action, increment_scale: float = 1.0, yaw_mode: str = "project"):
    """New wheel torques (..., 4) [N·m] from the current ones and an action (..., 4) (§4, §7.5).

    The action is clipped to [-1, 1]⁴ and scaled: dtau = dtau_max · increment_scale · a.
    ``increment_scale`` is k when one decision spans k control steps (dt_control each) and the increment is
    applied once per decision: the per-wheel change is then <= k · dtau_max per k control steps, so the
    torque rate averaged over a decision never exceeds ``params.torque_rate_max`` (50 N·m/s).

    yaw_mode:

    * ``"project"`` (default, MODEL.md §14): dtau is projected onto the yaw-free subspace and rescaled
      uniformly so max|dtau_i| <= limit (projection can inflate a component:
      (1, 1, 1, -1) -> (0.5, 1.5, 0.5, -0.5)); the candidate tau + dtau is brought into the box
      |tau_i| <= tau_max by scaling all four torques together (per-wheel clipping would re-introduce yaw);
      if that makes the change exceed the rate limit, the torques move only that fraction of the way
      (a convex combination of old and candidate torques). Given |tau_i| <= tau_max on input, the output
      satisfies |tau_i| <= tau_max and |Δtau_i| <= limit; a yaw-free tau stays yaw-free and any yaw
      component of tau is never increased.
    * ``"penalty"``, ``"observe"``, ``"none"``: the paper's literal sat(tau + dtau), clipped per wheel; yaw
      is left to the reward (§7.5) or to a heading observation (A8).
    """
    if yaw_mode not in YAW_MODES:
        raise ValueError(f"yaw_mode must be one of {YAW_MODES}, got {yaw_mode!r}")
    if not increment_scale > 0:
        raise ValueError(f"increment_scale must be > 0, got {increment_scale}")
    tau = np.asarray(tau, dtype=np.float64)
    limit = params.dtau_max * increment_scale
    dtau = limit * np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    if yaw_mode != "project":
        return np.clip(tau + dtau, -params.tau_max, params.tau_max)
    dtau = yaw_free_projection(dtau)
    dtau = dtau * _shrink(np.abs(dtau).max(axis=-1), limit)
    cand = tau + dtau
    cand = cand * _shrink(np.abs(cand).max(axis=-1), params.tau_max)
    change = cand - tau
    return tau + change * _shrink(np.abs(change).max(axis=-1), limit)
