"""Tests of the FMWR model (idc/sim/fmwr.py) against closed forms and independent derivations.

References written here on purpose instead of imported: the §2.1 rolling constraint, Eq. (1), Eq. (7),
the body-frame form of §3.5, a Lagrange-multiplier model in (q, theta) (the "full DAE" of §3.6), the
Eq. (9) disturbance components and scipy's high-accuracy integrator.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from idc.sim import fmwr
from idc.sim.fmwr import FMWRParams

P = FMWRParams()
ECC = FMWRParams(delta_m_b=6.0, delta_I_b=0.25, eccentricity=(0.04, -0.03))
N_SQUEEZE = np.array([1.0, 1.0, -1.0, -1.0])
Y_YAW = np.array([-1.0, 1.0, -1.0, 1.0])

finite = {"allow_nan": False, "allow_infinity": False}
twists = arrays(np.float64, 3, elements=st.floats(-5, 5, **finite))
wheels = arrays(np.float64, 4, elements=st.floats(-50, 50, **finite))
torques_in_box = arrays(np.float64, 4, elements=st.floats(-P.tau_max, P.tau_max, **finite))
actions = arrays(np.float64, 4, elements=st.floats(-3, 3, **finite))


def rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rng_states(rng, n, speed=1.5, spin=1.0):
    q = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    qdot = np.column_stack([rng.uniform(-speed, speed, (n, 2)), rng.uniform(-spin, spin, n)])
    return q, qdot


# --------------------------------------------------------------------------- parameters (§3.7)


def test_derived_parameters_match_the_3_7_table():
    assert P.L == pytest.approx(0.40)
    assert P.l == pytest.approx(0.283, abs=5e-4)
    assert P.m_p == pytest.approx(34.0)
    assert P.k_w == pytest.approx(2.844, abs=5e-4)
    assert P.m_bar == pytest.approx(36.84, abs=5e-3)
    assert P.I_p == pytest.approx(1.620)
    assert P.I_bar == pytest.approx(2.075, abs=5e-4)
    assert 1 / P.r == pytest.approx(13.33, abs=5e-3)
    assert 4 / (P.r * P.m_bar) == pytest.approx(1.45, abs=5e-3)
    assert P.torque_rate_max == pytest.approx(50.0)
    assert P.radius == 0.36 and P.is_nominal


def test_params_are_frozen_hashable_and_validated():
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.m_b = 10.0  # type: ignore[misc]
    assert hash(P) == hash(FMWRParams()) and P == FMWRParams()
    assert not ECC.is_nominal
    for bad in ({"m_b": -1.0}, {"r": 0.0}, {"tau_max": 0.0}, {"b_v": -0.1}, {"eccentricity": (1.0,)}):
        with pytest.raises(ValueError):
            FMWRParams(**bad)
    with pytest.raises(ValueError):
        FMWRParams(omega_nl=0.0)


def test_3_7_consistency_numbers():
    """Cruise torques, coast-down, acceleration from rest, braking and yaw numbers of the §3.7 tables."""
    acc = lambda v, tau: fmwr.accelerations(P, np.zeros(3), [v, 0.0, 0.0], tau)
    for v, tau in ((1.0, 0.33), (1.3, 0.37), (1.5, 0.40)):  # cruise: zero acceleration at this torque
        assert P.b_v * v / P.r + P.tau_c * math.tanh(v / P.r / P.eps) == pytest.approx(tau, abs=5e-3)
        assert abs(acc(v, [tau] * 4)[0]) < 0.03
    assert 1.3 / P.r == pytest.approx(17.3, abs=0.05)
    assert acc(1.3, [0.0] * 4)[0] == pytest.approx(-0.54, abs=5e-3)  # coast-down
    assert acc(0.0, [1.0] * 4)[0] == pytest.approx(1.45, abs=5e-3)  # standstill: no Coulomb yet
    # "from rest" = just after breakaway (theta_dot = 0.5 rad/s: Coulomb saturated, viscous 0.005 N·m)
    assert acc(0.5 * P.r, [1.0] * 4)[0] == pytest.approx(1.16, abs=0.015)
    assert acc(0.5 * P.r, [2.0] * 4)[0] == pytest.approx(2.61, abs=0.015)
    assert acc(1.3, [-1.0] * 4)[0] == pytest.approx(-1.99, abs=5e-3)
    assert acc(1.3, [-2.0] * 4)[0] == pytest.approx(-3.44, abs=5e-3)
    assert fmwr.body_wrench(P, [-1.0, 1.0, -1.0, 1.0])[2] == pytest.approx(21.3, abs=0.05)
    assert acc(0.0, [-1.0, 1.0, -1.0, 1.0])[2] == pytest.approx(10.3, abs=0.05)


# --------------------------------------------------------------------------- kinematics (§2)


def test_J_b_follows_from_the_per_wheel_rolling_constraint():
    """§2.1: r theta_i = v_x + v_y tan(gamma_i) + (x_i tan(gamma_i) - y_i) omega, X-configuration."""
    a, b = P.a, P.b
    centres = [(a, b), (a, -b), (-a, b), (-a, -b)]
    gammas = np.radians([-45.0, 45.0, 45.0, -45.0])
    rows = [[1.0, math.tan(g), x * math.tan(g) - y] for (x, y), g in zip(centres, gammas)]
    np.testing.assert_allclose(P.J_b, np.array(rows) / P.r, atol=1e-12)
    np.testing.assert_allclose(P.J_b.T @ P.J_b, 4 / P.r**2 * np.diag([1, 1, P.L**2]), atol=1e-9)


def test_J_b_matches_modern_robotics_H0():
    """§2.5: MR orders wheels FL, FR, RR, RL and the twist (omega, v_x, v_y)."""
    lw = P.a + P.b
    H0 = np.array([[-lw, 1, -1], [lw, 1, 1], [lw, 1, -1], [-lw, 1, 1]]) / P.r
    reordered = H0[[0, 1, 3, 2]][:, [1, 2, 0]]
    np.testing.assert_allclose(reordered, P.J_b, atol=1e-12)


@pytest.mark.parametrize(
    "twist, signs",
    [((0.0, 1.0, 0.0), (-1, 1, 1, -1)), ((0.0, 0.0, 1.0), (-1, 1, -1, 1)), ((1.0, 0.0, 0.0), (1, 1, 1, 1))],
)
def test_sign_patterns_of_2_6(twist, signs):
    np.testing.assert_array_equal(np.sign(fmwr.inverse_kinematics(P, twist)), signs)


def test_inertial_inverse_kinematics_is_eq_1():
    rng = np.random.default_rng(0)
    q, qdot = rng_states(rng, 50)
    phi, (xd, yd, wd) = q[:, 2], qdot.T
    S, K, g, l = np.sin(phi + np.pi / 4), np.cos(phi + np.pi / 4), math.sqrt(2) / P.r, P.L / P.r
    eq1 = np.column_stack(
        [
            g * (S * xd - K * yd) - l * wd,
            g * (K * xd + S * yd) + l * wd,
            g * (K * xd + S * yd) - l * wd,
            g * (S * xd - K * yd) + l * wd,
        ]
    )
    np.testing.assert_allclose(fmwr.wheel_speeds(P, phi, qdot), eq1, atol=1e-10)


def test_input_matrix_is_eq_7_and_its_transpose_gives_wheel_speeds():
    rng = np.random.default_rng(1)
    q, qdot = rng_states(rng, 20)
    phi = q[:, 2]
    B = fmwr.input_matrix(P, phi)
    assert B.shape == (20, 3, 4)
    c, s, r, L = np.cos(phi), np.sin(phi), P.r, P.L
    ones = np.ones_like(c)
    eq7 = (
        np.stack(
            [
                np.stack([c + s, c - s, c - s, c + s], -1),
                np.stack([s - c, s + c, s + c, s - c], -1),
                np.stack([-L * ones, L * ones, -L * ones, L * ones], -1),
            ],
            -2,
        )
        / r
    )
    np.testing.assert_allclose(B, eq7, atol=1e-12)
    S, K = np.sin(phi + np.pi / 4), np.cos(phi + np.pi / 4)
    np.testing.assert_allclose(B[:, 0, 0], math.sqrt(2) / r * S, atol=1e-12)
    np.testing.assert_allclose(B[:, 1, 0], -math.sqrt(2) / r * K, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,ni->nj", B, qdot), fmwr.wheel_speeds(P, phi, qdot), atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(twists)
def test_forward_after_inverse_is_identity_and_compatible(nu):
    w = fmwr.inverse_kinematics(P, nu)
    np.testing.assert_allclose(fmwr.forward_kinematics(P, w), nu, atol=1e-12)
    assert abs(w @ N_SQUEEZE) <= 1e-10 * (1 + np.abs(w).max())  # compatibility condition of §2.4


@settings(max_examples=200, deadline=None)
@given(wheels)
def test_inverse_after_forward_is_projection_onto_compatible_subspace(w):
    back = fmwr.inverse_kinematics(P, fmwr.forward_kinematics(P, w))
    compatible = w - (w @ N_SQUEEZE) / 4 * N_SQUEEZE
    np.testing.assert_allclose(back, compatible, atol=1e-9)
    np.testing.assert_allclose(
        fmwr.inverse_kinematics(P, fmwr.forward_kinematics(P, compatible)), compatible, atol=1e-9
    )
    np.testing.assert_allclose(fmwr.forward_kinematics(P, N_SQUEEZE), 0.0, atol=1e-15)


def test_world_body_rotations_are_inverse():
    rng = np.random.default_rng(2)
    v, phi = rng.normal(size=(10, 3)), rng.uniform(-4, 4, 10)
    np.testing.assert_allclose(fmwr.world_to_body(phi, fmwr.body_to_world(phi, v)), v, atol=1e-14)
    np.testing.assert_allclose(fmwr.body_to_world(phi[0], v[0]), rot(phi[0]) @ v[0], atol=1e-14)


# --------------------------------------------------------------------------- forces (§3.3, §6)


def test_body_wrench_is_eqs_14_15_and_Mz():
    t = np.array([0.3, -1.1, 0.7, 1.9])
    Fx, Fy, Mz = fmwr.body_wrench(P, t)
    assert Fx == pytest.approx((t[0] + t[1] + t[2] + t[3]) / P.r)
    assert Fy == pytest.approx((-t[0] + t[1] + t[2] - t[3]) / P.r)
    assert Mz == pytest.approx(P.L / P.r * (-t[0] + t[1] - t[2] + t[3]))
    np.testing.assert_allclose(fmwr.body_wrench(P, N_SQUEEZE), 0.0, atol=1e-12)  # internal squeeze mode


@settings(max_examples=200, deadline=None)
@given(torques_in_box, twists)
def test_virtual_work_torque_power_equals_wrench_power(tau, nu):
    power_wheels = tau @ fmwr.inverse_kinematics(P, nu)
    assert power_wheels == pytest.approx(fmwr.body_wrench(P, tau) @ nu, rel=1e-12, abs=1e-10)


def test_world_force_is_input_matrix_times_tau_eq_12():
    rng = np.random.default_rng(3)
    phi, tau = rng.uniform(-4, 4, 15), rng.uniform(-2, 2, (15, 4))
    B = fmwr.input_matrix(P, phi)
    np.testing.assert_allclose(fmwr.world_force(P, phi, tau), np.einsum("nij,nj->ni", B, tau), atol=1e-12)
    FX, FY, _ = fmwr.world_force(P, 0.3, tau[0])
    c, s, t = math.cos(0.3), math.sin(0.3), tau[0]
    assert FX == pytest.approx(((c + s) * (t[0] + t[3]) + (c - s) * (t[1] + t[2])) / P.r)
    assert FY == pytest.approx(((s - c) * (t[0] + t[3]) + (s + c) * (t[1] + t[2])) / P.r)


def test_wheel_friction_closed_form_odd_and_monotone():
    w = np.linspace(-30, 30, 2001)
    f = fmwr.wheel_friction(P, w)
    np.testing.assert_allclose(f, 0.01 * w + 0.2 * np.tanh(w / 0.1), atol=1e-15)
    np.testing.assert_allclose(fmwr.wheel_friction(P, -w), -f, atol=1e-15)
    assert np.all(np.diff(f) > 0)


def test_coriolis_matrix_is_eq_6_and_skew():
    qdot = np.array([0.4, -0.7, 0.9])
    C = fmwr.coriolis_matrix(P, qdot)
    np.testing.assert_allclose(C, P.k_w * 0.9 * np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 0]]), atol=1e-15)
    np.testing.assert_allclose(C, -C.T, atol=0)
    np.testing.assert_allclose(C @ qdot, P.k_w * 0.9 * np.array([-0.7, -0.4, 0.0]), atol=1e-15)


# --------------------------------------------------------------------------- dynamics (§3)


def boxed_inertial(params, q, qdot, tau, tau_d=None):
    """§3.5 boxed form built literally from the public matrices: M^-1 (B (tau - tau_f) - C qdot - tau_d)."""
    phi = q[..., 2]
    B = fmwr.input_matrix(params, phi)
    thd = np.einsum("...ij,...i->...j", B, qdot)
    gen = np.einsum("...ij,...j->...i", B, tau - fmwr.wheel_friction(params, thd))
    gen = gen - np.einsum("...ij,...j->...i", fmwr.coriolis_matrix(params, qdot), qdot)
    gen = gen - fmwr.disturbance(params, q, qdot, np.zeros_like(qdot), tau_ext=tau_d)  # h + tau_ext
    M = np.broadcast_to(fmwr.mass_matrix(params, phi), phi.shape + (3, 3))
    return np.linalg.solve(M, gen[..., None])[..., 0]


@pytest.mark.parametrize("params", [P, ECC], ids=["nominal", "eccentric"])
def test_accelerations_equal_the_boxed_inertial_form(params):
    rng = np.random.default_rng(4)
    q, qdot = rng_states(rng, 64, spin=3.0)
    tau, tau_d = rng.uniform(-2, 2, (64, 4)), rng.normal(0, 5, (64, 3))
    np.testing.assert_allclose(
        fmwr.accelerations(params, q, qdot, tau), boxed_inertial(params, q, qdot, tau), atol=1e-12
    )
    np.testing.assert_allclose(
        fmwr.accelerations(params, q, qdot, tau, tau_d),
        boxed_inertial(params, q, qdot, tau, tau_d),
        atol=1e-12,
    )


def test_body_frame_form_with_m_p_centripetal_agrees_with_inertial_form():
    """§3.5 body form: m_bar v̇_x = m_p omega v_y + ..., m_bar v̇_y = -m_p omega v_x + ..., I_bar omegȧ = ..."""
    rng = np.random.default_rng(5)
    q, qdot = rng_states(rng, 40, spin=3.0)
    tau = rng.uniform(-2, 2, (40, 4))
    for qi, qdi, ti in zip(q, qdot, tau):
        R = rot(qi[2])
        vx, vy, w = R.T @ qdi
        th = P.J_b @ np.array([vx, vy, w])
        tf = P.b_v * th + P.tau_c * np.tanh(th / P.eps)
        t, r, L = ti - tf, P.r, P.L
        body = np.array(
            [
                (P.m_p * w * vy + (t[0] + t[1] + t[2] + t[3]) / r) / P.m_bar,
                (-P.m_p * w * vx + (-t[0] + t[1] + t[2] - t[3]) / r) / P.m_bar,
                L / r * (-t[0] + t[1] - t[2] + t[3]) / P.I_bar,
            ]
        )
        # nu = R^T qdot  =>  nu_dot = R^T qddot + omega (v_y, -v_x, 0)
        from_inertial = R.T @ fmwr.accelerations(P, qi, qdi, ti) + w * np.array([vy, -vx, 0.0])
        np.testing.assert_allclose(from_inertial, body, atol=1e-12)


def test_steady_state_speed_matches_the_scalar_friction_balance():
    """Constant torques, from rest: forward, strafe and diagonal (only two wheels turn) settle where the
    driven wheels' torque balances b_v theta + tau_c tanh(theta / eps)."""
    tau0 = np.array([0.25, 0.5, 0.9])
    patterns = {"forward": (1, 1, 1, 1), "strafe": (-1, 1, 1, -1), "diagonal": (1, 0, 0, 1)}
    tau = np.concatenate([np.outer(tau0, p) for p in patterns.values()])  # (9, 4)
    q, qdot = np.zeros((9, 3)), np.zeros((9, 3))
    for _ in range(4000):  # 80 s; slowest time constant m_bar r² / (4 b_v) ≈ 5.2 s
        q, qdot = fmwr.step(P, q, qdot, tau)
    theta = np.array(
        [brentq(lambda w, t=t: P.b_v * w + P.tau_c * math.tanh(w / P.eps) - t, 0, 500) for t in tau0]
    )
    v = theta * P.r
    expected = np.concatenate(
        [np.column_stack([v, 0 * v]), np.column_stack([0 * v, v]), np.column_stack([v / 2, -v / 2])]
    )
    np.testing.assert_allclose(qdot[:, :2], expected, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(qdot[:, 2], 0.0, atol=1e-12)
    w_diag = fmwr.wheel_speeds(P, q[6:, 2], qdot[6:])
    np.testing.assert_allclose(w_diag[:, [1, 2]], 0.0, atol=1e-6)  # FR and RL stand still
    np.testing.assert_allclose(w_diag[:, 0], theta, rtol=1e-5)


def test_energy_identity_pointwise():
    """§3.6: d/dt(½ qdotᵀ M qdot) = qdotᵀ M qddot = theta_dotᵀ (tau - tau_f) for the nominal model."""
    rng = np.random.default_rng(6)
    q, qdot = rng_states(rng, 200, spin=3.0)
    tau = rng.uniform(-2, 2, (200, 4))
    qdd = fmwr.accelerations(P, q, qdot, tau)
    lhs = np.einsum("ni,ij,nj->n", qdot, fmwr.mass_matrix(P), qdd)
    thd = fmwr.wheel_speeds(P, q[:, 2], qdot)
    rhs = np.einsum("ni,ni->n", thd, tau - fmwr.wheel_friction(P, thd))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-11)


