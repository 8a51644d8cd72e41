"""The social force crowd (MODEL.md §10.2): its parameters, the crowd and its compiled update."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from idc.errors import require
from idc.sim.crowd.base import DT_PED, Crowd
from idc.sim.scene import inside_1, path_blocked_1


@dataclass(frozen=True)
class SFMParams:
    """Helbing–Farkas–Vicsek 2000 social force model (MODEL.md §10.2). SI units."""

    mass: float = 80.0  # m [kg]
    tau: float = 0.5  # relaxation time [s]
    A: float = 2e3  # repulsion strength A_p = A_w [N]
    B: float = 0.08  # repulsion range B_p = B_w [m]
    k: float = 1.2e5  # body (contact) stiffness [kg/s²]
    kappa: float = 2.4e5  # sliding friction [kg/(m·s)]
    radius: float = 0.25  # r_i [m]
    v0: float = 1.3  # desired speed [m/s]
    v0_random: bool = False  # True: v0 ~ N(v0_mean, v0_std²) clipped to [v0_min, v0_max], per pedestrian
    v0_mean: float = 1.34
    v0_std: float = 0.26
    v0_min: float = 0.8
    v0_max: float = 1.8
    anisotropy: float = 0.5  # λ of w(φ) = λ + (1 − λ)(1 + cos φ)/2
    speed_factor: float = 1.3  # ‖v‖ ≤ speed_factor · v0
    dt: float = DT_PED  # one update = substeps × (dt / substeps) of semi-implicit Euler
    substeps: int = 5
    goal_tol: float = 0.5  # goal reached within this distance → new random goal
    min_goal_dist: float = 4.0  # a new goal is at least this far from the pedestrian
    goal_margin: float = 0.6  # goals keep this far from walls
    spawn_margin: float = 0.35  # spawn points keep this far from walls
    robot_clearance: float = 1.5
    ped_clearance: float = 0.6
    route_clearance: float = 0.55  # a straight path within this of a reflex corner goes via a waypoint
    waypoint_reach: float = 1.0  # within this of the waypoint, head for the goal
    robot_visible: bool = False  # True: the robot is an extra repulsive agent
    robot_radius: float = 0.36  # r_R [m]

    def __post_init__(self) -> None:
        for name in ("mass", "tau", "B", "radius", "dt", "v0", "speed_factor"):
            require(getattr(self, name) > 0, f"SFMParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("A", "k", "kappa", "robot_radius", "goal_tol", "min_goal_dist"):
            require(getattr(self, name) >= 0, f"SFMParams.{name} must be >= 0, got {getattr(self, name)}")
        require(isinstance(self.substeps, int) and self.substeps >= 1,
                f"SFMParams.substeps must be an integer >= 1, got {self.substeps}")
        require(0.0 <= self.anisotropy <= 1.0, f"SFMParams.anisotropy must be in [0, 1], got {self.anisotropy}")


class SocialForceCrowd(Crowd):
    """Social force crowd (MODEL.md §10.2).

    m dv/dt = m (v0 e − v)/τ + Σ_j f_ij + Σ_W f_iW, ‖v‖ ≤ 1.3 v0, integrated by semi-implicit Euler
    (v ← v + a·h, cap, p ← p + v·h) with ``substeps`` substeps h = dt/substeps (5 × 0.01 s).

    * e points at the current target: the goal, or in scene 1 the inner-corner waypoint while the straight
      path is blocked (:meth:`Scene.route`). The "via waypoint" flag is set when a leg starts and cleared
      once the path to the goal is clear or the walker is within ``waypoint_reach`` of the waypoint; it is
      never set again during that leg (no flip-flopping).
    * Walls: f_iW summed over all wall segments at their closest points, each wall taken as the half-open
      segment [a, b) so that a polygon vertex, shared by two walls whose closest points coincide there,
      repels once and not twice (a wall whose closest point is its end vertex b is skipped; the next wall,
      which starts at b, accounts for it).
    * Respawn: within ``goal_tol`` of the goal the walker keeps its position and velocity and gets a new
      random goal (≥ ``min_goal_dist`` away), so the crowd never teleports in front of the robot. A walker
      found outside Ω (which the wall forces prevent) would be respawned with a new start and goal.
    * The forces and the substeps are one compiled kernel (:func:`sf_update`) over the envs stepped; routing,
      goals and respawns (the random draws) stay in numpy around it.
    """

    kind = "social_force"
    Params = SFMParams

    def __init__(self, scene, n, batch_size, params=None):
        super().__init__(scene, n, batch_size, params)
        shape = (self.batch_size, self.n)
        self.v0 = np.full(shape, float(self.params.v0))
        self.via = np.zeros(shape, dtype=bool)
        self.via_point = np.zeros(shape + (2,))
        self.escapes = np.zeros(shape, dtype=np.int64)

    # -------------------------------------------------------------- legs, goals, spawns
    def _new_goals(self, rng: np.random.Generator, start: np.ndarray) -> np.ndarray:
        p, sc = self.params, self.scene
        xmin, ymin, xmax, ymax = sc.bounds
        goal, ok = _new_goals(rng, sc.wall_rows, xmin, ymin, xmax, ymax, np.ascontiguousarray(start, dtype=float),
                              float(p.goal_margin), float(p.min_goal_dist), 10000)
        if ok:
            return goal
        raise RuntimeError(f"scene '{sc.name}': no goal {p.min_goal_dist} m away could be sampled")

    def _start_legs(self, i: int, which: np.ndarray | slice) -> None:
        if len(self.scene.waypoints) == 0:
            self.via[i, which] = False
            return
        pos, goal = self.pos[i, which], self.goal[i, which]
        target = self.scene.route(pos, goal, self.params.route_clearance)
        self.via_point[i, which] = target
        self.via[i, which] = np.any(target != goal, axis=-1)

    def _reset_env(self, i, rng):
        p = self.params
        self.pos[i] = self._spawn(i, rng, None, p.spawn_margin, None)
        self.goal[i] = self._new_goals(rng, self.pos[i])
        if p.v0_random:
            self.v0[i] = np.clip(rng.normal(p.v0_mean, p.v0_std, self.n), p.v0_min, p.v0_max)
        else:
            self.v0[i] = p.v0
        self.via[i] = False
        self._start_legs(i, slice(None))
        self.escapes[i] = 0
        tgt = np.where(self.via[i, :, None], self.via_point[i], self.goal[i])
        e = tgt - self.pos[i]
        self.vel[i] = self.v0[i, :, None] * e / np.maximum(np.hypot(*e.T), 1e-9)[:, None]

    # -------------------------------------------------------------- step
    def step(self, env_ids, rngs, robot_pos=None, robot_vel=None):
        ids = self._ids(env_ids)
        if ids.size == 0:
            return
        p = self.params
        has_robot = bool(p.robot_visible and robot_pos is not None)
        rp = rv = np.zeros((self.batch_size, 2))
        if has_robot:
            rp = np.ascontiguousarray(robot_pos, dtype=float)
            if robot_vel is not None:
                rv = np.ascontiguousarray(robot_vel, dtype=float)
        reached = np.zeros((len(ids), self.n), dtype=bool)
        # routing state (the waypoint is dropped once the goal is visible or the waypoint reached), the force
        # substeps and the goal check, for the envs ids, in place
        deepest = sf_update(ids, *self.kernel_state(), has_robot, rp, rv, *self.kernel_params(), reached)
        self.finish_update(ids, reached, np.full(len(ids), deepest), rngs, robot_pos)

    def kernel_state(self) -> tuple:
        """The crowd arrays :func:`sf_env` updates in place (pos, vel, goal, via, via_point, v0) and the
        scene's wall and reflex-corner rows."""
        return (self.pos, self.vel, self.goal, self.via, self.via_point, self.v0, self.scene.wall_rows,
                self.scene.reflex_rows)

    def kernel_params(self) -> tuple:
        """The scalar parameters of :func:`sf_env` after ``has_robot, rpos, rvel`` (per unit mass)."""
        p = self.params
        return (float(p.route_clearance), float(p.waypoint_reach), self.radius, float(p.robot_radius),
                p.A / p.mass, float(p.anisotropy), 1.0 / p.B, 1.0 / p.tau, p.k / p.mass, p.kappa / p.mass,
                float(p.speed_factor), self.dt / p.substeps, int(p.substeps), float(p.goal_tol))

    def needs_finish(self, reached_row: np.ndarray, deepest: float) -> bool:
        """Whether an env's update (its ``reached`` row and deepest overlap) has events for
        :meth:`finish_update` (new goals, escapes); the compiled motion loop skips the call otherwise."""
        return bool(reached_row.any()) or deepest > 0.5 * self.radius

    def finish_update(self, ids, reached, deepest, rngs, robot_pos=None) -> None:
        """The random part of an update of envs ``ids`` after :func:`sf_env`: goals reached (``reached``
        (K, n)) get a new goal; walkers found outside Ω (never expected; checked only where the env's deepest
        overlap ``deepest`` (K,) exceeds r/2) get a new start and goal. Draws from ``rngs[i]`` only."""
        p, sc = self.params, self.scene
        # a walker can only cross a wall (≤ 2.4 cm per substep) after overlapping it by more than r/2
        check = np.asarray(deepest) > 0.5 * self.radius
        escaped = np.zeros_like(reached)
        if check.any():
            escaped[check] = ~sc.contains(self.pos[ids[check]])
        # goals reached → new goal; escaped walkers (never expected) → new start and goal
        for k in np.flatnonzero((reached | escaped).any(axis=1)):
            i = ids[k]
            if escaped[k].any():
                w = escaped[k]
                self.pos[i, w] = self._spawn(i, rngs[i], w, p.spawn_margin, robot_pos)
                self.vel[i, w] = 0.0
                self.escapes[i, w] += 1
            w = reached[k] | escaped[k]
            self.goal[i, w] = self._new_goals(rngs[i], self.pos[i, w])
            self.respawns[i, reached[k]] += 1
            self._start_legs(i, w)


