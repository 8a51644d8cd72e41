"""Reward terms of IDC-SRAN as small, pure, batched numpy functions (MODEL.md §6–§7).

Every term is a function of arrays with a leading batch axis B and returns a float64 array of shape (B,)
(R_f and R_o loop over the rows in compiled code, :func:`_force_rows`, :func:`_avoidance_rows`).
Weights are plain floats (:class:`RewardWeights`); nothing here reads a config. The env computes each raw
term, hands them to :func:`combine` by name, and logs both the raw and the weighted values
(``reward/<term>``), as ARCHITECTURE.md asks.

The terms the simulator computes are a registry (end of this module): each is a function of one decision's
:class:`StepBatch` registered with :func:`reward_term` under its name and weight field. **Adding a term** is
that function here plus its weight entry in the reward config (a field ``c_<x>: float = 0.0`` of
``RewardConfig`` in ``idc/config.py``, overridable as ``reward.c_<x>=...``): :func:`idc.params.reward_weights`
reads it, every simulator (RL training, the IRL loop's forward RL, evaluation) computes, weights and reports
it, and the IRL learner gives it weight 0 unless it is registered with ``learner=True``.

All vectors are in the inertial (world) frame, SI units (m, m/s, N, N·m). ``boundary`` is the 4-vector of
state items 5–8, ``[d_+X, d_-X, d_+Y, d_-Y]``: the distances (m) from the robot centre to the first
impermeable boundary along each axis direction (MODEL.md §5.1).

Sign conventions (chosen here and used by the env):

* Raw terms are dimensionless and bounded; every weight is **non-negative**, so the sign lives in the term.
* ``force`` R_f ∈ [−1, 1] (Eq. 18): +1 when the driving force points at the goal, −1 when it points away.
* ``avoidance`` R_o ∈ [−(K+1), K+1] (Eqs. 19–21): negative when the force accelerates the robot toward an
  approaching obstacle, positive when it brakes. It is a sum over the K pedestrian slots and the two walls
  (one per axis; each wall contributes at most ½, see :func:`avoidance_reward`).
* ``yaw`` R_ψ ∈ [−1, 0], ``squeeze`` R_sq ∈ [−1, 0] (§7.5), ``discomfort`` ∈ [−K, 0] (§7.4, optional).
* ``time_cost`` R_t = −Δt_decision (s) per decision (optional, not in the paper): c_time is a cost per second.
* ``collision`` R_coll = −1 on collision, else 0 (Eq. 22); ``completion`` R_com = +1 on reaching the goal
  without colliding, else 0 (Eq. 23). With c_coll = c_com = 10 they contribute −10 / +10.
* ``social`` is the learned R_θ ∈ [−1, 0] (§7.6, A21), computed by the env from the IRL network; here it
  is just another named term, usually passed with the per-term scale Δt_c/Δt_E (:func:`social_scale`).

Total reward (Eqs. 24–25): R = Σ_name weight[name] · scale[name] · term[name].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numba import njit

__all__ = [
    "EXPERT_DT",
    "TERM_WEIGHT_FIELDS",
    "RewardTerm",
    "RewardWeights",
    "StepBatch",
    "avoidance_reward",
    "collision",
    "collision_reward",
    "combine",
    "comfort_penalty",
    "completion_reward",
    "discomfort_penalty",
    "distance_weight",
    "evaluate_terms",
    "force_reward",
    "goal_reached",
    "nearest4",
    "reward_term",
    "reward_terms",
    "social_scale",
    "squeeze_penalty",
    "time_penalty",
    "unregister_reward_term",
    "yaw_penalty",
]

#: Default reference force of the magnitude-scaled R_o variant, F_ref = 4 τ_max / r (τ_max = 2 N·m,
#: r = 0.075 m from MODEL.md §3.7), in N.
F_REF_DEFAULT = 4.0 * 2.0 / 0.075


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors and norms of ``v`` (..., 2), overflow-safe; the unit vector of 0 is 0.

    A vector with an infinite component (e.g. from an overflowing p_g − p) keeps its direction of
    infinities and gets norm inf.
    """
    inf = np.isinf(v)
    inf_rows = inf.any(axis=-1, keepdims=True)
    v = np.where(inf_rows, np.where(inf, np.sign(v), 0.0), v)
    s = np.max(np.abs(v), axis=-1, keepdims=True)
    safe = np.where(s > 0, s, 1.0)
    w = v / safe  # components in [-1, 1]
    h = np.hypot(w[..., 0], w[..., 1])[..., None]  # in [1, √2] where s > 0
    u = np.where(s > 0, w / np.where(h > 0, h, 1.0), 0.0)
    with np.errstate(over="ignore"):
        norm = np.where(inf_rows, np.inf, s * h)[..., 0]
    return u, norm


