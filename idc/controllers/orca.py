"""ORCA, optimal reciprocal collision avoidance (van den Berg, Guy, Lin, Manocha 2011), as a scripted policy.

No RVO2 binding installs here, so this is the algorithm of RVO2's ``Agent::computeNewVelocity`` written
out for one agent: every neighbour j within ``neighbor_dist`` gives the half-plane

    ORCA_j = { v : (v − (v_A + ρ·u)) · n ≥ 0 },

where u is the smallest change of the relative velocity v_A − v_j that leaves the truncated velocity
obstacle VO^τ (a cone of apex 0 and legs tangent to the disc of radius r_A + r_j around p_j − p_A, cut by
the disc of radius (r_A + r_j)/τ), n its outward normal and ρ the agent's share of the avoidance (½:
reciprocal, as in RVO2; 1: the agent takes it all). Already overlapping, the cut-off uses the time step
instead of τ. The new velocity is the one closest to the preferred velocity inside all half-planes and the
speed disc |v| ≤ v_max (RVO2's incremental 2-D linear program ``linearProgram2``); when they have no common
point, the velocity that least violates the agents' half-planes (``linearProgram3``), keeping the walls'.

Walls: a wall segment at distance d along the unit normal n̂ (towards the wall) gives the hard half-plane
n̂·v ≤ (d − r_A)/τ_obst: the segment lies beyond the line through its closest point, so a velocity that
does not reach that line within τ_obst cannot reach the segment (conservative, exact for a straight wall).

Policies (:class:`idc.eval.policies.Orca`): the point mass commands the ORCA velocity directly; the FMWR
tracks it with the velocity-tracking torque controller :func:`velocity_torque` (world force
m̄·k_v·(v_ORCA − v), yaw damping, B(φ)⁺, wheel-friction compensation). The preferred velocity points at the
goal, or at scene 1's corner waypoint while the straight path is blocked, at speed min(v_pref, k_p·distance).

The linear programs are scalar loops over a handful of lines, compiled with numba (``cache=True``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numba import njit

EPS = 1e-5


@dataclass(frozen=True)
class OrcaParams:
    time_horizon: float = 3.0  # τ for pedestrians [s]
    time_horizon_obst: float = 1.0  # τ_obst for walls [s]
    neighbor_dist: float = 6.0  # neighbours farther than this are ignored [m]
    max_neighbors: int = 10
    safety: float = 0.05  # added to the robot's radius [m]
    responsibility: float = 0.5  # ρ: ½ reciprocal (RVO2), 1 when the others are assumed not to avoid
    v_pref: float = 1.2  # preferred speed [m/s]
    kp: float = 2.0  # arrival: preferred speed min(v_pref, kp·distance to goal)
    kv: float = 4.0  # FMWR velocity-tracking gain [1/s]
    k_omega: float = 5.0  # FMWR yaw-rate damping [1/s]
    time_step: float = 0.1  # cut-off when already overlapping [s]
    route_margin: float = 0.3  # corner-waypoint routing clearance beyond r_R [m]


def params_from_dict(d: dict | None) -> OrcaParams:
    from idc.errors import ConfigError

    d = dict(d or {})
    names = {f.name for f in fields(OrcaParams)}
    bad = sorted(set(d) - names)
    if bad:
        raise ConfigError(f"eval.orca: unknown ORCA parameter(s) {bad}; valid: {sorted(names)}")
    return OrcaParams(**{k: (int(v) if k == "max_neighbors" else float(v)) for k, v in d.items()})


# ------------------------------------------------------------------------------------------ linear programs
@njit(cache=True)
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True)
def _lp1(lines, no, radius, opt, direction_opt, result):
    px, py, dx, dy = lines[no, 0], lines[no, 1], lines[no, 2], lines[no, 3]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return False
    sq = np.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for i in range(no):
        denom = _det(dx, dy, lines[i, 2], lines[i, 3])
        numer = _det(lines[i, 2], lines[i, 3], px - lines[i, 0], py - lines[i, 1])
        if abs(denom) <= EPS:
            if numer < 0.0:
                return False
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False
    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = dx * (opt[0] - px) + dy * (opt[1] - py)
        t = min(max(t, t_left), t_right)
    result[0], result[1] = px + t * dx, py + t * dy
    return True


@njit(cache=True)
def _lp2(lines, n, radius, opt, direction_opt, result):
    if direction_opt:
        result[0], result[1] = opt[0] * radius, opt[1] * radius
    elif opt[0] * opt[0] + opt[1] * opt[1] > radius * radius:
        s = radius / np.sqrt(opt[0] * opt[0] + opt[1] * opt[1])
        result[0], result[1] = opt[0] * s, opt[1] * s
    else:
        result[0], result[1] = opt[0], opt[1]
    tmp = np.empty(2)
    for i in range(n):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - result[0], lines[i, 1] - result[1]) > 0.0:
            tmp[0], tmp[1] = result[0], result[1]
            if not _lp1(lines, i, radius, opt, direction_opt, result):
                result[0], result[1] = tmp[0], tmp[1]
                return i
    return n


@njit(cache=True)
def _lp3(lines, n, n_obst, begin, radius, result):
    distance = 0.0
    proj = np.empty((n, 4))
    opt = np.empty(2)
    tmp = np.empty(2)
    for i in range(begin, n):
        if _det(lines[i, 2], lines[i, 3], lines[i, 0] - result[0], lines[i, 1] - result[1]) > distance:
            m = 0
            for j in range(n_obst):
                proj[m] = lines[j]
                m += 1
            for j in range(n_obst, i):
                det = _det(lines[i, 2], lines[i, 3], lines[j, 2], lines[j, 3])
                if abs(det) <= EPS:
                    if lines[i, 2] * lines[j, 2] + lines[i, 3] * lines[j, 3] > 0.0:
                        continue
                    px = 0.5 * (lines[i, 0] + lines[j, 0])
                    py = 0.5 * (lines[i, 1] + lines[j, 1])
                else:
                    s = _det(lines[j, 2], lines[j, 3], lines[i, 0] - lines[j, 0], lines[i, 1] - lines[j, 1]) / det
                    px = lines[i, 0] + s * lines[i, 2]
                    py = lines[i, 1] + s * lines[i, 3]
                dx, dy = lines[j, 2] - lines[i, 2], lines[j, 3] - lines[i, 3]
                ln = np.sqrt(dx * dx + dy * dy)
                if ln < EPS:
                    continue
                proj[m, 0], proj[m, 1], proj[m, 2], proj[m, 3] = px, py, dx / ln, dy / ln
                m += 1
            tmp[0], tmp[1] = result[0], result[1]
            opt[0], opt[1] = -lines[i, 3], lines[i, 2]
            if _lp2(proj, m, radius, opt, True, result) < m:
                result[0], result[1] = tmp[0], tmp[1]
            distance = _det(lines[i, 2], lines[i, 3], lines[i, 0] - result[0], lines[i, 1] - result[1])


@njit(cache=True)
def _solve(lines, n, n_obst, v_max, pref):
    result = np.empty(2)
    fail = _lp2(lines, n, v_max, pref, False, result)
    if fail < n:
        _lp3(lines, n, n_obst, fail, v_max, result)
    return result


# ------------------------------------------------------------------------------------------ half-planes
@njit(cache=True)
def _agent_lines(pos, vel, radius, o_pos, o_vel, o_rad, o_share, tau, time_step, lines, start):
    """ORCA lines (point x, y, direction x, y; the allowed side is to the left) for every neighbour."""
    inv_tau = 1.0 / tau
    k = start
    for j in range(o_pos.shape[0]):
        rpx, rpy = o_pos[j, 0] - pos[0], o_pos[j, 1] - pos[1]
        rvx, rvy = vel[0] - o_vel[j, 0], vel[1] - o_vel[j, 1]
        dist_sq = rpx * rpx + rpy * rpy
        r = radius + o_rad[j]
        r_sq = r * r
        if dist_sq > r_sq:
            wx, wy = rvx - inv_tau * rpx, rvy - inv_tau * rpy
            w_sq = wx * wx + wy * wy
            dot1 = wx * rpx + wy * rpy
            if dot1 < 0.0 and dot1 * dot1 > r_sq * w_sq:
                wl = np.sqrt(w_sq)
                ux, uy = wx / wl, wy / wl
                dx, dy = uy, -ux
                ux, uy = (r * inv_tau - wl) * ux, (r * inv_tau - wl) * uy
            else:
                leg = np.sqrt(dist_sq - r_sq)
                if _det(rpx, rpy, wx, wy) > 0.0:
                    dx = (rpx * leg - rpy * r) / dist_sq
                    dy = (rpx * r + rpy * leg) / dist_sq
                else:
                    dx = -(rpx * leg + rpy * r) / dist_sq
                    dy = -(-rpx * r + rpy * leg) / dist_sq
                dot2 = rvx * dx + rvy * dy
                ux, uy = dot2 * dx - rvx, dot2 * dy - rvy
        else:
            inv_ts = 1.0 / time_step
            wx, wy = rvx - inv_ts * rpx, rvy - inv_ts * rpy
            wl = np.sqrt(wx * wx + wy * wy)
            if wl < 1e-12:
                wx, wy, wl = -rpx + 1e-9, -rpy, np.sqrt(rpx * rpx + rpy * rpy) + 1e-9
            ux, uy = wx / wl, wy / wl
            dx, dy = uy, -ux
            ux, uy = (r * inv_ts - wl) * ux, (r * inv_ts - wl) * uy
        lines[k, 0] = vel[0] + o_share[j] * ux
        lines[k, 1] = vel[1] + o_share[j] * uy
        lines[k, 2], lines[k, 3] = dx, dy
        k += 1
    return k


def wall_lines(pos: np.ndarray, radius: float, walls: np.ndarray, tau_obst: float, reach: float) -> np.ndarray:
    """Hard half-planes n̂·v ≤ (d − r)/τ_obst of the wall segments (S, 2, 2) within ``reach`` of ``pos``."""
    a, b = walls[:, 0], walls[:, 1]
    ab = b - a
    s = np.clip(((pos - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    c = a + s[:, None] * ab
    dvec = c - pos
    d = np.hypot(dvec[:, 0], dvec[:, 1])
    keep = (d < reach) & (d > 1e-9)
    n = dvec[keep] / d[keep, None]
    lim = (d[keep] - radius) / tau_obst
    # the allowed side n·v <= lim is the left of the direction (-n_y, n_x), through the point n·lim
    return np.column_stack([n * lim[:, None], -n[:, 1], n[:, 0]])


def orca_velocity(pos, vel, radius: float, pref, v_max: float, o_pos, o_vel, o_rad, share, walls=None,
                  tau: float = 3.0, tau_obst: float = 1.0, time_step: float = 0.1) -> np.ndarray:
    """The ORCA velocity (2,) of one agent at ``pos`` with velocity ``vel`` among neighbours (m, 2) of radii
    ``o_rad`` (m,), each avoided with the share ``share`` (scalar or (m,)) of the reciprocal effort, and the
    wall segments ``walls`` (S, 2, 2)."""
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    o_pos = np.asarray(o_pos, float).reshape(-1, 2)
    o_vel = np.asarray(o_vel, float).reshape(-1, 2)
    o_rad = np.broadcast_to(np.asarray(o_rad, float), (o_pos.shape[0],)).copy()
    sh = np.broadcast_to(np.asarray(share, float), (o_pos.shape[0],)).copy()
    obst = (np.zeros((0, 4)) if walls is None or len(walls) == 0 else
            wall_lines(pos, radius, np.asarray(walls, float), tau_obst, reach=v_max * tau_obst + radius + 0.5))
    lines = np.empty((obst.shape[0] + o_pos.shape[0], 4))
    lines[: obst.shape[0]] = obst
    n = _agent_lines(pos, vel, radius, o_pos, o_vel, o_rad, sh, tau, time_step, lines, obst.shape[0])
    return _solve(lines, n, obst.shape[0], float(v_max), np.asarray(pref, float))


def step_agents(pos, vel, radii, goals, v_max: float, dt: float, v_pref: float = 1.0, tau: float = 3.0,
                walls=None, static=None):
    """One ORCA step of a group of agents that all run ORCA (RVO2's simulator step, for tests and examples):
    returns the new (positions, velocities). ``static`` (m, 3) rows (x, y, radius) are fixed obstacles that
    the agents avoid alone (share 1)."""
    pos, vel = np.asarray(pos, float), np.asarray(vel, float)
    N = pos.shape[0]
    new_v = np.empty_like(vel)
    for i in range(N):
        d = np.asarray(goals[i], float) - pos[i]
        dist = float(np.hypot(*d))
        pref = d / max(dist, 1e-9) * min(v_pref, dist / dt)
        others = [j for j in range(N) if j != i]
        o_pos, o_vel, o_rad = pos[others], vel[others], np.asarray(radii, float)[others]
        share = np.full(len(others), 0.5)
        if static is not None and len(static):
            st = np.asarray(static, float)
            o_pos = np.vstack([o_pos, st[:, :2]])
            o_vel = np.vstack([o_vel, np.zeros((len(st), 2))])
            o_rad = np.r_[o_rad, st[:, 2]]
            share = np.r_[share, np.ones(len(st))]
        new_v[i] = orca_velocity(pos[i], vel[i], float(radii[i]), pref, v_max, o_pos, o_vel, o_rad, share,
                                 walls, tau=tau, time_step=dt)
    return pos + new_v * dt, new_v


# ------------------------------------------------------------------------------------------ the robot
def desired_velocities(p: OrcaParams, sim) -> np.ndarray:
    """(B, 2) ORCA velocities for the robots of ``sim`` (a NavSim or a one-env view) among its pedestrians."""
    pos, vel = sim.q[:, :2], sim.qd[:, :2]
    target = sim.scene.route(pos, sim.goal, clearance=sim.robot.radius + p.route_margin)
    d = target - pos
    dist = np.hypot(d[:, 0], d[:, 1])
    speed = np.minimum(p.v_pref, p.kp * np.hypot(*(sim.goal - pos).T))
    pref = d / np.maximum(dist, 1e-9)[:, None] * speed[:, None]
    ped_pos, ped_vel, mask = sim.pedestrians()
    walls = np.asarray(sim.scene.walls, float)
    r = sim.robot.radius + p.safety
    v_max = float(sim.pm.v_max)
    out = np.zeros_like(pref)
    for i in range(pos.shape[0]):
        dd = np.hypot(*(ped_pos[i] - pos[i]).T)
        sel = np.flatnonzero(mask[i] & (dd < p.neighbor_dist))
        sel = sel[np.argsort(dd[sel])][: p.max_neighbors]
        out[i] = orca_velocity(pos[i], vel[i], r, pref[i], v_max, ped_pos[i, sel], ped_vel[i, sel],
                               sim.s.r_ped, p.responsibility, walls, p.time_horizon, p.time_horizon_obst,
                               p.time_step)
    return out


def velocity_torque(sim, v_des: np.ndarray, kv: float, k_omega: float) -> np.ndarray:
    """(B, 4) torque increments in [-1, 1] that make the FMWR of ``sim`` track the world velocity ``v_des``:
    world force m̄·kv·(v_des − v), yaw-rate damping, least-norm wheel torques B(φ)⁺ (Eq. 7) plus the wheel
    friction, and the increment toward them (the controller of idc.controllers.goal_pd.goal_pd_torque with the
    ORCA velocity as its set point)."""
    from idc.sim import fmwr

    rob = sim.robot
    q, qd = sim.q, sim.qd
    F = rob.m_bar * kv * (v_des - qd[:, :2])
    Mz = -k_omega * rob.I_bar * qd[:, 2]
    wrench = np.concatenate([F, Mz[:, None]], axis=1)
    tau_des = fmwr.world_to_body(q[:, 2], wrench) @ rob.J_b_pinv
    tau_des = tau_des + fmwr.wheel_friction(rob, fmwr.wheel_speeds(rob, q[:, 2], qd))
    return np.clip((tau_des - sim.tau) / (rob.dtau_max * sim.s.torque_step), -1.0, 1.0)