@njit(cache=True)
def _new_goals(rng, W, xmin, ymin, xmax, ymax, start, margin, min_dist, rounds):
    """Goals (M, 2) for walkers at ``start``: uniform in the bounding box, inside with ``margin`` and
    ≥ ``min_dist`` away; each round draws one candidate (x, y) for every walker still without one, in order.
    Returns (goals, all found)."""
    M = start.shape[0]
    goal = np.empty((M, 2))
    bad = np.ones(M, dtype=np.bool_)
    left = M
    for _ in range(rounds):
        if left == 0:
            return goal, True
        for i in range(M):
            if not bad[i]:
                continue
            x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
            if inside_1(W, x, y, margin) and math.hypot(x - start[i, 0], y - start[i, 1]) >= min_dist:
                goal[i, 0], goal[i, 1] = x, y
                bad[i] = False
                left -= 1
    return goal, left == 0


@njit(cache=True)
def sf_update(ids, pos, vel, goal, via, via_point, v0, W, R, has_robot, rpos, rvel, route_clearance,
              waypoint_reach, r, r_robot, A_m, lam, inv_B, inv_tau, k_m, kappa_m, speed_factor, h, substeps,
              goal_tol, reached):
    """One update of the crowds of envs ``ids`` (K,): routing, ``substeps`` semi-implicit Euler substeps of h of
    the HFV social force model (MODEL.md §10.2) and the goal check, in place on the (B, n, ...) crowd arrays.

    Walkers at pos with velocities vel (B, n, 2) head for their goal, or for ``via_point`` while ``via``; the
    flag is dropped first where the straight path to the goal is clear (:func:`idc.sim.scene.path_blocked_1`
    with ``route_clearance`` of the reflex corners R) or the waypoint is within ``waypoint_reach``. v0 (B, n)
    desired speeds; walls W (S, 4); with ``has_robot`` the robot of each env (rpos, rvel (B, 2), moving at rvel
    during the update) is an extra partner of radius ``r_robot``. ``reached`` (K, n) is set where a walker ends
    within ``goal_tol`` of its goal. Per walker i: a_i = (v0 e_i − v_i)/τ + Σ_j f_ij + Σ_W f_iW with
    f_ij = [A w(φ_ij) exp((r_ij − d_ij)/B) + k g(r_ij − d_ij)] n_ij + κ g(r_ij − d_ij) Δv^t_ji t_ij (per unit
    mass), w(φ) = λ + (1 − λ)(1 + cos φ)/2, cos φ_ij = −n_ij·e_i; a wall acts as a static partner of radius 0
    at its closest point, isotropic, each wall the half-open segment [a, b) so that a vertex shared by two walls
    repels once. Then v ← v + a h, ‖v‖ ≤ speed_factor·v0, p ← p + v h. Partners farther than r_ij + 50 B
    (4 m at B = 0.08 m) are skipped: their force, below A/m · e^-50 ≈ 5e-21 m/s², is under the rounding of
    any acceleration it would be added to. Returns the deepest overlap max(r_ij − d_ij) met among the partners
    in range (for the escape check)."""
    n = pos.shape[1]
    scratch = np.empty((8, n))
    deepest = -np.inf
    for kb in range(ids.shape[0]):
        deepest = max(deepest, sf_env(ids[kb], pos, vel, goal, via, via_point, v0, W, R, has_robot, rpos, rvel,
                                      route_clearance, waypoint_reach, r, r_robot, A_m, lam, inv_B, inv_tau,
                                      k_m, kappa_m, speed_factor, h, substeps, goal_tol, reached[kb], scratch))
    return deepest


