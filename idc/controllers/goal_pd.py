"""Scripted controllers that need no training: baselines and the first thing ``idc sim`` shows.

They read the simulator's true state (a privileged, classical controller), not the normalised observation.

* :func:`goal_pd_torque` — a goal-seeking PD controller for the FMWR that outputs torque *increments* in
  [-1, 1]^4, like the learned policy: desired velocity toward the goal (speed ``min(v_pref, kp·|d|)``),
  desired world force ``m̄·kv·(v_des − v)`` plus wheel-friction compensation and a yaw-rate damper, mapped
  to wheel torques by the pseudo-inverse of B(φ) (MODEL.md Eq. 7), then the increment that moves the
  current torques toward them.
* :func:`goal_p_velocity` — the point-mass analogue: velocity command toward the goal.
* :func:`random_actions`, :func:`zero_actions`.
"""

from __future__ import annotations

import numpy as np

from idc.sim import fmwr


def _desired_velocity(sim, kp: float, v_pref: float) -> np.ndarray:
    """Toward the goal, or toward the scene's corner waypoint when the straight path is blocked (scene 1);
    speed min(v_pref, kp * distance to the goal)."""
    pos = sim.q[:, :2]
    target = sim.scene.route(pos, sim.goal, clearance=sim.robot.radius + 0.3)
    d = target - pos
    dist = np.hypot(d[:, 0], d[:, 1])
    to_goal = np.hypot(*(sim.goal - pos).T)
    speed = np.minimum(v_pref, kp * to_goal)
    return d / np.maximum(dist, 1e-9)[:, None] * speed[:, None]


def goal_pd_torque(sim, kp: float = 2.0, kv: float = 2.0, v_pref: float = 1.2, k_omega: float = 5.0):
    """(B, 4) torque increments in [-1, 1] for the FMWR of ``sim`` (a :class:`NavSim` in mode ``idc``)."""
    p = sim.robot
    q, qd = sim.q, sim.qd
    v_des = _desired_velocity(sim, kp, v_pref)
    F = p.m_bar * kv * (v_des - qd[:, :2])
    Mz = -k_omega * p.I_bar * qd[:, 2]
    wrench = np.concatenate([F, Mz[:, None]], axis=1)
    # least-norm torques for the wrench: B(phi)^+ w = (J_b^+)^T R(phi)^T w (Eq. 7, §2.4), no per-env SVD
    tau_des = fmwr.world_to_body(q[:, 2], wrench) @ p.J_b_pinv
    tau_des = tau_des + fmwr.wheel_friction(p, fmwr.wheel_speeds(p, q[:, 2], qd))
    step = p.dtau_max * sim.s.torque_step
    return np.clip((tau_des - sim.tau) / step, -1.0, 1.0)


def goal_p_velocity(sim, kp: float = 2.0, v_pref: float = 1.2):
    """(B, 2) velocity commands in [-1, 1] for the point mass of ``sim`` (mode ``adm``)."""
    v_des = _desired_velocity(sim, kp, v_pref)
    return np.clip(v_des / sim.pm.v_max, -1.0, 1.0)


def random_actions(sim, rng: np.random.Generator):
    return rng.uniform(-1.0, 1.0, size=(sim.B, sim.act_dim))


def zero_actions(sim):
    return np.zeros((sim.B, sim.act_dim))


def scripted(sim, name: str, kp: float, kv: float, v_pref: float, rng: np.random.Generator):
    """Dispatch by controller name (``goal_pd`` picks the torque or velocity form by the sim's mode)."""
    if name == "goal_pd":
        if sim.s.mode == "idc":
            return goal_pd_torque(sim, kp, kv, v_pref)
        return goal_p_velocity(sim, kp, v_pref)
    if name == "random":
        return random_actions(sim, rng)
    if name == "zero":
        return zero_actions(sim)
    raise ValueError(f"unknown controller {name!r}")