def torque_profile(t):
    """Smooth, arbitrary wheel torques [N·m] (all four different, non-zero yaw moment)."""
    return np.array(
        [
            0.8 * math.sin(1.3 * t) + 0.3,
            0.6 * math.cos(0.7 * t),
            -0.5 * math.sin(2.1 * t + 1) + 0.2,
            0.9 * math.sin(0.4 * t),
        ]
    )


@pytest.mark.parametrize("params", [P, ECC], ids=["nominal", "eccentric"])
def test_energy_identity_along_a_trajectory(params):
    """KE(t) - KE(0) = ∫ theta_dotᵀ (tau - tau_f) - qdotᵀ tau_ext dt, integrated alongside the motion."""
    push = np.array([3.0, -2.0, 0.5])

    def rhs(t, y):
        q, qdot = y[:3], y[3:6]
        tau = torque_profile(t)
        thd = fmwr.wheel_speeds(params, q[2], qdot)
        power = thd @ (tau - fmwr.wheel_friction(params, thd)) - qdot @ push
        return np.concatenate([qdot, fmwr.accelerations(params, q, qdot, tau, push), [power]])

    y0 = np.array([0.0, 0.0, 0.2, 0.3, -0.1, 0.8, 0.0])
    sol = solve_ivp(rhs, (0, 5), y0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    for t in np.linspace(0, 5, 11):
        y = sol.sol(t)
        ke = fmwr.kinetic_energy(params, y[3:6], y[2]) - fmwr.kinetic_energy(params, y0[3:6], y0[2])
        assert ke == pytest.approx(y[6], abs=1e-8)


def test_coriolis_turns_the_velocity_when_spinning_without_friction():
    """Eq. (6) prediction: with no torque and no friction, omega is constant, ½ qdotᵀ M qdot is conserved and
    the world-frame velocity turns at the rate (k_w / m_bar) omega (it would stay fixed with C = 0)."""
    free = dataclasses.replace(P, b_v=0.0, tau_c=0.0)
    q, qdot = np.array([0.0, 0.0, 0.3]), np.array([0.8, -0.2, 2.0])
    ke0 = fmwr.kinetic_energy(free, qdot)
    T = 5.0
    for _ in range(round(T / 0.02)):
        q, qdot = fmwr.step(free, q, qdot, np.zeros(4))
    turn = free.k_w / free.m_bar * 2.0 * T  # ≈ 0.77 rad
    np.testing.assert_allclose(qdot[:2], rot(turn)[:2, :2] @ np.array([0.8, -0.2]), atol=1e-9)
    assert qdot[2] == pytest.approx(2.0, abs=1e-12)
    assert q[2] == pytest.approx(0.3 + 2.0 * T, abs=1e-9)
    assert fmwr.kinetic_energy(free, qdot) == pytest.approx(ke0, rel=1e-10)
    # position: the integral of the turning velocity (circle of radius |v| / rate)
    k = free.k_w / free.m_bar * 2.0
    v0 = np.array([0.8, -0.2])
    x_expected = (
        np.array([[math.sin(k * T), math.cos(k * T) - 1], [1 - math.cos(k * T), math.sin(k * T)]]) @ v0
    ) / k
    np.testing.assert_allclose(q[:2], x_expected, atol=1e-8)


def constrained_lagrange_rhs(params, tau_of_t):
    """Independent reference (§3.2, §3.6): platform + wheels in (q, theta) with Lagrange multipliers.

    Unknowns (qddot, theta_ddot, lambda): M_q qddot = Jᵀ lambda, I_w theta_ddot = tau - tau_f - lambda,
    J qddot + J̇ qdot = theta_ddot, with J(phi) = J_b R(phi)ᵀ from the rolling constraint. State: (q, qdot,
    theta_dot); theta_dot is integrated, not taken from J qdot.
    """
    a, b, r = params.a, params.b, params.r
    gammas = np.radians([-45.0, 45.0, 45.0, -45.0])
    centres = [(a, b), (a, -b), (-a, b), (-a, -b)]
    Jb = np.array([[1.0, math.tan(g), x * math.tan(g) - y] for (x, y), g in zip(centres, gammas)]) / r
    m_p = params.m_b + 4 * params.m_w
    I_p = params.I_b + 4 * params.m_w * (a * a + b * b)
    Mq = np.diag([m_p, m_p, I_p])
    Iw = params.I_w

    def rhs(t, y):
        phi, qdot, thd = y[2], y[3:6], y[6:10]
        c, s = math.cos(phi), math.sin(phi)
        Rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
        dRt = np.array([[-s, c, 0], [-c, -s, 0], [0, 0, 0.0]]) * qdot[2]
        J, Jdot = Jb @ Rt, Jb @ dRt
        A = np.zeros((11, 11))
        A[0:3, 0:3], A[0:3, 7:11] = Mq, -J.T
        A[3:7, 3:7], A[3:7, 7:11] = Iw * np.eye(4), np.eye(4)
        A[7:11, 0:3], A[7:11, 3:7] = J, -np.eye(4)
        tau_f = params.b_v * thd + params.tau_c * np.tanh(thd / params.eps)
        rhs_vec = np.concatenate([np.zeros(3), tau_of_t(t) - tau_f, -Jdot @ qdot])
        sol = np.linalg.solve(A, rhs_vec)
        return np.concatenate([qdot, sol[0:3], sol[3:7]])

    return rhs


def test_reduced_model_matches_the_constrained_lagrange_model_and_C0_drifts():
    """§3.6: the reduced model with Eq. (6) matches the (q, theta) multiplier model; C = 0 does not."""
    T = 4.0
    q0, qd0 = np.array([0.0, 0.0, 0.0]), np.array([0.2, 0.1, 0.5])
    th0 = fmwr.wheel_speeds(P, q0[2], qd0)
    dae = solve_ivp(
        constrained_lagrange_rhs(P, torque_profile),
        (0, T),
        np.concatenate([q0, qd0, th0]),
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
    )

    def reduced(with_C):
        def rhs(t, y):
            qdd = fmwr.accelerations(P, y[:3], y[3:], torque_profile(t))
            if not with_C:  # add back M^-1 C qdot
                qdd = qdd + np.linalg.solve(fmwr.mass_matrix(P), fmwr.coriolis_matrix(P, y[3:]) @ y[3:])
            return np.concatenate([y[3:], qdd])

        return solve_ivp(rhs, (0, T), np.concatenate([q0, qd0]), method="DOP853", rtol=1e-10, atol=1e-12).y[
            :, -1
        ]

    y_dae, y_red, y_c0 = dae.y[:, -1], reduced(True), reduced(False)
    assert np.abs(y_red[:3] - y_dae[:3]).max() < 1e-8
    assert np.abs(y_red[3:] - y_dae[3:6]).max() < 1e-8
    assert np.abs(y_dae[6:] - fmwr.wheel_speeds(P, y_dae[2], y_dae[3:6])).max() < 1e-8  # no constraint drift
    assert np.abs(y_c0[:2] - y_dae[:2]).max() > 0.02  # the naive (C = 0) model is measurably wrong


def integrate_reference(params, q, qdot, taus, tau_d=None, dt=0.02):
    """solve_ivp (DOP853, rtol 1e-12) over each zero-order-hold interval of the torque sequence."""
    y = np.concatenate([q, qdot])
    for tau in taus:
        f = lambda t, y, tau=tau: np.concatenate(
            [y[3:], fmwr.accelerations(params, y[:3], y[3:], tau, tau_d)]
        )
        y = solve_ivp(f, (0, dt), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    return y[:3], y[3:]


@pytest.mark.parametrize(
    "params, tau_d", [(P, None), (ECC, np.array([2.0, -1.0, 0.3]))], ids=["nominal", "eccentric+push"]
)
def test_rk4_step_matches_high_accuracy_integration(params, tau_d):
    """4 s of random piecewise-constant torques, initial yaw rate 0.5 rad/s; also checks 4th order (between
    8 and 16 substeps: at 4 the yaw mode, h·lambda ≈ 0.55, is not yet in the asymptotic regime)."""
    rng = np.random.default_rng(7)
    taus = np.clip(np.cumsum(rng.uniform(-0.3, 0.3, (200, 4)), axis=0), -2, 2)
    q0, qd0 = np.array([1.0, 2.0, 0.4]), np.array([0.5, -0.3, 0.5])
    q_ref, qd_ref = integrate_reference(params, q0, qd0, taus, tau_d)
    errors = []
    for substeps in (4, 8, 16):
        q, qd = q0, qd0
        for tau in taus:
            q, qd = fmwr.step(params, q, qd, tau, substeps=substeps, tau_d=tau_d)
        errors.append(max(np.abs(q - q_ref).max(), np.abs(qd - qd_ref).max()))
    assert errors[0] < 1e-6  # default h = 5 ms
    assert errors[1] / errors[2] > 10  # halving h: ≈ 16× for RK4


def test_rest_stays_at_rest_exactly():
    q, qd = fmwr.step(P, np.zeros(3), np.zeros(3), np.zeros(4))
    np.testing.assert_array_equal(q, 0.0)
    np.testing.assert_array_equal(qd, 0.0)


def test_batched_and_unbatched_agree_and_broadcast():
    rng = np.random.default_rng(8)
    q, qdot = rng_states(rng, 32, spin=2.0)
    tau = rng.uniform(-2, 2, (32, 4))
    qb, vb = fmwr.step(P, q, qdot, tau)
    assert qb.shape == vb.shape == (32, 3)
    single = [fmwr.step(P, q[i], qdot[i], tau[i]) for i in range(32)]
    # identical up to the BLAS kernel's rounding (different kernels for N = 1 and N = 32)
    np.testing.assert_allclose(qb, np.array([s[0] for s in single]), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(vb, np.array([s[1] for s in single]), rtol=1e-14, atol=1e-15)
    q2, v2 = fmwr.step(P, q.reshape(4, 8, 3), qdot.reshape(4, 8, 3), tau.reshape(4, 8, 4))
    np.testing.assert_array_equal(q2.reshape(32, 3), qb)  # same batch size: bit for bit
    np.testing.assert_array_equal(v2.reshape(32, 3), vb)
    qs, _vs = fmwr.step(P, q, qdot, tau[0])  # one torque for every robot
    np.testing.assert_allclose(qs, fmwr.step(P, q, qdot, np.broadcast_to(tau[0], (32, 4)))[0], rtol=1e-14)
    acc = fmwr.accelerations(P, q.reshape(4, 8, 3), qdot.reshape(4, 8, 3), tau.reshape(4, 8, 4))
    np.testing.assert_allclose(
        acc.reshape(32, 3), [fmwr.accelerations(P, *x) for x in zip(q, qdot, tau)], rtol=1e-13, atol=1e-14
    )
    np.testing.assert_array_equal(fmwr.step(P, q, qdot, tau)[0], qb)  # deterministic


# --------------------------------------------------------------------------- Eqs. (8)-(9)


def test_eccentric_mass_matrix_entries_and_definiteness():
    m, (dx, dy) = ECC.m_b + ECC.delta_m_b, ECC.eccentricity
    for phi in (0.0, 0.7, -2.5):
        M = fmwr.mass_matrix(ECC, phi)
        ex, ey = rot(phi)[:2, :2] @ np.array([dx, dy])
        expected = np.diag([P.m_bar + 6.0, P.m_bar + 6.0, P.I_bar + 0.25 + m * (dx * dx + dy * dy)])
        expected[0, 2] = expected[2, 0] = -m * ey
        expected[1, 2] = expected[2, 1] = m * ex
        np.testing.assert_allclose(M, expected, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(M) > 0)
    np.testing.assert_allclose(fmwr.mass_matrix(ECC, nominal=True), fmwr.mass_matrix(P))
    with pytest.raises(ValueError):
        fmwr.mass_matrix(ECC)


def test_disturbance_is_eq_9_and_closes_eq_8():
    rng = np.random.default_rng(9)
    q, qdot = rng_states(rng, 30, spin=3.0)
    tau, ext = rng.uniform(-2, 2, (30, 4)), rng.normal(size=(30, 3))
    np.testing.assert_array_equal(fmwr.disturbance(P, q, qdot, rng.normal(size=(30, 3))), 0.0)
    qdd = fmwr.accelerations(ECC, q, qdot, tau, ext)
    td = fmwr.disturbance(ECC, q, qdot, qdd, tau_ext=ext)
    # Eq. (9) written out: unknown load + centroid shift (+ external)
    m, (dx, dy) = ECC.m_b + ECC.delta_m_b, ECC.eccentricity
    phi, w = q[:, 2], qdot[:, 2]
    ex, ey = np.cos(phi) * dx - np.sin(phi) * dy, np.sin(phi) * dx + np.cos(phi) * dy
    xdd, ydd, pdd = qdd.T
    eq9 = (
        np.column_stack(
            [
                6.0 * xdd + m * (-ey * pdd - ex * w**2),
                6.0 * ydd + m * (ex * pdd - ey * w**2),
                0.25 * pdd + m * (-ey * xdd + ex * ydd + (dx * dx + dy * dy) * pdd),
            ]
        )
        + ext
    )
    np.testing.assert_allclose(td, eq9, atol=1e-10)
    # Eq. (8): M_0 qddot + C qdot + F qdot + f(qdot) + tau_d = B tau, friction mapped through B
    B = fmwr.input_matrix(ECC, phi)
    thd = fmwr.wheel_speeds(ECC, phi, qdot)
    lhs = qdd @ fmwr.mass_matrix(ECC, nominal=True) + np.einsum(
        "nij,nj->ni", fmwr.coriolis_matrix(ECC, qdot), qdot
    )
    lhs = lhs + np.einsum("nij,nj->ni", B, fmwr.wheel_friction(ECC, thd)) + td
    np.testing.assert_allclose(lhs, np.einsum("nij,nj->ni", B, tau), atol=1e-10)


def test_kinetic_energy_closed_form():
    qdot = np.array([[0.3, -0.4, 1.2], [1.0, 0.0, 0.0]])
    ke = fmwr.kinetic_energy(P, qdot)
    np.testing.assert_allclose(
        ke, 0.5 * (P.m_bar * (qdot[:, 0] ** 2 + qdot[:, 1] ** 2) + P.I_bar * qdot[:, 2] ** 2)
    )
    # equals Eq. (2) summed over bodies: platform + wheel hubs + wheel spin
    nu = qdot[0]
    eq2 = 0.5 * P.m_p * (nu[0] ** 2 + nu[1] ** 2) + 0.5 * P.I_p * nu[2] ** 2
    eq2 += 0.5 * P.I_w * np.sum(fmwr.inverse_kinematics(P, nu) ** 2)
    assert ke[0] == pytest.approx(eq2, rel=1e-12)


# --------------------------------------------------------------------------- motor derate (§3.7, off)


def test_motor_derate_is_off_by_default_and_limits_motoring_only():
    w = np.array([0.0, 17.5, 35.0, -20.0])
    tau = np.array([2.0, 2.0, 2.0, 2.0])
    np.testing.assert_array_equal(fmwr.motor_torque(P, tau, w), tau)
    D = dataclasses.replace(P, omega_nl=35.0)
    np.testing.assert_allclose(fmwr.motor_torque(D, tau, w), [2.0, 1.0, 0.0, 2.0])  # last one brakes
    np.testing.assert_allclose(fmwr.motor_torque(D, -tau, w), [-2.0, -2.0, -2.0, -2.0 * (1 - 20 / 35)])
    q, qd = np.zeros(3), np.zeros(3)
    for _ in range(1500):  # 30 s at full torque: top speed stays below the no-load speed
        q, qd = fmwr.step(D, q, qd, np.full(4, 2.0))
    assert 0 < qd[0] / D.r < 35.0
    expected = brentq(lambda th: 2.0 * (1 - th / 35) - (D.b_v * th + D.tau_c * math.tanh(th / D.eps)), 0, 35)
    assert qd[0] / D.r == pytest.approx(expected, rel=1e-4)


# --------------------------------------------------------------------------- torque update (§4, §7.5)


def test_yaw_free_projection():
    np.testing.assert_allclose(fmwr.yaw_free_projection([1.0, 1.0, 1.0, -1.0]), [0.5, 1.5, 0.5, -0.5])
    d = np.random.default_rng(10).normal(size=(50, 4))
    p = fmwr.yaw_free_projection(d)
    np.testing.assert_allclose(p @ Y_YAW, 0.0, atol=1e-14)
    np.testing.assert_allclose(fmwr.yaw_free_projection(p), p, atol=1e-15)  # idempotent
    np.testing.assert_allclose(fmwr.body_wrench(P, p)[:, :2], fmwr.body_wrench(P, d)[:, :2], atol=1e-12)


def test_update_torque_examples():
    up = fmwr.update_torque
    # projection inflates (1, 1, 1, -1) to (0.5, 1.5, 0.5, -0.5); uniform rescale to the 1 N·m limit
    np.testing.assert_allclose(up(P, np.zeros(4), [1, 1, 1, -1]), [1 / 3, 1, 1 / 3, -1 / 3])
    np.testing.assert_allclose(up(P, np.zeros(4), [1, 1, 1, -1], yaw_mode="none"), [1, 1, 1, -1])
    # box: all four scaled together
    np.testing.assert_allclose(up(P, np.full(4, 1.8), [1, 1, 1, 1]), np.full(4, 2.0))
    # per-wheel clipping re-introduces yaw, the projection mode does not
    tau = np.array([1.5, 1.0, -0.5, 0.0])  # yaw-free
    clipped = up(P, tau, [1, 1, 1, 1], yaw_mode="penalty")
    np.testing.assert_allclose(clipped, [2.0, 2.0, 0.5, 1.0])
    assert abs(clipped @ Y_YAW) == pytest.approx(0.5)
    np.testing.assert_allclose(up(P, tau, [1, 1, 1, 1]), [2.0, 1.6, 0.4, 0.8])
    # scaling into the box would exceed the rate limit: move that fraction of the way
    np.testing.assert_allclose(up(P, np.array([2.0, 2.0, -2.0, -2.0]), [1, 1, 1, 1]), [2.0, 2.0, -1.0, -1.0])
    # actions are clipped to [-1, 1]; increment_scale k multiplies the increment
    np.testing.assert_allclose(up(P, np.zeros(4), [5, 5, 5, 5]), np.ones(4))
    np.testing.assert_allclose(up(P, np.zeros(4), [0.5] * 4, increment_scale=3), np.full(4, 1.5))
    np.testing.assert_allclose(
        up(P, np.zeros(4), [0.1, 0.2, 0.1, 0.2]), fmwr.yaw_free_projection([0.1, 0.2, 0.1, 0.2])
    )
    with pytest.raises(ValueError):
        up(P, np.zeros(4), np.zeros(4), yaw_mode="clip")
    with pytest.raises(ValueError):
        up(P, np.zeros(4), np.zeros(4), increment_scale=0)


@settings(max_examples=300, deadline=None)
@given(torques_in_box, actions, st.floats(0.05, 10.0), st.sampled_from(fmwr.YAW_MODES), st.booleans())
def test_update_torque_respects_box_and_rate_limit(tau, action, scale, mode, start_yaw_free):
    if start_yaw_free:
        tau = fmwr.yaw_free_projection(tau)
        tau = tau * min(1.0, P.tau_max / max(np.abs(tau).max(), 1e-300))
    new = fmwr.update_torque(P, tau, action, increment_scale=scale, yaw_mode=mode)
    limit = P.dtau_max * scale
    assert np.all(np.abs(new) <= P.tau_max * (1 + 1e-12))
    assert np.all(np.abs(new - tau) <= limit * (1 + 1e-12) + 1e-15)
    if mode == "project":
        assert abs(new @ Y_YAW) <= abs(tau @ Y_YAW) + 1e-12  # yaw never grows
    else:
        np.testing.assert_array_equal(
            new, np.clip(tau + limit * np.clip(action, -1, 1), -P.tau_max, P.tau_max)
        )


def test_update_torque_is_batched():
    rng = np.random.default_rng(11)
    tau, act = rng.uniform(-2, 2, (16, 4)), rng.uniform(-2, 2, (16, 4))
    for mode in fmwr.YAW_MODES:
        out = fmwr.update_torque(P, tau, act, yaw_mode=mode)
        np.testing.assert_array_equal(
            out, [fmwr.update_torque(P, t, a, yaw_mode=mode) for t, a in zip(tau, act)]
        )


def test_project_mode_keeps_heading_over_a_long_random_rollout():
    """40 s of random actions for 8 robots: M_z stays 0 (to rounding) and phi stays phi_0."""
    rng = np.random.default_rng(12)
    phi0 = rng.uniform(-np.pi, np.pi, 8)
    q = np.column_stack([np.zeros((8, 2)), phi0])
    qdot, tau = np.zeros((8, 3)), np.zeros((8, 4))
    max_mz = 0.0
    for _ in range(2000):
        tau = fmwr.update_torque(P, tau, rng.uniform(-1, 1, (8, 4)))
        max_mz = max(max_mz, np.abs(fmwr.body_wrench(P, tau)[:, 2]).max())
        q, qdot = fmwr.step(P, q, qdot, tau)
    assert max_mz < 1e-12
    np.testing.assert_allclose(q[:, 2], phi0, atol=1e-12)  # in practice bit-identical
    np.testing.assert_allclose(qdot[:, 2], 0.0, atol=1e-12)
    assert np.abs(qdot[:, :2]).max() > 0.1  # the robots did move