@njit(cache=True)
def sf_env(b, pos, vel, goal, via, via_point, v0, W, R, has_robot, rpos, rvel, route_clearance, waypoint_reach,
           r, r_robot, A_m, lam, inv_B, inv_tau, k_m, kappa_m, speed_factor, h, substeps, goal_tol, reached,
           scratch):
    """The update of env ``b`` of :func:`sf_update` (``reached`` its (n,) row; ``scratch`` (8, n) work
    space). Returns the env's deepest overlap."""
    n = pos.shape[1]
    S = W.shape[0]
    w0p, w1p = 0.5 * (1.0 + lam) * A_m, 0.5 * (1.0 - lam) * A_m
    cutoff = 50.0 / inv_B  # partners farther than r_ij + 50 B exert less than A/m e^-50 (~5e-21 m/s²)
    ax_, ay_, ex_, ey_, fx_, fy_ = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5]
    tgx, tgy = scratch[6], scratch[7]
    deepest = -np.inf
    for i in range(n):
        if via[b, i]:
            px, py = pos[b, i, 0], pos[b, i, 1]
            via[b, i] = path_blocked_1(W, R, px, py, goal[b, i, 0], goal[b, i, 1], route_clearance) and \
                math.hypot(px - via_point[b, i, 0], py - via_point[b, i, 1]) > waypoint_reach
        src = via_point if via[b, i] else goal
        tgx[i], tgy[i] = src[b, i, 0], src[b, i, 1]
    for k in range(substeps):
        rx, ry = rpos[b, 0] + rvel[b, 0] * (k * h), rpos[b, 1] + rvel[b, 1] * (k * h)
        for i in range(n):
            tx, ty = tgx[i] - pos[b, i, 0], tgy[i] - pos[b, i, 1]
            inv = 1.0 / max(math.hypot(tx, ty), 1e-9)
            ex_[i], ey_[i] = tx * inv, ty * inv
            vt = v0[b, i] * inv_tau * inv
            ax_[i] = tx * vt - vel[b, i, 0] * inv_tau
            ay_[i] = ty * vt - vel[b, i, 1] * inv_tau
            fx_[i], fy_[i] = 0.0, 0.0
        # walker pairs, each once: distance, overlap and exp(·) are shared; each side adds its own term, so
        # every walker still sums its partners in ascending order (then the robot, then the walls)
        rw = 2.0 * r
        cw = (rw + cutoff) ** 2
        for i in range(n):
            zx, zy, ux, uy = pos[b, i, 0], pos[b, i, 1], vel[b, i, 0], vel[b, i, 1]
            for j in range(i + 1, n):
                dx, dy = zx - pos[b, j, 0], zy - pos[b, j, 1]
                d2 = dx * dx + dy * dy
                if d2 > cw:  # exp((r_ij - d_ij)/B) < e^-50: a force below 1e-20 m/s², left out
                    continue
                d = max(math.sqrt(d2), 1e-9)
                inv_d = 1.0 / d
                sg = rw - d
                deepest = max(deepest, sg)
                E = math.exp(sg * inv_B)
                mi = (w0p - w1p * ((dx * ex_[i] + dy * ey_[i]) * inv_d)) * E
                mj = (w0p - w1p * (((-dx) * ex_[j] + (-dy) * ey_[j]) * inv_d)) * E
                if sg > 0.0:  # body force k g and sliding friction κ g Δv^t_ji t_ij, t_ij = i n_ij
                    im = kappa_m * sg * ((vel[b, j, 0] - ux) * (-dy) + (vel[b, j, 1] - uy) * dx) * inv_d
                    re = mi + k_m * sg
                    fx_[i] += (dx * re - dy * im) * inv_d
                    fy_[i] += (dx * im + dy * re) * inv_d
                    re = mj + k_m * sg
                    fx_[j] += ((-dx) * re - (-dy) * im) * inv_d
                    fy_[j] += ((-dx) * im + (-dy) * re) * inv_d
                else:
                    fx_[i] += dx * (mi * inv_d)
                    fy_[i] += dy * (mi * inv_d)
                    fx_[j] += (-dx) * (mj * inv_d)
                    fy_[j] += (-dy) * (mj * inv_d)
        for i in range(n):
            zx, zy, ux, uy = pos[b, i, 0], pos[b, i, 1], vel[b, i, 0], vel[b, i, 1]
            ex, ey = ex_[i], ey_[i]
            fx, fy = fx_[i], fy_[i]
            for j in range(1 + S):
                if j == 0:  # the robot
                    if not has_robot:
                        continue
                    dx, dy = zx - rx, zy - ry
                    rsum, w0, w1, ox, oy = r + r_robot, w0p, w1p, rvel[b, 0], rvel[b, 1]
                else:  # a wall, at its closest point
                    m = j - 1
                    wx, wy = W[m, 0], W[m, 1]
                    abx, aby = W[m, 2] - wx, W[m, 3] - wy
                    qx, qy = zx - wx, zy - wy
                    t = (qx * abx + qy * aby) / (abx * abx + aby * aby)
                    t = min(max(t, 0.0), 1.0)
                    if t >= 1.0:  # the closest point is the end vertex: the next wall accounts for it
                        continue
                    dx, dy = qx - t * abx, qy - t * aby
                    rsum, w0, w1, ox, oy = r, A_m, 0.0, 0.0, 0.0
                d2 = dx * dx + dy * dy
                cut = rsum + cutoff
                if d2 > cut * cut:
                    continue
                d = max(math.sqrt(d2), 1e-9)
                inv_d = 1.0 / d
                sg = rsum - d
                deepest = max(deepest, sg)
                mag = (w0 - w1 * ((dx * ex + dy * ey) * inv_d)) * math.exp(sg * inv_B)
                if sg > 0.0:
                    dvt = (ox - ux) * (-dy) + (oy - uy) * dx
                    re, im = mag + k_m * sg, kappa_m * sg * dvt * inv_d
                    fx += (dx * re - dy * im) * inv_d
                    fy += (dx * im + dy * re) * inv_d
                else:
                    fx += dx * (mag * inv_d)
                    fy += dy * (mag * inv_d)
            ax_[i] += fx
            ay_[i] += fy
        for i in range(n):
            ux, uy = vel[b, i, 0] + ax_[i] * h, vel[b, i, 1] + ay_[i] * h
            sp = math.hypot(ux, uy)
            f = min(1.0, speed_factor * v0[b, i] / max(sp, 1e-12))
            ux, uy = ux * f, uy * f
            vel[b, i, 0], vel[b, i, 1] = ux, uy
            pos[b, i, 0] += ux * h
            pos[b, i, 1] += uy * h
    for i in range(n):
        reached[i] = math.hypot(pos[b, i, 0] - goal[b, i, 0], pos[b, i, 1] - goal[b, i, 1]) < goal_tol
    return deepest