def _sgn_eps(x: np.ndarray, eps: float) -> np.ndarray:
    """sgn(x) with a dead zone: 0 where |x| < eps (MODEL.md §7.2)."""
    return np.where(np.abs(x) >= eps, np.sign(x), 0.0)


# --------------------------------------------------------------------------------------------------------
# Driving-force-guided reward, Eqs. (16)-(18)
# --------------------------------------------------------------------------------------------------------


def force_reward(
    F,
    goal_vec,
    F_eps: float = 1.0,
    variant: str = "goal",
    vel=None,
    v_pref: float = 1.3,
) -> np.ndarray:
    """Driving-force-guided reward R_f (MODEL.md Eqs. 16–18, A13–A14).

    Args:
        F: (B, 2) world-frame tractive force (F_X, F_Y) = R₂(φ)·(F_x, F_y) of Eqs. 14–15, in N, computed from
            the post-action torque τ_{k+1} (A13).
        goal_vec: (B, 2) d = p_g − p, in m.
        F_eps: dead zone ε_F (N): R_f = 0 when ‖F‖ < F_eps.
        variant: ``"goal"`` (Eq. 18): cos θ between F and d. ``"velocity_error"`` (§6 variant, not in the
            paper): cos of the angle between F and e = v_pref·d̂ − v, which also rewards braking of off-goal
            velocity. At the goal (d = 0) d̂ = 0, so e = −v (brake to rest).
        vel: (B, 2) robot velocity (m/s); required for ``"velocity_error"``.
        v_pref: preferred speed (m/s) of the velocity-error variant.

    Returns:
        (B,) R_f ∈ [−1, 1]; 0 when ‖F‖ < F_eps or the reference direction is the zero vector.
    """
    if variant not in ("goal", "velocity_error"):
        raise ValueError(f"unknown force_reward variant {variant!r}; choose 'goal' or 'velocity_error'")
    if variant == "velocity_error" and vel is None:
        raise ValueError("force_reward(variant='velocity_error') needs vel")
    F, d = _f(F), _f(goal_vec)
    v = d if vel is None else _f(vel)
    F, d, v = np.broadcast_arrays(F, d, v)
    shape = F.shape[:-1]
    out = np.empty(int(np.prod(shape)))
    _force_rows(np.ascontiguousarray(F.reshape(-1, 2)), np.ascontiguousarray(d.reshape(-1, 2)),
                np.ascontiguousarray(v.reshape(-1, 2)), float(F_eps), variant == "velocity_error", float(v_pref), out)
    return out.reshape(shape)


@njit(cache=True)
def _unit_1(x, y):
    """:func:`_unit` of one vector: (ux, uy, norm)."""
    ix, iy = math.isinf(x), math.isinf(y)
    inf_row = ix or iy
    if inf_row:  # the direction of the infinities
        x = (1.0 if x > 0 else -1.0) if ix else 0.0
        y = (1.0 if y > 0 else -1.0) if iy else 0.0
    ax, ay = abs(x), abs(y)
    s = math.nan if (math.isnan(ax) or math.isnan(ay)) else max(ax, ay)
    if s > 0:
        wx, wy = x / s, y / s
        h = math.hypot(wx, wy)
        ux, uy, norm = wx / h, wy / h, s * h
    else:  # 0 (or NaN): the unit vector is 0
        ux, uy, norm = 0.0, 0.0, s * math.hypot(x, y)
    return ux, uy, (math.inf if inf_row else norm)


@njit(cache=True)
def _force_rows(F, d, vel, F_eps, velocity_error, v_pref, out):
    """R_f of :func:`force_reward` per row of F, d, vel (M, 2)."""
    for m in range(F.shape[0]):
        rx, ry = d[m, 0], d[m, 1]
        if velocity_error:
            hx, hy, _ = _unit_1(rx, ry)
            rx, ry = v_pref * hx - vel[m, 0], v_pref * hy - vel[m, 1]
        fx, fy, nF = _unit_1(F[m, 0], F[m, 1])
        ux, uy, nr = _unit_1(rx, ry)
        cos = min(max(fx * ux + fy * uy, -1.0), 1.0)
        out[m] = cos if (nF >= F_eps and nr > 0) else 0.0


# --------------------------------------------------------------------------------------------------------
# Collision-avoidance reward, Eqs. (19)-(21)
# --------------------------------------------------------------------------------------------------------


