"""The batched navigation simulator in numpy: robot model + crowd + scene + rewards (no torch).

:class:`NavSim` holds B independent episodes and advances them together. It composes the pure pieces:
``fmwr`` / ``point_mass`` (robot), ``pedestrians`` (crowd), ``scene`` (walls, ray casts, swept contacts),
``observation`` (state vectors) and ``rewards`` (named terms). The torchrl env (:mod:`idc.envs.nav_env`)
is a thin wrapper around it; the sim stage and the evaluator can drive it directly.

Multi-rate timing (MODEL.md §11.2):

* One control step is ``control_dt`` = 0.02 s: the FMWR is integrated by RK4 (4 substeps) with the torque
  held. A decision of the torque policy spans ``decision_steps`` control steps (default 1); its increment is
  scaled by the same factor, so the torque rate stays ≤ Δτ_max / control_dt = 50 N·m/s.
* The point mass (mode ``adm``) decides every ``adm_decision_dt`` = 0.4 s and moves at the commanded
  velocity; it is still advanced and checked for contact at every 0.02 s control step.
* Pedestrians update every ``ped_dt`` = 0.05 s. Between updates they move at constant velocity, so their
  positions at any control instant are the exact linear interpolation between two updates. The crowd is
  kept one update *ahead* of the robot clock for that purpose.
* Contacts are checked at every control step: pedestrians by centre distance ≤ r_R + r_P (Eq. 22), walls
  by pymunk's swept-disc query from the old to the new position, so nothing tunnels through a wall.

Randomness: env i draws from its own ``np.random.Generator``; :meth:`NavSim.reset` can re-seed chosen envs,
so an evaluation episode with seed s sees the same task and initial crowd whatever the policy. The whole crowd
is the same only when it ignores the robot (``robot_visible=false``: the evaluation's blind and replay
conditions); the evaluation's reactive crowd (``conf/crowd/social_force.yaml``) steps aside for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idc.envs import fmwr, observation, point_mass, rewards

EXPERT_DT = 0.4  # s, the sampling interval of the IRL reward R_theta (MODEL.md §7.6)
JUMP_SPEED = 4.0  # m/s: a pedestrian displacement faster than this between two updates is a respawn


@dataclass(frozen=True)
class NavSettings:
    """Plain values the simulator needs (built from the config by :func:`idc.envs.nav_env.make_sim`)."""

    mode: str = "idc"  # idc: FMWR with incremental torques | adm: point mass with velocity actions
    batch_size: int = 8
    control_dt: float = 0.02
    decision_steps: int = 1
    increment_scale: float | None = None  # Δτ per decision = increment_scale·Δτ_max·a (None: decision_steps)
    adm_decision_dt: float = 0.4
    ped_dt: float = 0.05
    rk4_substeps: int = 4
    yaw_mode: str = "project"
    guidance: str = "goal"  # goal | route: the goal vector of the state, R_f and σ points at scene.route(...)
    goal_eps: float = 0.3
    r_ped: float = 0.25
    ped_contact: bool = True  # False: the robot passes through pedestrians (no collision with them; walls still)
    task: str = "random"  # random | fixed
    start: tuple[float, float] = (18.5, 1.0)
    goal: tuple[float, float] = (2.0, 15.5)
    min_task_distance: float = 8.0
    t_max: float = 90.0
    force_variant: str = "goal"
    F_eps: float = 1.0
    v_pref: float = 1.3
    d_act: float = 3.0
    a_comfort: float = 0.3  # m/s², the comfort term's limit (weights.c_acc > 0 turns it on)
    respawn_avoid_robot: bool = False  # respawned walkers keep clear of the robot (the crowd then depends on it)
    weights: rewards.RewardWeights = field(default_factory=rewards.RewardWeights)

    @property
    def substeps(self) -> int:
        """Control steps per decision."""
        if self.mode == "adm":
            return max(1, round(self.adm_decision_dt / self.control_dt))
        return self.decision_steps

    @property
    def torque_step(self) -> float:
        """Increments per decision, in units of Δτ_max: ``increment_scale``, or by default ``decision_steps``
        (the 50 N·m/s rate limit of 0.02 s decisions kept at every control step)."""
        return float(self.decision_steps if self.increment_scale is None else self.increment_scale)

    @property
    def decision_dt(self) -> float:
        return self.substeps * self.control_dt


TERMS = ("force", "avoidance", "yaw", "squeeze", "collision", "completion", "discomfort", "comfort", "social")
LOG_KEYS = {  # per-step records for evaluation and plots: name -> width
    "pose": 3,  # x, y, phi [m, m, rad]
    "velocity": 3,  # xdot, ydot, phidot (world frame) [m/s, rad/s]
    "acceleration": 2,  # (v_new - v_old) / decision_dt [m/s^2]
    "torque": 4,  # wheel torques FL, FR, RL, RR [N m] (0 for the point mass)
    "wheel_speed": 4,  # [rad/s]
    "driving_force": 3,  # B(phi) tau = F_X, F_Y, M_z [N, N, N m]
    "ped_dist": 4,  # centre distances to the 4 nearest pedestrians [m] (inf -> 99)
    "time": 1,  # episode time [s]
}


class NavSim:
    """B navigation episodes advanced together. All arrays are float64 numpy, batch axis first.

    Args:
        settings: :class:`NavSettings`.
        scene: a :class:`idc.envs.scene.Scene`.
        crowd: a crowd from :func:`idc.envs.pedestrians.make_crowd` with the same batch size.
        robot: :class:`idc.envs.fmwr.FMWRParams` (used for the radius in ``adm`` mode too).
        pm: :class:`idc.envs.point_mass.PointMassParams` for ``adm`` mode.
        social_fn: optional callable mapping normalised social features (B, 24) to R_theta (B,) in [-1, 0].
        seed: base seed; env i starts from ``np.random.default_rng([seed, i])``.
    """

    def __init__(self, settings: NavSettings, scene, crowd, robot: fmwr.FMWRParams,
                 pm: point_mass.PointMassParams | None = None, social_fn=None, seed: int = 0):
        self.s = settings
        self.scene = scene
        self.crowd = crowd
        self.robot = robot
        self.pm = pm or point_mass.PointMassParams(radius=robot.radius)
        self.social_fn = social_fn
        B = self.B = settings.batch_size
        if crowd.pos.shape[0] != B:
            raise ValueError(f"crowd batch {crowd.pos.shape[0]} != env batch {B}")
        xmin, ymin, xmax, ymax = scene.bounds
        self.scene_size = np.array([xmax - xmin, ymax - ymin])
        self.obs_dim = {"idc": 33 if settings.yaw_mode == "observe" else 30, "adm": 24}[settings.mode]
        self.act_dim = 4 if settings.mode == "idc" else 2
        self.layout = (observation.ADM_LAYOUT if settings.mode == "adm" else
                       observation.IDC_HEADING_LAYOUT if settings.yaw_mode == "observe" else
                       observation.IDC_LAYOUT)
        self.q = np.zeros((B, 3))
        self.qd = np.zeros((B, 3))
        self.tau = np.zeros((B, 4))
        self.start = np.zeros((B, 2))
        self.goal = np.zeros((B, 2))
        self.t = np.zeros(B)
        self.t_max = np.full(B, settings.t_max)  # per-env time-out [s] (replay episodes set their own)
        self.steps = np.zeros(B, dtype=np.int64)
        self.ped_t = np.zeros(B)  # the crowd's state refers to this time (one update ahead of t)
        self.ped_prev = np.zeros_like(crowd.pos)  # crowd positions one update earlier (for interpolation)
        self.done = np.ones(B, dtype=bool)
        self.outcome = np.zeros(B, dtype=np.int8)  # 0 running, 1 goal, 2 collision, 3 time-out
        self.fast_adm = True  # mode adm: the fast path of a decision's motion (False: the reference loop)
        self.seed(seed)

    # ------------------------------------------------------------------------------------------ seeding
    def seed(self, seed: int) -> None:
        self.rngs = [np.random.default_rng([seed, i]) for i in range(self.B)]

    # ------------------------------------------------------------------------------------------ reset
    def reset(self, env_ids=None, seeds=None) -> None:
        """Start new episodes in ``env_ids`` (default all). ``seeds`` (same length) re-seeds those envs first,
        so the episode is a function of its seed alone."""
        ids = np.arange(self.B) if env_ids is None else np.asarray(env_ids, dtype=np.int64)
        if ids.size == 0:
            return
        if seeds is not None:
            for i, sd in zip(ids, seeds):
                self.rngs[i] = np.random.default_rng(int(sd))
        self.q[ids] = 0.0
        self.qd[ids] = 0.0
        self.tau[ids] = 0.0
        self.t[ids] = 0.0
        self.steps[ids] = 0
        self.done[ids] = False
        self.outcome[ids] = 0
        self.t_max[ids] = self.s.t_max
        if hasattr(self.crowd, "episode_tasks"):
            # data-driven crowds (ZARA replay) choose the episode: the learner takes the removed target
            # agent's start state and goal (MODEL.md §8.7)
            self.crowd.reset(ids, self.rngs, None)
            task = self.crowd.episode_tasks(ids)
            self.start[ids], self.goal[ids] = task["start"], task["goal"]
            self.qd[ids, :2] = task.get("start_vel", 0.0)
            if "t_max" in task:
                self.t_max[ids] = task["t_max"]
        else:
            self._sample_tasks(ids)
            avoid = np.stack([self.start[ids], self.goal[ids]], axis=1)
            self.crowd.reset(ids, self.rngs, avoid)
        self.q[ids, :2] = self.start[ids]
        self.ped_t[ids] = 0.0
        self._advance_crowd(ids)  # keep the crowd one update ahead of the robot clock

    def _sample_tasks(self, ids: np.ndarray) -> None:
        margin = self.robot.radius + 0.15
        for i in ids:
            rng = self.rngs[i]
            if self.s.task == "fixed":
                self.start[i], self.goal[i] = self.s.start, self.s.goal
                continue
            for _ in range(1000):
                a, b = self.scene.sample_free(rng, 2, margin)
                if np.hypot(*(a - b)) >= self.s.min_task_distance:
                    break
            else:
                raise RuntimeError("could not sample a start/goal pair; lower env.min_task_distance")
            self.start[i], self.goal[i] = a, b

    def _advance_crowd(self, ids: np.ndarray) -> None:
        self.ped_prev[ids] = self.crowd.pos[ids]
        if getattr(self.crowd.params, "robot_visible", False) or self.s.respawn_avoid_robot:
            self.crowd.step(ids, self.rngs, robot_pos=self.q[:, :2], robot_vel=self.qd[:, :2])
        else:  # the crowd ignores the robot, so a seed fixes the crowd whatever the policy
            self.crowd.step(ids, self.rngs)
        self.ped_t[ids] += self.s.ped_dt

    # ------------------------------------------------------------------------------------------ crowd
    def pedestrians(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pedestrian positions, velocities (B, N, 2) and mask (B, N) at the robot clock ``t``."""
        vel = self._ped_velocity()
        lag = (self.ped_t - self.t)[:, None, None]
        pos = self.crowd.pos - vel * lag
        return pos, vel, self.crowd.active

    # ------------------------------------------------------------------------------------------ step
    def step(self, action: np.ndarray) -> dict:
        """Advance every running env by one decision. Finished envs stay frozen until :meth:`reset`.

        Args:
            action: (B, 4) torque increments in [-1, 1] (mode idc) or (B, 2) velocity commands in [-1, 1]
                (mode adm). Values outside [-1, 1] are clipped.
        Returns:
            a dict with ``reward`` (B,), ``terms`` {name: (B,) weighted}, ``raw_terms``, ``terminated``,
            ``truncated`` (B,) bool, ``outcome`` (B,) int8 and the per-step ``log`` arrays of :data:`LOG_KEYS`.
        """
        s = self.s
        act = np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64), nan=0.0), -1.0, 1.0)
        run = ~self.done
        vel_before = self.qd[:, :2].copy()
        collided = np.zeros(self.B, dtype=bool)
        if s.mode == "idc":
            # a decision of k control steps sets a target torque_step (default k) increments away; the torque
            # ramps to it linearly, so the rate limit dtau_max per control step (50 N m/s) holds at every control
            # step, and the ramp (a convex combination of two yaw-free torques) stays yaw-free in project mode
            tau_from = self.tau.copy()
            tau_to = fmwr.update_torque(self.robot, self.tau, act, increment_scale=s.torque_step,
                                        yaw_mode=s.yaw_mode)
            tau_to[~run] = tau_from[~run]
        else:
            v_cmd = point_mass.velocity_from_action(self.pm, act)
        peds = None  # the pedestrians at the robot clock, if the motion computed them last
        if s.mode == "adm" and self.fast_adm:
            self._move_adm(run, v_cmd, collided)
        else:
            peds = self._move_control_steps(run, (tau_from, tau_to) if s.mode == "idc" else v_cmd, collided)
        self.steps[run] += 1

        pos, vel = self.q[:, :2], self.qd[:, :2]
        ped_pos, ped_vel, ped_mask = self.pedestrians() if peds is None else peds
        near_idx, near_dist = observation.nearest_k(pos, ped_pos, ped_mask, 4)
        boundary = self.scene.ray_distances(pos)
        reached = (np.hypot(*(self.goal - pos).T) <= s.goal_eps) & ~collided
        target = self.target(pos)
        goal_vec = target - pos
        timeout = (self.t >= self.t_max - 1e-9) & ~collided & ~reached

        raw = {name: np.zeros(self.B) for name in TERMS}
        if s.mode == "idc":
            wrench = fmwr.world_force(self.robot, self.q[:, 2], self.tau)
            F = wrench[:, :2]
            raw["force"] = rewards.force_reward(F, goal_vec, s.F_eps, s.force_variant, vel, s.v_pref)
            near_pos, near_vel, near_mask = _gather4(near_idx, ped_pos, ped_vel)
            raw["avoidance"] = rewards.avoidance_reward(
                pos, vel, F, near_pos, near_vel, near_mask, boundary, d_act=s.d_act,
                d_coll_ped=self.robot.radius + s.r_ped, d_coll_wall=self.robot.radius, F_eps=s.F_eps)
            raw["yaw"] = rewards.yaw_penalty(wrench[:, 2], self.robot.L, self.robot.r, self.robot.tau_max)
            raw["squeeze"] = rewards.squeeze_penalty(self.tau, self.robot.tau_max)
        else:
            wrench = np.zeros((self.B, 3))
        raw["collision"] = rewards.collision_reward(collided)
        raw["completion"] = rewards.completion_reward(reached, collided)
        if s.weights.c_disc > 0:
            dist = np.hypot(ped_pos[..., 0] - pos[:, None, 0], ped_pos[..., 1] - pos[:, None, 1])
            raw["discomfort"] = rewards.discomfort_penalty(dist - self.robot.radius - s.r_ped, ped_mask)
        accel = (vel - vel_before) / s.decision_dt
        if s.weights.c_acc > 0:
            raw["comfort"] = rewards.comfort_penalty(accel, s.a_comfort)
        social_feats = None
        if self.social_fn is not None:
            social_feats = observation.normalise_social(observation.social_features(
                pos, vel, target, boundary, ped_pos, ped_vel, ped_mask, neighbours=near_idx))
            raw["social"] = np.asarray(self.social_fn(social_feats), dtype=np.float64)
        total, weighted = rewards.combine(
            raw, s.weights, {"social": rewards.social_scale(s.decision_dt, EXPERT_DT)})
        # frozen (already finished) envs get no reward
        total = np.where(run, total, 0.0)
        weighted = {k: np.where(run, v, 0.0) for k, v in weighted.items()}

        terminated = run & (collided | reached)
        truncated = run & timeout
        self.outcome[run & reached] = 1
        self.outcome[run & collided] = 2
        self.outcome[truncated] = 3
        self.done |= terminated | truncated

        obs = self._observe(pos, vel, boundary, ped_pos, ped_vel, ped_mask, near_idx, target)
        log = self._log(near_dist, wrench, accel)
        return {"obs": obs, "reward": total, "terms": weighted, "raw_terms": raw, "terminated": terminated,
                "truncated": truncated, "outcome": self.outcome.copy(), "log": log}

    def _move_control_steps(self, run: np.ndarray, motion, collided: np.ndarray):
        """The reference motion of one decision: every control step moves the robot (RK4 for the FMWR with
        the torque ramp ``motion`` = (tau_from, tau_to), or the velocity ``motion`` (B, 2) of the point
        mass), advances the crowd when due and checks walls (swept), pedestrians and the goal. Marks
        ``collided`` in place. Returns :meth:`pedestrians` at the last control step (None if none ran)."""
        s = self.s
        if s.mode == "idc":
            tau_from, tau_to = motion
        else:
            v_cmd = motion
        alive, peds = run.copy(), None
        for j in range(s.substeps):
            if not alive.any():
                break
            a_ids = np.flatnonzero(alive)
            p_old = self.q[a_ids, :2].copy()
            if s.mode == "idc":
                w = (j + 1) / s.substeps
                self.tau[a_ids] = tau_from[a_ids] + w * (tau_to[a_ids] - tau_from[a_ids])
                q, qd = fmwr.step(self.robot, self.q[a_ids], self.qd[a_ids], self.tau[a_ids],
                                  dt=s.control_dt, substeps=s.rk4_substeps)
                self.q[a_ids], self.qd[a_ids] = q, qd
            else:
                self.qd[a_ids, :2] = v_cmd[a_ids]
                self.q[a_ids, :2] += v_cmd[a_ids] * s.control_dt
            self.t[a_ids] += s.control_dt
            due = a_ids[self.t[a_ids] > self.ped_t[a_ids] + 1e-9]  # at an update instant: backward velocity
            if due.size:
                self._advance_crowd(due)
            # contacts at this control instant
            hit_wall, frac = self.scene.sweep_hits(p_old, self.q[a_ids, :2], self.robot.radius)
            if hit_wall.any():  # stop at the contact point: the disc touches the wall, never passes it
                w = a_ids[hit_wall]
                self.q[w, :2] = p_old[hit_wall] + frac[hit_wall, None] * (self.q[w, :2] - p_old[hit_wall])
            peds = self.pedestrians()
            ped_pos, _, mask = peds
            d = np.hypot(ped_pos[a_ids, :, 0] - self.q[a_ids, None, 0], ped_pos[a_ids, :, 1] - self.q[a_ids, None, 1])
            hit_ped = np.any(mask[a_ids] & (d <= self.robot.radius + s.r_ped), axis=1) & s.ped_contact
            hit = hit_wall | hit_ped
            collided[a_ids[hit]] = True
            reached = np.hypot(*(self.q[a_ids, :2] - self.goal[a_ids]).T) <= s.goal_eps
            alive[a_ids[hit | reached]] = False
        return peds

    def _move_adm(self, run: np.ndarray, v_cmd: np.ndarray, collided: np.ndarray) -> None:
        """:meth:`_move_control_steps` for the point mass, one Python iteration per crowd update instead of
        one per control step.

        The move of a decision is one straight segment at a constant velocity, so the robot's positions and
        clocks after every control step are known in advance (cumulative sums: the same sequence of float
        additions as the loop's ``q += v dt``). Between two crowd updates the pedestrians move at constant
        velocity too, so every contact check of the control steps up to the next update (pedestrians, the
        swept wall query of the envs whose whole move can touch a wall, the goal) is one vectorised
        computation; the first contact of each env ends its motion there, and it takes part in no later crowd
        update. The crowd updates themselves (random draws, respawns, a crowd that sees the robot) happen in
        the loop's order for the envs still moving, with the robot where the loop would have it. Same
        episodes to the bit (``tests/envs/test_adm_fast_path.py`` compares against the reference loop).

        The crowd-update schedule (the control steps at which ``t > ped_t``) is computed per env in advance;
        it differs between envs (the first decision after a reset starts with ``ped_t = t + Δt_p``), so the
        segments are cut at the updates of any env, and each update advances the envs due at that step."""
        s = self.s
        J, dt = s.substeps, s.control_dt
        ids = np.flatnonzero(run)
        if ids.size == 0:
            return
        K = ids.size
        v = v_cmd[ids]
        q0 = self.q[ids, :2].copy()  # start of the move (self.q is moved for the crowd updates below)
        # positions and clocks after each control step, as the loop's repeated += would give them
        P = np.cumsum(np.concatenate([q0[:, None], np.broadcast_to((v * dt)[:, None], (K, J, 2))], 1),
                      axis=1)[:, 1:]
        T = np.cumsum(np.concatenate([self.t[ids, None], np.full((K, J), dt)], 1), axis=1)[:, 1:]
        # crowd updates: at control step j when t_j > ped_t (then ped_t += ped_dt), as in _advance_crowd
        # (Python floats are the same IEEE doubles: the same comparisons and sums as numpy's); envs sharing
        # (t, ped_t) share the schedule, and there are few such pairs (an episode's first decision, the rest)
        upd = np.zeros((K, J), dtype=bool)
        groups: dict[tuple[float, float], list[int]] = {}
        for k, key in enumerate(zip(self.t[ids].tolist(), self.ped_t[ids].tolist())):
            groups.setdefault(key, []).append(k)
        for (_, pt), rows in groups.items():
            row = upd[rows[0]]
            for j, tj in enumerate(T[rows[0]].tolist()):
                if tj > pt + 1e-9:
                    row[j] = True
                    pt += s.ped_dt
            upd[rows] = row
        near_wall = self.scene.sweep_hits(q0, q0 + v * (J * dt), self.robot.radius)[0]
        reach = self.robot.radius + s.r_ped if s.ped_contact else -np.inf
        goal = self.goal[ids]
        self.qd[ids, :2] = v
        ped_vel = self._ped_velocity(ids)  # (K, N, 2), rows follow ids
        alive = np.ones(K, dtype=bool)
        end = np.full(K, J - 1)  # the control step at which each env stops
        Pc = P.copy()  # positions with wall contacts applied (P itself is where the crowd sees the robot)
        # segments of control steps between crowd updates (of any env): no env's crowd moves inside one
        starts = [int(j) for j in np.flatnonzero(upd.any(axis=0)) if j > 0]
        for a, b in zip([0, *starts], [*starts, J]):
            ka = np.flatnonzero(alive)
            if ka.size == 0:
                break
            a_ids = ids[ka]
            due = ka[upd[ka, a]]
            if due.size:  # the crowd update of this control step, for the envs still moving, seeing the robot
                self.q[ids[due], :2] = P[due, a]  # where the loop would have it (before any wall contact)
                self._advance_crowd(ids[due])
                ped_vel[due] = self._ped_velocity(ids[due])
            seg = Pc[ka, a:b]  # (k, n, 2)
            hit_wall = np.zeros(seg.shape[:2], dtype=bool)
            wk = np.flatnonzero(near_wall[ka])
            if wk.size:
                cur = P[ka[wk], a:b]
                prev = np.concatenate([(q0[ka[wk], None] if a == 0 else P[ka[wk], a - 1:a]), cur[:, :-1]], axis=1)
                hw, frac = self.scene.sweep_hits(prev.reshape(-1, 2), cur.reshape(-1, 2), self.robot.radius)
                hw, frac = hw.reshape(wk.size, b - a), frac.reshape(wk.size, b - a)
                # stop at the contact point: the disc touches the wall, never passes it
                seg[wk] = np.where(hw[..., None], prev + frac[..., None] * (cur - prev), seg[wk])
                hit_wall[wk] = hw
            lag = self.ped_t[a_ids][:, None] - T[ka, a:b]  # (k, n)
            pp = self.crowd.pos[a_ids][:, None] - ped_vel[ka][:, None] * lag[..., None, None]  # (k, n, N, 2)
            d = np.hypot(pp[..., 0] - seg[..., None, 0], pp[..., 1] - seg[..., None, 1])
            hit = np.any(self.crowd.active[a_ids][:, None] & (d <= reach), axis=-1) | hit_wall
            reached = np.hypot(seg[..., 0] - goal[ka, None, 0], seg[..., 1] - goal[ka, None, 1]) <= s.goal_eps
            stop = hit | reached
            Pc[ka, a:b] = seg
            first = np.argmax(stop, axis=1)
            ended = stop[np.arange(ka.size), first]
            if ended.any():
                e = ka[ended]
                end[e] = a + first[ended]
                collided[ids[e]] = hit[np.flatnonzero(ended), first[ended]]
                alive[e] = False
        r = np.arange(K)
        self.q[ids, :2] = Pc[r, end]
        self.t[ids] = T[r, end]

    def _ped_velocity(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Pedestrian velocities (k, N, 2) between the last two crowd updates of envs ``ids`` (default all)."""
        sel = slice(None) if ids is None else ids
        step = self.crowd.pos[sel] - self.ped_prev[sel]
        vel = step / self.s.ped_dt
        # A respawned pedestrian jumps; it is simply at its new place, with its own velocity.
        jumped = np.einsum("bnk,bnk->bn", step, step) > (JUMP_SPEED * self.s.ped_dt) ** 2
        return np.where(jumped[..., None], self.crowd.vel[sel], vel)

    # ------------------------------------------------------------------------------------------ views
    def observe(self) -> np.ndarray:
        """The current (normalised) policy state, (B, obs_dim)."""
        pos, vel = self.q[:, :2], self.qd[:, :2]
        ped_pos, ped_vel, ped_mask = self.pedestrians()
        return self._observe(pos, vel, self.scene.ray_distances(pos), ped_pos, ped_vel, ped_mask)

    def target(self, pos: np.ndarray | None = None) -> np.ndarray:
        """(B, 2) what the state's goal vector points at: the goal, or with ``guidance="route"`` the scene's
        route target (:meth:`idc.envs.scene.Scene.route`, the corner waypoint while the straight path to the
        goal is blocked for a disc of the robot's radius + 0.3 m)."""
        pos = self.q[:, :2] if pos is None else pos
        if self.s.guidance == "route":
            return self.scene.route(pos, self.goal, clearance=self.robot.radius + 0.3)
        return self.goal

    def _observe(self, pos, vel, boundary, ped_pos, ped_vel, ped_mask, near_idx=None,
                 target=None) -> np.ndarray:
        goal = self.target(pos) if target is None else target
        if self.s.mode == "adm":
            return observation.adm_state(pos, goal, boundary, ped_pos, ped_vel, ped_mask, self.scene_size,
                                         neighbours=near_idx)
        heading = {}
        if self.s.yaw_mode == "observe":
            heading = {"phi": self.q[:, 2], "omega": self.qd[:, 2]}
        return observation.robot_state(pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, self.tau,
                                       self.scene_size, self.robot.tau_max, neighbours=near_idx, **heading)

    def log(self) -> dict[str, np.ndarray]:
        ped_pos, _, ped_mask = self.pedestrians()
        _, dist = observation.nearest_k(self.q[:, :2], ped_pos, ped_mask, 4)
        wrench = (fmwr.world_force(self.robot, self.q[:, 2], self.tau) if self.s.mode == "idc"
                  else np.zeros((self.B, 3)))
        return self._log(dist, wrench, np.zeros((self.B, 2)))

    def _log(self, dist, wrench, accel) -> dict[str, np.ndarray]:
        if self.s.mode == "idc":
            wheel = fmwr.inverse_kinematics(self.robot, _body_twist(self.q[:, 2], self.qd))
        else:
            wheel = np.zeros((self.B, 4))
        return {
            "pose": self.q.copy(),
            "velocity": self.qd.copy(),
            "acceleration": accel,
            "torque": self.tau.copy(),
            "wheel_speed": wheel,
            "driving_force": wrench,
            "ped_dist": np.where(np.isfinite(dist), dist, 99.0),
            "time": self.t[:, None].copy(),
        }


def _gather4(idx, ped_pos, ped_vel):
    """Positions, velocities (B, 4, 2) and mask (B, 4) of the 4 nearest pedestrians (``idx`` from
    ``observation.nearest_k``; padded slots masked)."""
    valid = idx >= 0
    if ped_pos.shape[1] == 0:
        z = np.zeros((idx.shape[0], 4, 2))
        return z, z.copy(), valid
    rows = np.arange(idx.shape[0])[:, None]
    safe = np.where(valid, idx, 0)
    return ped_pos[rows, safe], ped_vel[rows, safe], valid


def _body_twist(phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """World-frame qdot (B, 3) -> body twist (vx, vy, omega)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * qd[:, 0] + s * qd[:, 1], -s * qd[:, 0] + c * qd[:, 1], qd[:, 2]], axis=1)
