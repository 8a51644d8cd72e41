"""An oracle that knows the crowd's future: which blind and replay episodes can be solved at all.

In the ``blind`` and ``replay`` conditions the pedestrians ignore the robot, so their whole future is fixed
by the episode (:func:`idc.eval.fairness.crowd_future` steps the same crowd the policies face). A planner
that knows it gives a bound on what any policy can reach.

The planner is a kinodynamic beam search in space-time for a disc of the robot's radius:

* state (p, v) at the decision times t = k·Δt (``dt`` 0.2 s); an action is a constant acceleration for Δt
  from the set {0, full stop} ∪ {a·(cos θ, sin θ): a ∈ {a_max, a_max/2}, ``headings`` angles θ}, after which
  |v| ≤ ``v_max`` (1.5 m/s, the robot's speed limit) is enforced by scaling v (the realised constant
  acceleration never exceeds a_max: scaling only shortens Δv). ``a_max`` defaults to the FMWR's: the
  largest acceleration its torque bound τ_max gives in every direction, min_θ max_τ (B(φ)τ)·e_θ / m̄
  (:func:`fmwr_accel_limit`, 2.05 m/s² for the shipped robot).
* each motion is checked at every crowd update (Δt_p = 0.05 s) inside it: centre distance to every active
  pedestrian > r_R + r_P + ``margin``, the disc inside the walkable region (scene.contains with margin r_R).
  The goal is reached when ‖p − goal‖ ≤ goal_eps (0.3 m) at one of those instants, before the time-out.
* after each expansion the states are deduplicated on a grid (``cell`` m × ``vcell`` m/s) and the ``beam``
  states with the least remaining route length (straight to the goal, or via scene 1's corner waypoint
  while the straight path is blocked) are kept.

A plan found is a proof that the episode is solvable (by a robot with these limits, up to the 0.05 s
collision-check sampling); no plan found means the search found none — the beam search is not complete,
so "oracle cannot solve" is an upper bound on the unsolvable episodes, and the oracle's completion a lower
bound on the solvable fraction. Tests build a wall of people it must wait for and a gap it must use.
:mod:`idc.eval.oracle` runs the planner on the episodes of an evaluation cell.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit


@dataclass(frozen=True)
class OracleParams:
    v_max: float = 1.5  # speed limit [m/s]
    a_max: float | None = None  # acceleration limit [m/s²]; None: fmwr_accel_limit of the robot
    dt: float = 0.2  # decision period [s]
    headings: int = 12
    beam: int = 1500
    cell: float = 0.2  # position grid of the deduplication [m]
    vcell: float = 0.75  # velocity grid of the deduplication [m/s]
    margin: float = 0.0  # extra clearance to pedestrians [m]


def params_from_dict(d: dict | None, robot=None) -> OracleParams:
    from idc.errors import ConfigError

    d = dict(d or {})
    names = {f.name for f in fields(OracleParams)}
    bad = sorted(set(d) - names)
    if bad:
        raise ConfigError(f"eval.oracle_params: unknown parameter(s) {bad}; valid: {sorted(names)}")
    p = OracleParams(**{k: (int(v) if k in ("headings", "beam") else float(v)) for k, v in d.items()})
    if p.a_max is None and robot is not None:
        p = replace(p, a_max=fmwr_accel_limit(robot))
    return p


def fmwr_accel_limit(robot) -> float:
    """min over directions θ of the largest world acceleration (B(φ)τ)·e_θ / m̄ with |τ_i| ≤ τ_max [m/s²]."""
    from idc.sim import fmwr

    cols = np.stack([fmwr.world_force(robot, np.zeros(1), np.eye(4)[i][None])[0, :2] for i in range(4)])
    best = np.inf
    for th in np.linspace(0.0, 2 * np.pi, 361):
        d = np.array([np.cos(th), np.sin(th)])
        best = min(best, robot.tau_max * np.abs(cols @ d).sum() / robot.m_bar)
    return float(best)


def _actions(p: OracleParams) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, p.headings, endpoint=False)
    ring = np.stack([np.cos(th), np.sin(th)], axis=1)
    return np.vstack([np.zeros((1, 2)), p.a_max * ring, 0.5 * p.a_max * ring])


def _route_length(scene, pos: np.ndarray, goal: np.ndarray, clearance: float) -> np.ndarray:
    if len(scene.waypoints) == 0:
        return np.hypot(*(goal - pos).T)
    tgt = scene.route(pos, np.broadcast_to(goal, pos.shape), clearance)
    return np.hypot(*(tgt - pos).T) + np.hypot(*(goal - tgt).T)


@njit(cache=True)
def _expand(P, V, V1, dt, sub, h, ped_pos, ped_act, k0, contact, walls, r_robot, goal, goal_eps):
    """Check the motions of states (P, V) to V1 (M, K, 2) at the sub-steps j·h, j = 1..sub: returns alive
    (M, K) and the first sub-step index at which a motion reaches the goal (0: none), per motion."""
    M, K = V1.shape[0], V1.shape[1]
    T, n = ped_pos.shape[0], ped_pos.shape[1]
    S = walls.shape[0]
    alive = np.ones((M, K), dtype=np.bool_)
    arrive = np.zeros((M, K), dtype=np.int64)
    c2 = contact * contact
    r2 = r_robot * r_robot
    for m in range(M):
        for a in range(K):
            ax = (V1[m, a, 0] - V[m, 0]) / dt
            ay = (V1[m, a, 1] - V[m, 1]) / dt
            for j in range(1, sub + 1):
                t = j * h
                x = P[m, 0] + V[m, 0] * t + 0.5 * ax * t * t
                y = P[m, 1] + V[m, 1] * t + 0.5 * ay * t * t
                # inside the walkable region: crossing number over every wall, and >= r_robot from each
                inside = False
                ok = True
                for w in range(S):
                    x0, y0, x1, y1 = walls[w, 0, 0], walls[w, 0, 1], walls[w, 1, 0], walls[w, 1, 1]
                    if (y0 > y) != (y1 > y):
                        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
                        if x < xc:
                            inside = not inside
                    dx, dy = x1 - x0, y1 - y0
                    ll = dx * dx + dy * dy
                    s = ((x - x0) * dx + (y - y0) * dy) / ll if ll > 0 else 0.0
                    s = min(max(s, 0.0), 1.0)
                    ex, ey = x - x0 - s * dx, y - y0 - s * dy
                    if ex * ex + ey * ey < r2:
                        ok = False
                if not (inside and ok):
                    alive[m, a] = False
                    break
                idx = min(k0 + j, T - 1)
                for i in range(n):
                    if ped_act[idx, i]:
                        ex, ey = x - ped_pos[idx, i, 0], y - ped_pos[idx, i, 1]
                        if ex * ex + ey * ey <= c2:
                            ok = False
                            break
                if not ok:
                    alive[m, a] = False
                    break
                if arrive[m, a] == 0:
                    gx, gy = x - goal[0], y - goal[1]
                    if gx * gx + gy * gy <= goal_eps * goal_eps:
                        arrive[m, a] = j
    return alive, arrive


def plan(scene, start, goal, ped_pos: np.ndarray, ped_active: np.ndarray, ped_dt: float, t_max: float,
         r_robot: float, r_ped: float, goal_eps: float, p: OracleParams, v0=None) -> float:
    """Arrival time [s] of the best plan found from ``start`` (at rest, or ``v0``) to ``goal`` among the
    pedestrians ``ped_pos`` (T, n, 2) / ``ped_active`` (T, n) sampled every ``ped_dt``, or NaN if none."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    sub = max(1, round(p.dt / ped_dt))
    dt = sub * ped_dt
    acc = _actions(p)
    walls = np.ascontiguousarray(np.asarray(scene.walls, float))
    ped_pos = np.ascontiguousarray(ped_pos, dtype=np.float64)
    ped_active = np.ascontiguousarray(ped_active, dtype=np.bool_)
    P = start[None].copy()
    V = (np.zeros((1, 2)) if v0 is None else np.asarray(v0, float).reshape(1, 2))
    contact = r_robot + r_ped + p.margin
    clearance = r_robot + 0.3
    k_max = int(np.floor(t_max / dt + 1e-9))
    if np.hypot(*(start - goal)) <= goal_eps:
        return 0.0
    for k in range(k_max + 1):
        M = P.shape[0]
        speed = np.hypot(V[:, 0], V[:, 1])
        stop = -V / np.maximum(speed, 1e-12)[:, None] * np.minimum(p.a_max, speed / dt)[:, None]
        A = np.concatenate([np.broadcast_to(acc, (M,) + acc.shape), stop[:, None]], axis=1)  # (M, K, 2)
        V1 = V[:, None] + A * dt
        s = np.hypot(V1[..., 0], V1[..., 1])
        V1 = V1 * np.minimum(1.0, p.v_max / np.maximum(s, 1e-12))[..., None]  # |V1 − V| only shrinks
        alive, arrive = _expand(P, V, V1, dt, sub, ped_dt, ped_pos, ped_active, k * sub, contact, walls,
                                r_robot, goal, goal_eps)
        hit = arrive[alive]
        if hit.size and hit.max() > 0:
            t = k * dt + hit[hit > 0].min() * ped_dt
            return float(t) if t <= t_max + 1e-9 else float("nan")
        if not alive.any():
            return float("nan")
        Pn = (P[:, None] + 0.5 * (V[:, None] + V1) * dt)[alive]
        Vn = V1[alive]
        cell = np.floor(Pn / p.cell).astype(np.int64)
        vc = np.floor(Vn / p.vcell).astype(np.int64)
        key = ((cell[:, 0] * 100003 + cell[:, 1]) * 1009 + vc[:, 0]) * 1009 + vc[:, 1]
        _, first = np.unique(key, return_index=True)
        Pn, Vn = Pn[first], Vn[first]
        if Pn.shape[0] > p.beam:
            hval = _route_length(scene, Pn, goal, clearance)
            keep = np.argpartition(hval, p.beam)[: p.beam]
            keep.sort()
            Pn, Vn = Pn[keep], Vn[keep]
        P, V = Pn, Vn
    return float("nan")