def distance_weight(d, d_act: float = 3.0, d_coll: float = 0.61) -> np.ndarray:
    """Linear hinge w(d) = clip((d_act − d)/(d_act − d_coll), 0, 1) of Eq. 21 (A18); d in m, any shape."""
    if not d_act > d_coll:
        raise ValueError(f"need d_act > d_coll, got d_act={d_act}, d_coll={d_coll}")
    with np.errstate(over="ignore", invalid="ignore"):
        return np.clip((d_act - _f(d)) / (d_act - d_coll), 0.0, 1.0)


def _axis_terms(F_axis, dv, active, F_eps, magnitude_scaled, F_ref):
    """−A·sgn_ε(F·Δv) per axis (Eqs. 19–20), sign-invariant form (A17), optionally × min(1, |F|/F_ref)."""
    r = -_sgn_eps(F_axis, F_eps) * np.sign(dv)
    if magnitude_scaled:
        r = r * np.minimum(1.0, np.abs(F_axis) / F_ref)
    return np.where(active, r, 0.0)


def avoidance_reward(
    pos,
    vel,
    F,
    ped_pos,
    ped_vel,
    ped_mask,
    boundary,
    d_act: float = 3.0,
    d_coll_ped: float = 0.61,
    d_coll_wall: float = 0.36,
    F_eps: float = 1.0,
    magnitude_scaled: bool = False,
    F_ref: float = F_REF_DEFAULT,
) -> np.ndarray:
    """Force-sign collision-avoidance reward R_o (MODEL.md Eqs. 19–21, §7.1–7.3, A15–A18).

    For each obstacle i with Δp = p − p_i and Δv = v − v_i:
    R_{o-x,i} = −A_i·sgn_ε(F_X)·sgn(Δv_x), R_{o-y,i} = −A_i·sgn_ε(F_Y)·sgn(Δv_y) (the sign-invariant form
    −sgn(F_X Δv_x) of A17: a force along the closing velocity gives −1, braking gives +1), and
    R_o = Σ_i w(d_i)·½(R_{o-x,i} + R_{o-y,i}).

    * Pedestrians: joint activation A_i = 1[Δv_xΔp_x < 0]·1[Δv_yΔp_y < 0] (§7.1), d_i = ‖Δp‖,
      w with d_coll = d_coll_ped.
    * Walls (A16): per axis, only the nearest wall in the direction of motion counts (the +X wall when
      v_X > 0, the −X wall when v_X < 0, none when v_X = 0). Its obstacle point is p ± d along that axis,
      its velocity 0, and the single-axis activation 1[Δv_XΔp_X < 0] is used. The obstacle point lies on
      the robot's axis line, so the other axis term is 0 and a wall contributes w(d)·½·R_{o-x,w}
      (the literal Eq. 21), i.e. at most ½. w uses d_coll = d_coll_wall.
    * sgn_ε is 0 when the force *component* on that axis is below F_eps (our reading of "|F| < F_ε").
    * ``magnitude_scaled`` (§7.2 variant) multiplies each axis term by min(1, |F_axis|/F_ref).

    Args:
        pos, vel, F: (B, 2) robot position (m), velocity (m/s), world tractive force (N).
        ped_pos, ped_vel: (B, K, 2) pedestrian positions and absolute velocities; K may be 0.
        ped_mask: (B, K) bool, True for real pedestrians (padding slots are ignored, even if NaN).
        boundary: (B, 4) [d_+X, d_-X, d_+Y, d_-Y] in m.

    Returns:
        (B,) R_o, bounded by K + 1 in absolute value.
    """
    pos, vel, F = _f(pos), _f(vel), _f(F)
    ped_pos, ped_vel, boundary = _f(ped_pos), _f(ped_vel), _f(boundary)
    mask = np.asarray(ped_mask, dtype=bool)
    if not F_ref > 0:
        raise ValueError(f"need F_ref > 0, got {F_ref}")
    for d_coll in (d_coll_ped, d_coll_wall):
        if not d_act > d_coll:
            raise ValueError(f"need d_act > d_coll, got d_act={d_act}, d_coll={d_coll}")
    lead = np.broadcast_shapes(pos.shape[:-1], vel.shape[:-1], F.shape[:-1], boundary.shape[:-1],
                               ped_pos.shape[:-2], ped_vel.shape[:-2], mask.shape[:-1])
    K = ped_pos.shape[-2]
    M = int(np.prod(lead))

    def rows(x, tail):
        return np.ascontiguousarray(np.broadcast_to(x, lead + tail).reshape((M,) + tail))

    out = np.empty(M)
    _avoidance_rows(rows(pos, (2,)), rows(vel, (2,)), rows(F, (2,)), rows(ped_pos, (K, 2)), rows(ped_vel, (K, 2)),
                    rows(mask, (K,)), rows(boundary, (4,)), float(d_act), float(d_coll_ped), float(d_coll_wall),
                    float(F_eps), bool(magnitude_scaled), float(F_ref), out)
    return out.reshape(lead)


