"""A robot that moves like a pedestrian: the social force model of MODEL.md §10.2 applied to the robot.

A classical baseline that needs no training. The robot is one more social-force agent: it is attracted by
its goal (or, in scene 1, by the inner-corner waypoint while the straight path is blocked) and repelled by
the pedestrians and the walls with the Helbing–Farkas–Vicsek 2000 force law that drives the crowd
(:class:`idc.sim.crowd.SocialForceCrowd`), using the robot's radius r_R:

    a_sfm = (v0·e − v)/τ + Σ_j f_ij/m + Σ_W f_iW/m,                                         (MODEL.md §10.2)
    f_ij  = [A e^{(r_ij − d_ij)/B} w(φ_ij) + k g(r_ij − d_ij)] n_ij + κ g(r_ij − d_ij) Δv^t_ji t_ij,
    f_iW  = [A e^{(r_R − d_iW)/B} + k g(r_R − d_iW)] n_iW − κ g(r_R − d_iW) (v·t_iW) t_iW,

with r_ij = r_R + r_P, w(φ) = λ + (1 − λ)(1 + cos φ)/2, cos φ_ij = −n_ij·e. The desired speed is
``min(v0, kp·distance to goal)`` so the robot arrives instead of overshooting (a pedestrian's goal is a
region, the robot's a 0.3 m disc).

How the two robot models follow it:

* FMWR (torque increments, mode ``idc``): a velocity-tracking PD on the SFM velocity
  v_sfm = v + τ·a_sfm = v0·e + τ·Σf/m (the velocity the SFM relaxes toward), with gain m̄/τ, i.e. the desired
  world force is m̄·a_sfm: the robot obeys the SFM with its own inertia, limited by its torque bounds. The
  wrench (plus a yaw-rate damper) is mapped to wheel torques by the pseudo-inverse of B(φ) (Eq. 7) with
  wheel-friction compensation, as :func:`idc.controllers.goal_pd.goal_pd_torque` does; the action is the
  increment toward those torques.
* Point mass (velocity commands held for the decision period Δt_A = 0.4 s, mode ``adm``): the SFM agent is
  integrated over Δt_A by semi-implicit Euler at ``h`` = 0.02 s (pedestrians extrapolated at their current
  velocities, walls static), and the command is its mean velocity over the interval, so the point mass ends
  the decision where the virtual pedestrian would.

Written by hand: the crowd's force kernel is specialised to walker–walker pairs (complex arrays with
precomputed per-pair constants); this is the same law for one agent per env with the robot's radius.
All arrays are float64, batch axis first; SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idc.sim import fmwr


@dataclass(frozen=True)
class SFRobotParams:
    """Social force parameters for the robot (HFV 2000 defaults as in the crowd, MODEL.md §10.2)."""

    v0: float = 1.2  # desired speed [m/s] (the scripted goal-PD controller's v_pref, for a fair pairing)
    tau: float = 0.5  # relaxation time [s]
    mass: float = 80.0  # the SFM's agent mass: forces enter as f/m [kg]
    A: float = 2e3  # repulsion strength [N]
    B: float = 0.08  # repulsion range [m]
    k: float = 1.2e5  # body stiffness [kg/s²]
    kappa: float = 2.4e5  # sliding friction [kg/(m·s)]
    anisotropy: float = 0.5  # λ
    speed_factor: float = 1.3  # ‖v_sfm‖ ≤ speed_factor·v0
    kp: float = 2.0  # arrival: desired speed min(v0, kp·distance to goal) [1/s]
    route_margin: float = 0.3  # waypoint routing clearance beyond r_R [m]
    k_omega: float = 5.0  # FMWR yaw-rate damping gain [1/s]
    h: float = 0.02  # point-mass rollout step [s]
    a_max: float = float("inf")  # FMWR: cap on the commanded acceleration |F|/m̄ [m/s²] (smoothness)
    wall_guard: float = 0.0  # FMWR: within this clearance [m] of a wall, the tracked velocity loses its
    #                          component into the wall, scaled so it can stop in time (a_max): no wall contact
    lookahead: float = 0.0  # FMWR: repel from the pedestrians' positions this many seconds ahead (constant
    #                         velocity), an anticipating robot; 0 = their current positions (the SFM)


def params_from_dict(d: dict | None) -> SFRobotParams:
    """:class:`SFRobotParams` with the fields in ``d`` replaced; unknown keys raise ``KeyError``."""
    names = set(SFRobotParams.__dataclass_fields__)
    d = dict(d or {})
    bad = sorted(set(d) - names)
    if bad:
        raise KeyError(f"unknown social-force robot parameter(s) {bad}; valid: {sorted(names)}")
    return SFRobotParams(**{k: float(v) for k, v in d.items()})


def sfm_acceleration(p: SFRobotParams, pos, vel, target, goal, ped_pos, ped_vel, ped_mask, scene,
                     r_robot: float, r_ped: float) -> np.ndarray:
    """SFM acceleration a_sfm (B, 2) [m/s²] of robots at ``pos`` with velocity ``vel`` (B, 2).

    Args:
        target: (B, 2) the point the robot heads for (goal or waypoint); goal: (B, 2) its goal (arrival).
        ped_pos, ped_vel: (B, N, 2); ped_mask: (B, N) bool (absent pedestrians exert nothing).
        scene: :class:`idc.sim.scene.Scene` (walls). r_robot, r_ped: radii [m].
    """
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    to_t = target - pos
    dist_t = np.maximum(np.hypot(to_t[:, 0], to_t[:, 1]), 1e-9)
    e = to_t / dist_t[:, None]
    speed = np.minimum(p.v0, p.kp * np.hypot(*(goal - pos).T))
    acc = (speed[:, None] * e - vel) / p.tau
    inv_m = 1.0 / p.mass
    # pedestrians: n_ij points from pedestrian j to the robot
    dz = pos[:, None, :] - ped_pos  # (B, N, 2)
    d = np.maximum(np.hypot(dz[..., 0], dz[..., 1]), 1e-9)
    n = dz / d[..., None]
    s = (r_robot + r_ped) - d
    cos_phi = -(n[..., 0] * e[:, None, 0] + n[..., 1] * e[:, None, 1])
    lam = p.anisotropy
    w = lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi)
    g = np.maximum(s, 0.0)
    t = np.stack([-n[..., 1], n[..., 0]], axis=-1)  # left normal of n_ij
    dvt = ((ped_vel - vel[:, None, :]) * t).sum(-1)
    f = ((p.A * np.exp(s / p.B) * w + p.k * g)[..., None] * n + (p.kappa * g * dvt)[..., None] * t)
    f = np.where(np.asarray(ped_mask, bool)[..., None], f, 0.0)
    acc += inv_m * f.sum(axis=1)
    # walls: the closest point of each wall segment, half-open [a, b) so a shared vertex repels once
    zc = pos[:, 0] + 1j * pos[:, 1]
    dw, tw = scene.wall_offsets(zc)  # (B, S) complex offsets wall → robot, segment parameter
    dw = np.where(tw < 1.0, dw, 1e6)
    dW = np.maximum(np.abs(dw), 1e-9)
    nW = dw / dW
    sW = r_robot - dW
    gW = np.maximum(sW, 0.0)
    tW = 1j * nW
    vz = vel[:, 0] + 1j * vel[:, 1]
    v_t = (vz[:, None] * tW.conj()).real
    fW = (p.A * np.exp(sW / p.B) + p.k * gW) * nW - p.kappa * gW * v_t * tW
    fz = fW.sum(axis=1)
    acc += inv_m * np.stack([fz.real, fz.imag], axis=1)
    return acc


def _cap(v: np.ndarray, vmax: float) -> np.ndarray:
    sp = np.hypot(v[:, 0], v[:, 1])
    return v * np.minimum(1.0, vmax / np.maximum(sp, 1e-12))[:, None]


def _target(p: SFRobotParams, sim, pos: np.ndarray) -> np.ndarray:
    return sim.scene.route(pos, sim.goal, clearance=sim.robot.radius + p.route_margin)


def _guard_walls(scene, pos, v, radius: float, guard: float, a_max: float) -> np.ndarray:
    """``v`` (B, 2) with its component into every wall within clearance ``guard`` limited to what can still be
    stopped before contact: v_n <= sqrt(2 a (clearance − 5 cm)), a = 0.4 min(a_max, 2 m/s²)."""
    dw, tw = scene.wall_offsets(pos[:, 0] + 1j * pos[:, 1])
    dw = np.where(tw < 1.0, dw, 1e6)  # half-open segments, as the SFM's wall term
    d = np.abs(dw)
    clear = d - radius
    n = dw / np.maximum(d, 1e-9)  # unit normal wall -> robot
    vz = v[:, 0] + 1j * v[:, 1]
    into = -(vz[:, None] * n.conj()).real  # speed toward each wall (> 0: approaching)
    a = 0.4 * min(a_max, 2.0)  # a margin: the force also serves the goal and the pedestrians, and ramps
    allowed = np.sqrt(2.0 * a * np.maximum(clear - 0.05, 0.0))
    excess = np.where(clear < guard, np.maximum(into - allowed, 0.0), 0.0)
    vz = vz + (excess * n).sum(axis=1)  # push the excess back out along each wall's normal
    return np.stack([vz.real, vz.imag], axis=1)


def wrench_to_torques(rob: fmwr.FMWRParams, phi, wrench) -> np.ndarray:
    """Least-norm wheel torques (B, 4) giving the world wrench (B, 3): τ = B(φ)⁺ w = (J_b⁺)ᵀ R(φ)ᵀ w, since
    B(φ) = R(φ) J_bᵀ with R orthogonal (Eq. 7, §2.4): no per-env SVD."""
    return fmwr.world_to_body(phi, wrench) @ rob.J_b_pinv


def torque_increments(p: SFRobotParams, sim) -> np.ndarray:
    """(B, 4) torque increments in [-1, 1] that make the FMWR of ``sim`` (mode ``idc``) follow the SFM."""
    rob = sim.robot
    pos, vel = sim.q[:, :2], sim.qd[:, :2]
    ped_pos, ped_vel, mask = sim.pedestrians()
    if p.lookahead > 0:
        ped_pos = ped_pos + p.lookahead * ped_vel
    a = sfm_acceleration(p, pos, vel, _target(p, sim, pos), sim.goal, ped_pos, ped_vel, mask, sim.scene,
                         rob.radius, sim.s.r_ped)
    v_sfm = _cap(vel + p.tau * a, p.speed_factor * p.v0)  # the SFM velocity to track
    if p.wall_guard > 0:
        v_sfm = _guard_walls(sim.scene, pos, v_sfm, rob.radius, p.wall_guard, p.a_max)
    F = rob.m_bar / p.tau * (v_sfm - vel)
    if np.isfinite(p.a_max):  # a smoother robot: the commanded acceleration never exceeds a_max
        F = _cap(F, rob.m_bar * p.a_max)
    Mz = -p.k_omega * rob.I_bar * sim.qd[:, 2]
    wrench = np.concatenate([F, Mz[:, None]], axis=1)
    tau_des = wrench_to_torques(rob, sim.q[:, 2], wrench)
    tau_des = tau_des + fmwr.wheel_friction(rob, fmwr.wheel_speeds(rob, sim.q[:, 2], sim.qd))
    return np.clip((tau_des - sim.tau) / (rob.dtau_max * sim.s.torque_step), -1.0, 1.0)


def velocity_commands(p: SFRobotParams, sim) -> np.ndarray:
    """(B, 2) velocity commands in [-1, 1] (÷ v_max) for the point mass of ``sim`` (mode ``adm``)."""
    pos0 = sim.q[:, :2].copy()
    pos, vel = pos0.copy(), sim.qd[:, :2].copy()
    ped_pos, ped_vel, mask = sim.pedestrians()
    horizon = sim.s.decision_dt
    n_sub = max(1, round(horizon / p.h))
    h = horizon / n_sub
    vmax = p.speed_factor * p.v0
    for k in range(n_sub):
        a = sfm_acceleration(p, pos, vel, _target(p, sim, pos), sim.goal, ped_pos + ped_vel * (k * h),
                             ped_vel, mask, sim.scene, sim.robot.radius, sim.s.r_ped)
        vel = _cap(vel + a * h, vmax)
        pos = pos + vel * h
    v_mean = (pos - pos0) / horizon
    return np.clip(v_mean / sim.pm.v_max, -1.0, 1.0)
