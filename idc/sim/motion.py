"""The motion of one decision over a batch of envs: robot, contacts and the crowd schedule, compiled.

One implementation for both robot models (MODEL.md §11.2): every control step of ``control_dt`` moves the
robot (the FMWR by RK4 with the torque ramped from ``tau_from`` to ``tau_to``, :func:`idc.sim.fmwr._rk4_1`;
the point mass at its commanded velocity), advances the env's clock, and checks the contacts at that instant:
walls by the swept disc (:func:`idc.sim.scene.sweep_1`; the robot stops at the contact point, it never passes
a wall), pedestrians by centre distance ≤ r_R + r_P (Eq. 22) at their positions interpolated between two
crowd updates, and the goal. The first contact ends the env's motion for this decision.

The crowd is advanced outside the kernel (its models draw random numbers from the envs' generators): when an
env's clock passes its crowd clock (``t > ped_t``), :func:`control_steps` integrates that control step, marks
the env ``pending`` and leaves it; the caller advances the crowd of the marked envs (with the robot where the
control step left it, before any wall contact) and calls again, which checks that step's contacts against the
updated crowd and carries on. A decision therefore costs one call per crowd update, not one per control step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from idc.sim.crowd.social_force import sf_env
from idc.sim.fmwr import _rk4_1
from idc.sim.scene import sweep_1

FMWR, POINT_MASS = 0, 1  # robot kinds of the kernel


@njit(cache=True)
def _ped_vel(crowd_pos, ped_prev, crowd_vel, b, i, ped_dt, jump2):
    """Velocity of pedestrian i of env b between its last two updates, or its own after a jump (respawn)."""
    sx, sy = crowd_pos[b, i, 0] - ped_prev[b, i, 0], crowd_pos[b, i, 1] - ped_prev[b, i, 1]
    if sx * sx + sy * sy > jump2:
        return crowd_vel[b, i, 0], crowd_vel[b, i, 1]
    return sx / ped_dt, sy / ped_dt


@njit(cache=True)
def pedestrians_at(crowd_pos, ped_prev, crowd_vel, ped_t, t, ped_dt, jump2, pos, vel):
    """Pedestrian positions and velocities (B, N, 2) at the robot clocks t (B,), into ``pos``, ``vel``: the
    crowd state refers to ``ped_t`` (one update ahead); in between the walkers move at constant velocity."""
    for b in range(crowd_pos.shape[0]):
        lag = ped_t[b] - t[b]
        for i in range(crowd_pos.shape[1]):
            vx, vy = _ped_vel(crowd_pos, ped_prev, crowd_vel, b, i, ped_dt, jump2)
            vel[b, i, 0], vel[b, i, 1] = vx, vy
            pos[b, i, 0], pos[b, i, 1] = crowd_pos[b, i, 0] - vx * lag, crowd_pos[b, i, 1] - vy * lag


@njit(cache=True)
def control_steps(kind, J, alive, pending, j_next, due, collided, q, qd, tau, tau_from, tau_to, v_cmd, t, ped_t,
                  p_old, dt, G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, rk4_substeps, crowd_pos, ped_prev,
                  crowd_vel, active, ped_dt, jump2, W, radius, reach, goal, goal_eps, inline, c_goal, c_via,
                  c_via_point, c_v0, c_W, c_R, has_robot, route_clearance, waypoint_reach, c_r, c_r_robot, A_m, lam,
                  inv_B, inv_tau, k_m, kappa_m, speed_factor, c_h, c_substeps, goal_tol, reached, deepest,
                  finish_depth, scratch):
    """Advance every ``alive`` env through the control steps ``j_next .. J-1`` of this decision (in place).

    Stops an env at a contact (``collided``) or the goal (``alive`` cleared), or after integrating a control
    step at which its crowd is due (``pending`` and ``due`` set; call again once the crowd is advanced).
    ``kind`` is :data:`FMWR` (torque ramp tau_from → tau_to over the J steps, RK4 with the constants of
    :attr:`idc.sim.fmwr.FMWRParams._kernel_args`) or :data:`POINT_MASS` (velocity ``v_cmd``). The pedestrian
    velocity between two updates is (pos − prev)/Δt_p, or the crowd's own velocity after a jump (a respawn,
    displacement² > ``jump2``).

    With ``inline`` (a social-force crowd, :meth:`idc.sim.crowd.SocialForceCrowd.kernel_state`) the
    kernel advances the crowd itself at an update instant (``ped_prev`` ← positions, :func:`sf_env` with the
    robot where the control step left it, ``ped_t`` += Δt_p) and carries on; it leaves the env ``due`` only
    when that update has events that draw random numbers (a walker's ``reached`` row set, or the env's
    ``deepest`` overlap above ``finish_depth``), for the caller's
    :meth:`~idc.sim.crowd.SocialForceCrowd.finish_update`. Returns the number of envs left ``due``."""
    B = q.shape[0]
    D = np.zeros(3)
    z, zs = np.empty(4), np.empty(4)
    k1, k2, k3, k4 = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    h = dt / rk4_substeps
    n_due = 0
    for b in range(B):
        due[b] = False
        if not alive[b]:
            continue
        while True:
            if not pending[b]:
                if j_next[b] >= J:
                    break
                j = j_next[b]
                p_old[b, 0], p_old[b, 1] = q[b, 0], q[b, 1]
                if kind == FMWR:
                    w = (j + 1) / J
                    for i in range(4):
                        tau[b, i] = tau_from[b, i] + w * (tau_to[b, i] - tau_from[b, i])
                    _rk4_1(G, DR, CO, CEN, EX, omega_nl, tau_max, eps, ecc, q[b], qd[b], tau[b], D, False, h,
                           rk4_substeps, z, zs, k1, k2, k3, k4)
                else:
                    qd[b, 0], qd[b, 1] = v_cmd[b, 0], v_cmd[b, 1]
                    q[b, 0] += v_cmd[b, 0] * dt
                    q[b, 1] += v_cmd[b, 1] * dt
                t[b] += dt
                if t[b] > ped_t[b] + 1e-9:  # a crowd update instant: the crowd moves first
                    pending[b] = True
                    if not inline:  # the caller advances the crowd
                        due[b] = True
                        n_due += 1
                        break
                    for i in range(crowd_pos.shape[1]):
                        ped_prev[b, i, 0], ped_prev[b, i, 1] = crowd_pos[b, i, 0], crowd_pos[b, i, 1]
                    rb = reached[b]
                    deepest[b] = sf_env(b, crowd_pos, crowd_vel, c_goal, c_via, c_via_point, c_v0, c_W, c_R,
                                        has_robot, q, qd, route_clearance, waypoint_reach, c_r, c_r_robot, A_m,
                                        lam, inv_B, inv_tau, k_m, kappa_m, speed_factor, c_h, c_substeps,
                                        goal_tol, rb, scratch)
                    ped_t[b] += ped_dt
                    event = deepest[b] > finish_depth
                    for i in range(rb.shape[0]):
                        event = event or rb[i]
                    if event:  # new goals or an escape: the caller draws them, then calls again
                        due[b] = True
                        n_due += 1
                        break
            pending[b] = False
            # contacts at this control instant
            x0, y0 = p_old[b, 0], p_old[b, 1]
            f = sweep_1(W, x0, y0, q[b, 0], q[b, 1], radius)
            hit = f >= 0.0
            if hit:  # stop at the contact point: the disc touches the wall, never passes it
                q[b, 0] = x0 + f * (q[b, 0] - x0)
                q[b, 1] = y0 + f * (q[b, 1] - y0)
            lag = ped_t[b] - t[b]
            for i in range(crowd_pos.shape[1]):
                if not active[b, i]:
                    continue
                vx, vy = _ped_vel(crowd_pos, ped_prev, crowd_vel, b, i, ped_dt, jump2)
                px, py = crowd_pos[b, i, 0] - vx * lag, crowd_pos[b, i, 1] - vy * lag
                if math.hypot(px - q[b, 0], py - q[b, 1]) <= reach:
                    hit = True
            if hit:
                collided[b] = True
            j_next[b] += 1
            if hit or math.hypot(q[b, 0] - goal[b, 0], q[b, 1] - goal[b, 1]) <= goal_eps:
                alive[b] = False
                break
    return n_due