@njit(cache=True)
def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else (0.0 if x == 0 else math.nan))


@njit(cache=True)
def _weight_1(d, d_act, d_coll):
    """:func:`distance_weight` of one distance."""
    w = (d_act - d) / (d_act - d_coll)
    return w if math.isnan(w) else min(max(w, 0.0), 1.0)


@njit(cache=True)
def _axis_1(F_axis, dv, F_eps, magnitude_scaled, F_ref):
    """:func:`_axis_terms` of one axis of one active obstacle."""
    r = -(_sign(F_axis) if abs(F_axis) >= F_eps else 0.0) * _sign(dv)
    if magnitude_scaled:
        r = r * min(1.0, abs(F_axis) / F_ref)
    return r


@njit(cache=True)
def _avoidance_rows(pos, vel, F, ped_pos, ped_vel, mask, boundary, d_act, d_coll_ped, d_coll_wall, F_eps,
                    magnitude_scaled, F_ref, out):
    """R_o of :func:`avoidance_reward` per row (M): the K pedestrian slots in order, then the X and Y walls."""
    for m in range(pos.shape[0]):
        total = 0.0
        for k in range(ped_pos.shape[1]):
            dpx, dpy = pos[m, 0] - ped_pos[m, k, 0], pos[m, 1] - ped_pos[m, k, 1]
            dvx, dvy = vel[m, 0] - ped_vel[m, k, 0], vel[m, 1] - ped_vel[m, k, 1]
            if not (mask[m, k] and _sign(dvx) * _sign(dpx) < 0 and _sign(dvy) * _sign(dpy) < 0):
                continue
            rx = _axis_1(F[m, 0], dvx, F_eps, magnitude_scaled, F_ref)
            ry = _axis_1(F[m, 1], dvy, F_eps, magnitude_scaled, F_ref)
            total += _weight_1(math.hypot(dpx, dpy), d_act, d_coll_ped) * 0.5 * (rx + ry)
        for ax in range(2):  # walls: the nearest in the direction of motion, one per axis
            s = _sign(vel[m, ax])
            d_w = boundary[m, 2 * ax] if s > 0 else boundary[m, 2 * ax + 1]
            dv_w = vel[m, ax]  # wall velocity 0; p − p_w = −s·d_w
            if _sign(dv_w) * _sign(-s * d_w) < 0:
                total += _weight_1(d_w, d_act, d_coll_wall) * 0.5 * _axis_1(F[m, ax], dv_w, F_eps,
                                                                            magnitude_scaled, F_ref)
        out[m] = total
    return out


# --------------------------------------------------------------------------------------------------------
# Discrete events, Eqs. (22)-(23)
# --------------------------------------------------------------------------------------------------------


def collision(
    pos,
    ped_pos,
    ped_mask,
    boundary,
    r_robot: float = 0.36,
    r_ped: float = 0.25,
    wall_hit=None,
) -> np.ndarray:
    """Collision flag of Eq. 22 (A19): physical contact with a pedestrian or a boundary.

    True when ‖p − p_i‖ ≤ r_robot + r_ped for a real pedestrian, or min(d_±X, d_±Y) ≤ r_robot, or
    ``wall_hit`` (B,) bool is set (a swept/diagonal wall contact detected by the scene, e.g. at the inner
    corner of the L-shaped scene 1, which the 4 axis rays cannot see).

    Args: pos (B, 2); ped_pos (B, K, 2); ped_mask (B, K) bool; boundary (B, 4); radii in m.
    Returns: (B,) bool.
    """
    pos, ped_pos, boundary = _f(pos), _f(ped_pos), _f(boundary)
    mask = np.asarray(ped_mask, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        dp = pos[..., None, :] - ped_pos
        d = np.hypot(dp[..., 0], dp[..., 1])
        hit = np.any(mask & (d <= r_robot + r_ped), axis=-1)
        hit = hit | (np.min(boundary, axis=-1) <= r_robot)
    if wall_hit is not None:
        hit = hit | np.asarray(wall_hit, dtype=bool)
    return hit


def goal_reached(pos, goal, eps: float = 0.3) -> np.ndarray:
    """Goal flag of Eq. 23: ‖p − p_g‖ ≤ ε_g. pos, goal: (B, 2) in m. Returns (B,) bool."""
    dp = _f(pos) - _f(goal)
    with np.errstate(over="ignore"):
        return np.hypot(dp[..., 0], dp[..., 1]) <= eps


def collision_reward(collided) -> np.ndarray:
    """R_coll of Eq. 22: −1.0 where ``collided`` (B,) bool, else 0.0."""
    return -np.asarray(collided, dtype=bool).astype(np.float64)


def completion_reward(reached, collided=None) -> np.ndarray:
    """R_com of Eq. 23: +1.0 where the goal is reached, else 0.0.

    If ``collided`` is given, a step that both reaches the goal and collides earns no completion reward,
    matching the metric "reached ε_g … without collision" (MODEL.md §11.1, A41).
    """
    ok = np.asarray(reached, dtype=bool)
    if collided is not None:
        ok = ok & ~np.asarray(collided, dtype=bool)
    return ok.astype(np.float64)


# --------------------------------------------------------------------------------------------------------
# Regularisers and optional comfort term, §7.4-7.5
# --------------------------------------------------------------------------------------------------------


def yaw_penalty(Mz, L: float, r: float, tau_max: float) -> np.ndarray:
    """R_ψ = −|M_z| / (4 L τ_max / r) (MODEL.md §7.5, A8), clipped to [−1, 0].

    Mz: (B,) yaw moment of Eq. 12 in N·m; L = a + b (m); r wheel radius (m); τ_max (N·m). With
    |τ_i| ≤ τ_max the clip is inactive (|M_z| ≤ 4Lτ_max/r); it only keeps the term bounded otherwise.
    """
    scale = 4.0 * L * tau_max / r
    with np.errstate(over="ignore"):
        return -np.clip(np.abs(_f(Mz)) / scale, 0.0, 1.0)


def squeeze_penalty(tau, tau_max: float) -> np.ndarray:
    """R_sq = −|τ₁ + τ₂ − τ₃ − τ₄| / (4 τ_max) (MODEL.md §7.5), clipped to [−1, 0].

    tau: (B, 4) wheel torques (FL, FR, RL, RR) in N·m. The pattern (1, 1, −1, −1) is the internal
    ("squeeze") mode, orthogonal to F_x, F_y and M_z: it wastes torque without moving the robot.
    """
    tau = _f(tau)
    with np.errstate(over="ignore", invalid="ignore"):
        s = (tau[..., 0] + tau[..., 1]) - (tau[..., 2] + tau[..., 3])
        return -np.clip(np.abs(np.nan_to_num(s, nan=np.inf)) / (4.0 * tau_max), 0.0, 1.0)


def discomfort_penalty(clearance, mask, zone: float = 0.5) -> np.ndarray:
    """Optional intimate-zone penalty (MODEL.md §7.4, A19): −Σ_i clip((zone − c_i)/zone, 0, 1).

    clearance: (B, K) c_i = d_i − r_R − r_P in m; mask: (B, K) bool for real pedestrians. Each
    pedestrian contributes at most −1 (reached at contact, c_i ≤ 0), so the term lies in [−K, 0].
    """
    c = _f(clearance)
    m = np.asarray(mask, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        p = np.clip((zone - c) / zone, 0.0, 1.0)
    return -np.where(m, p, 0.0).sum(axis=-1)


def time_penalty(B: int, decision_dt: float) -> np.ndarray:
    """Optional time cost (not in the paper; docs/DEVIATIONS.md "RL"): −Δt_decision per decision, so that
    ``c_time`` is a cost per second of episode and a robot that stands still pays for it."""
    if not (np.isfinite(decision_dt) and decision_dt > 0):
        raise ValueError(f"time_penalty: decision_dt must be finite and > 0 (s), got {decision_dt}")
    return np.full(int(B), -float(decision_dt))


def comfort_penalty(accel, a_comfort: float = 0.3, cap: float = 10.0) -> np.ndarray:
    """Optional ride-comfort penalty (not in the paper; docs/DEVIATIONS.md "RL"): −clip((‖a‖ − a_c)/a_c, 0, cap).

    accel: (B, 2) the robot's mean acceleration over the last decision, Δv/Δt_decision (m/s²), for either
    robot (the FMWR's follows from its torques, the point mass's from its velocity step). Zero up to the
    comfort limit ``a_comfort`` (m/s²), then −1 per a_c above it, at most −``cap`` (a non-finite acceleration
    counts as the cap).
    """
    if not (np.isfinite(a_comfort) and a_comfort > 0):
        raise ValueError(f"comfort_penalty: a_comfort must be finite and > 0 (m/s²), got {a_comfort}")
    a = _f(accel)
    with np.errstate(over="ignore", invalid="ignore"):
        n = np.nan_to_num(np.hypot(a[..., 0], a[..., 1]), nan=np.inf)
        return -np.clip((n - a_comfort) / a_comfort, 0.0, cap)


# --------------------------------------------------------------------------------------------------------
# Weights and total, Eqs. (24)-(25)
# --------------------------------------------------------------------------------------------------------

#: Built-in term name (as logged, ``reward/<name>``) → weight field of :class:`RewardWeights` (every
#: registered term, built-in or not: ``{t.name: t.weight for t in reward_terms()}``).
TERM_WEIGHT_FIELDS: dict[str, str] = {
    "social": "c_s",
    "force": "c_f",
    "avoidance": "c_o",
    "yaw": "c_psi",
    "squeeze": "c_sq",
    "collision": "c_coll",
    "completion": "c_com",
    "discomfort": "c_disc",
    "comfort": "c_acc",
    "time_cost": "c_time",
}


@dataclass(frozen=True)
class RewardWeights:
    """Non-negative weights c_i of Eq. 25 (defaults: MODEL.md §7.6; c_disc = 0 leaves §7.4's option off).

    The paper's "IDC" ablation (no R_f) is ``dataclasses.replace(w, c_f=0.0)``. Terms registered beyond the
    built-in ones (:func:`reward_term`) keep their weights in ``extra``; :meth:`from_fields` sorts them.
    """

    c_s: float = 1.0
    c_f: float = 0.05
    c_o: float = 0.01
    c_psi: float = 0.01
    c_sq: float = 0.005
    c_coll: float = 10.0
    c_com: float = 10.0
    c_disc: float = 0.0
    c_acc: float = 0.0
    c_time: float = 0.0
    #: (weight field, value) of registered terms beyond the built-in ones (:func:`reward_term`)
    extra: tuple[tuple[str, float], ...] = ()

    def __post_init__(self):
        values = {k: v for k, v in asdict(self).items() if k != "extra"}
        values.update(dict(self.extra))
        for k, v in values.items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(
                    f"RewardWeights.{k} must be finite and >= 0 (signs live in the terms), got {v}"
                )

    def weight(self, field: str, default: float = 0.0) -> float:
        """The value of weight field ``field`` (a built-in field, an ``extra`` entry, or ``default``)."""
        if field != "extra" and hasattr(self, field):
            return float(getattr(self, field))
        return float(dict(self.extra).get(field, default))

    def by_term(self) -> dict[str, float]:
        """{term name: weight} of every registered term (:func:`reward_terms`), in registration order."""
        return {t.name: self.weight(t.weight, t.default) for t in reward_terms()}

    @classmethod
    def from_fields(cls, values: Mapping[str, float]) -> RewardWeights:
        """Weights from {weight field: value}: the built-in fields by name, any other field into ``extra``."""
        own = {f.name for f in fields(cls)} - {"extra"}
        return cls(**{k: float(v) for k, v in values.items() if k in own},
                   extra=tuple((k, float(v)) for k, v in values.items() if k not in own))


def social_scale(dt_control: float = 0.02, dt_expert: float = 0.4) -> float:
    """Per-term scale Δt_c/Δt_E of the social term R_s (Eq. 25, A21): keeps R_θ's rate per second."""
    return dt_control / dt_expert


def combine(
    terms: Mapping[str, np.ndarray],
    weights: RewardWeights | Mapping[str, float],
    scales: Mapping[str, float] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Weighted sum of named terms (Eqs. 24–25).

    Args:
        terms: {name: (B,) raw term}; names from :data:`TERM_WEIGHT_FIELDS` when ``weights`` is a
            :class:`RewardWeights` (any names when it is a mapping). Terms not supplied are simply absent
            (e.g. ADM-RL has no force terms).
        weights: :class:`RewardWeights` or {name: weight}.
        scales: optional {name: extra factor}, e.g. ``{"social": social_scale()}``; default 1.

    Returns:
        (total (B,), weighted {name: weight·scale·term (B,)}).
    """
    if not terms:
        raise ValueError("combine() needs at least one term")
    w = weights.by_term() if isinstance(weights, RewardWeights) else dict(weights)
    scales = {} if scales is None else dict(scales)
    unknown = sorted(set(terms) - set(w)) + sorted(set(scales) - set(w))
    if unknown:
        raise KeyError(f"no weight for reward term(s) {unknown}; known terms: {sorted(w)}")
    weighted = {
        name: float(w[name]) * float(scales.get(name, 1.0)) * _f(value) for name, value in terms.items()
    }
    arrays = np.broadcast_arrays(*weighted.values())
    total = np.sum(np.stack(arrays), axis=0)
    return total, weighted



# --------------------------------------------------------------------------------------------------------
# Named terms over one step's batch: the registry the simulator evaluates
# --------------------------------------------------------------------------------------------------------

EXPERT_DT = 0.4  # s, the sampling interval of the IRL reward R_theta (MODEL.md §7.6)


@dataclass(frozen=True)
class StepBatch:
    """What the reward terms of one decision see, for B envs (float64, world frame, SI units).

    ``s`` is the simulator's :class:`idc.envs.nav_core.NavSettings` (``mode``, ``F_eps``, ``d_act``, ...),
    ``robot`` its :class:`idc.sim.fmwr.FMWRParams` (radius, L, r, τ_max). ``wrench`` (B, 3) is the
    world-frame B(φ)τ = (F_X, F_Y, M_z) of the FMWR after the action (None for the point mass); ``target``
    what the goal vector points at (the goal, or the route waypoint); ``near_idx`` (B, 4) the 4 nearest
    pedestrians (−1 padded); ``accel`` (B, 2) Δv / Δt_decision; ``social_fn`` the learned R_θ (or None).
    """

    s: Any
    robot: Any
    pos: np.ndarray
    vel: np.ndarray
    target: np.ndarray
    tau: np.ndarray
    wrench: np.ndarray | None
    boundary: np.ndarray
    ped_pos: np.ndarray
    ped_vel: np.ndarray
    ped_mask: np.ndarray
    near_idx: np.ndarray
    collided: np.ndarray
    reached: np.ndarray
    accel: np.ndarray
    social_fn: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def B(self) -> int:
        return self.pos.shape[0]

    @property
    def goal_vec(self) -> np.ndarray:
        return self.target - self.pos


@dataclass(frozen=True)
class RewardTerm:
    """A named reward term: ``fn(batch: StepBatch) -> (B,)`` raw value, weighted by the weight field
    ``weight`` (the config entry ``reward.<weight>``, default ``default`` when the config has no such entry).

    * ``robots``: the modes (``idc`` FMWR, ``adm`` point mass) in which it is defined; elsewhere it is 0.
    * ``optional``: computed only when its weight is > 0 (else 0): for terms that cost time and are off by
      default.
    * ``available``: a predicate on the batch (e.g. a learned reward is loaded); when false the term is 0.
    * ``scale``: an extra factor of the batch (the social term's Δt_c/Δt_E).
    * ``learner``: part of the IRL learner's forward-RL reward (with its configured weight); every other
      term is computed and logged there with weight 0 (:func:`idc.algos.irl.ciirl.learner_config`).
    """

    name: str
    fn: Callable[[StepBatch], np.ndarray]
    weight: str
    default: float = 0.0
    robots: tuple[str, ...] = ("idc", "adm")
    optional: bool = False
    available: Callable[[StepBatch], bool] | None = None
    scale: Callable[[StepBatch], float] | None = None
    learner: bool = False


_REGISTRY: dict[str, RewardTerm] = {}


def reward_term(name: str, *, weight: str, default: float = 0.0, robots: tuple[str, ...] = ("idc", "adm"),
                optional: bool = False, available=None, scale=None, learner: bool = False):
    """Decorator: register ``fn(batch) -> (B,)`` as the reward term ``name`` (see :class:`RewardTerm`).

    A new term is this one function plus its weight entry ``reward.<weight>`` in the config; the simulator
    of every stage (RL training, the IRL loop's forward RL, evaluation) then computes it, adds it to the
    reward and reports it in ``terms`` / ``raw_terms`` (``reward/<name>`` in the training curves)."""
    if name in _REGISTRY:
        raise ValueError(f"reward term {name!r} is already registered")
    if any(t.weight == weight for t in _REGISTRY.values()):
        raise ValueError(f"weight field {weight!r} already belongs to another reward term")

    def register(fn):
        _REGISTRY[name] = RewardTerm(name, fn, weight, float(default), tuple(robots), optional, available,
                                     scale, learner)
        return fn

    return register


def unregister_reward_term(name: str) -> None:
    """Remove a registered term (tests that register their own)."""
    _REGISTRY.pop(name)


def reward_terms() -> tuple[RewardTerm, ...]:
    """Every registered term, in registration order (the order of the packed ``terms`` columns)."""
    return tuple(_REGISTRY.values())


def evaluate_terms(batch: StepBatch, weights: RewardWeights | Mapping[str, float],
                   terms: tuple[RewardTerm, ...] | None = None) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Raw values {name: (B,)} of ``terms`` (default all registered) on ``batch`` and their scales, for
    :func:`combine`. A term outside its ``robots``, unavailable, or optional with weight 0 is zeros.
    ``weights``: :class:`RewardWeights` or its :meth:`RewardWeights.by_term` mapping."""
    w = weights.by_term() if isinstance(weights, RewardWeights) else weights
    raw, scales = {}, {}
    for t in reward_terms() if terms is None else terms:
        on = (batch.s.mode in t.robots and not (t.optional and not w.get(t.name, 0.0) > 0)
              and (t.available is None or t.available(batch)))
        raw[t.name] = t.fn(batch) if on else np.zeros(batch.B)
        if t.scale is not None:
            scales[t.name] = t.scale(batch)
    return raw, scales


def nearest4(idx: np.ndarray, ped_pos: np.ndarray, ped_vel: np.ndarray):
    """Positions, velocities (B, 4, 2) and mask (B, 4) of the 4 nearest pedestrians (``idx`` from
    :func:`idc.envs.observation.nearest_k`; padded slots masked)."""
    valid = idx >= 0
    if ped_pos.shape[1] == 0:
        z = np.zeros((idx.shape[0], 4, 2))
        return z, z.copy(), valid
    rows = np.arange(idx.shape[0])[:, None]
    safe = np.where(valid, idx, 0)
    return ped_pos[rows, safe], ped_vel[rows, safe], valid


# The built-in terms, in the order of the packed ``terms`` columns (MODEL.md §6–§7).
@reward_term("force", weight="c_f", default=0.05, robots=("idc",))
def _force(b: StepBatch) -> np.ndarray:
    s = b.s
    return force_reward(b.wrench[:, :2], b.goal_vec, s.F_eps, s.force_variant, b.vel, s.v_pref)


@reward_term("avoidance", weight="c_o", default=0.01, robots=("idc",))
def _avoidance(b: StepBatch) -> np.ndarray:
    near_pos, near_vel, near_mask = nearest4(b.near_idx, b.ped_pos, b.ped_vel)
    return avoidance_reward(b.pos, b.vel, b.wrench[:, :2], near_pos, near_vel, near_mask, b.boundary,
                            d_act=b.s.d_act, d_coll_ped=b.robot.radius + b.s.r_ped, d_coll_wall=b.robot.radius,
                            F_eps=b.s.F_eps)


@reward_term("yaw", weight="c_psi", default=0.01, robots=("idc",))
def _yaw(b: StepBatch) -> np.ndarray:
    return yaw_penalty(b.wrench[:, 2], b.robot.L, b.robot.r, b.robot.tau_max)


@reward_term("squeeze", weight="c_sq", default=0.005, robots=("idc",))
def _squeeze(b: StepBatch) -> np.ndarray:
    return squeeze_penalty(b.tau, b.robot.tau_max)


@reward_term("collision", weight="c_coll", default=10.0, learner=True)
def _collision(b: StepBatch) -> np.ndarray:
    return collision_reward(b.collided)


@reward_term("completion", weight="c_com", default=10.0)
def _completion(b: StepBatch) -> np.ndarray:
    return completion_reward(b.reached, b.collided)


@reward_term("discomfort", weight="c_disc", optional=True)
def _discomfort(b: StepBatch) -> np.ndarray:
    dist = np.hypot(b.ped_pos[..., 0] - b.pos[:, None, 0], b.ped_pos[..., 1] - b.pos[:, None, 1])
    return discomfort_penalty(dist - b.robot.radius - b.s.r_ped, b.ped_mask)


@reward_term("comfort", weight="c_acc", optional=True)
def _comfort(b: StepBatch) -> np.ndarray:
    return comfort_penalty(b.accel, b.s.a_comfort)


@reward_term("social", weight="c_s", default=1.0, available=lambda b: b.social_fn is not None,
             scale=lambda b: social_scale(b.s.decision_dt, EXPERT_DT), learner=True)
def _social(b: StepBatch) -> np.ndarray:
    from idc.envs import observation

    raw = observation.social_features(
        b.pos, b.vel, b.target, b.boundary, b.ped_pos, b.ped_vel, b.ped_mask, neighbours=b.near_idx)
    if getattr(b.social_fn, "memory", False):  # a reward of SOCIAL_MEMORY_LAYOUT: + velocity Δt_E earlier
        raw = observation.social_memory_features(raw, b.vel - EXPERT_DT * b.accel)
        feats = observation.normalise_reward_input(raw, observation.SOCIAL_MEMORY_LAYOUT)
    else:
        feats = observation.normalise_social(raw)
    return np.asarray(b.social_fn(feats), dtype=np.float64)


@reward_term("time_cost", weight="c_time", optional=True)
def _time(b: StepBatch) -> np.ndarray:
    return time_penalty(b.B, b.s.decision_dt)
