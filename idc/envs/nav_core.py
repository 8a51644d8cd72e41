"""The batched navigation simulator in numpy: robot model + crowd + scene + rewards (no torch).

:class:`NavSim` holds B independent episodes and advances them together. It composes the pure pieces:
``fmwr`` / ``point_mass`` (robot), ``pedestrians`` (crowd), ``scene`` (walls, ray casts, swept contacts),
``task`` (start/goal sampling, termination, the :class:`~idc.envs.task.Outcome` codes), ``observation``
(state vectors and their layouts) and ``rewards`` (the registered named terms, evaluated on a
:class:`~idc.envs.rewards.StepBatch` of each decision). It takes parameter objects, never a config
(:mod:`idc.params` builds them). The torchrl env (:mod:`idc.envs.nav_env`)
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
  by a swept-disc test from the old to the new position, so nothing tunnels through a wall. The motion of a
  decision is one compiled loop for both robots (:mod:`idc.sim.motion`), called once per crowd update.

Randomness: env i draws from its own ``np.random.Generator``; :meth:`NavSim.reset` can re-seed chosen envs,
so an evaluation episode with seed s sees the same task and initial crowd whatever the policy. The whole crowd
is the same only when it ignores the robot (``robot_visible=false``: the evaluation's blind and replay
conditions); the evaluation's reactive crowd (``conf/crowd/social_force.yaml``) steps aside for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from idc.envs import observation, rewards, task
from idc.envs.task import Outcome
from idc.errors import require
from idc.sim import fmwr, motion, point_mass

EXPERT_DT = rewards.EXPERT_DT  # s, the sampling interval of the IRL reward R_theta (MODEL.md §7.6)
JUMP_SPEED = 4.0  # m/s: a pedestrian displacement faster than this between two updates is a respawn


@dataclass(frozen=True)
class NavSettings:
    """Plain values the simulator needs (built from the config by :func:`idc.params.make_sim`)."""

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

    def __post_init__(self) -> None:
        require(self.mode in ("idc", "adm"), f"NavSettings.mode must be 'idc' or 'adm', got {self.mode!r}")
        require(isinstance(self.batch_size, int) and self.batch_size >= 1,
                f"NavSettings.batch_size must be an integer >= 1, got {self.batch_size}")
        for name in ("control_dt", "ped_dt", "adm_decision_dt", "t_max"):
            require(getattr(self, name) > 0, f"NavSettings.{name} must be > 0 s, got {getattr(self, name)}")
        for name in ("decision_steps", "rk4_substeps"):
            v = getattr(self, name)
            require(isinstance(v, int) and v >= 1, f"NavSettings.{name} must be an integer >= 1, got {v}")
        require(self.control_dt <= self.ped_dt, f"NavSettings: the control step control_dt={self.control_dt} s "
                f"is longer than the pedestrian update ped_dt={self.ped_dt} s")
        if self.mode == "adm":
            require(self.control_dt <= self.adm_decision_dt, f"NavSettings: the control step control_dt="
                    f"{self.control_dt} s is longer than the decision step adm_decision_dt={self.adm_decision_dt} s")
        require(self.r_ped >= 0 and self.goal_eps >= 0,
                f"NavSettings: r_ped={self.r_ped} and goal_eps={self.goal_eps} must be >= 0")
        require(self.increment_scale is None or self.increment_scale > 0,
                f"NavSettings.increment_scale must be None or > 0, got {self.increment_scale}")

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


#: the built-in reward terms (a simulator's own list, with any registered later, is ``NavSim.term_names``)
TERMS = ("force", "avoidance", "yaw", "squeeze", "collision", "completion", "discomfort", "comfort", "social",
         "time_cost")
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


class Robot:
    """What :class:`NavSim` needs of a robot kind (one small class per kind, :data:`ROBOTS`): its action
    width, its motion-kernel kind and command (:meth:`command`), its driving force (:meth:`wrench`), its
    policy state (:meth:`observe`) and its wheel speeds for the log (:meth:`wheels`)."""

    mode: str = ""
    act_dim: int = 0
    kernel: int = -1  # the robot kind of idc.sim.motion.control_steps

    def __init__(self, settings: NavSettings, params: fmwr.FMWRParams, pm: point_mass.PointMassParams):
        self.s, self.params, self.pm = settings, params, pm
        self.layout = observation.policy_layout(settings.mode, settings.yaw_mode)

    def command(self, sim: NavSim, act: np.ndarray, run: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tau_from, tau_to, v_cmd)`` of the kernel for the clipped action ``act`` of the envs ``run``."""
        raise NotImplementedError

    def wrench(self, sim: NavSim, rows=slice(None)) -> np.ndarray | None:
        """The world-frame driving force (F_X, F_Y, M_z) (n, 3), or None for a robot without one."""
        return None

    def observe(self, sim: NavSim, pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, near_idx,
                rows=slice(None)) -> np.ndarray:
        raise NotImplementedError

    def wheels(self, sim: NavSim, rows=slice(None)) -> np.ndarray:
        """Wheel speeds (n, 4) [rad/s] for the log."""
        return np.zeros((len(sim.q[rows]), 4))


class FMWRRobot(Robot):
    """The four-mecanum-wheel robot: torque increments, RK4 of the Lagrangian model (mode ``idc``)."""

    mode, act_dim, kernel = "idc", 4, motion.FMWR

    def command(self, sim, act, run):
        # a decision of k control steps sets a target torque_step (default k) increments away; the torque
        # ramps to it linearly, so the rate limit dtau_max per control step (50 N m/s) holds at every control
        # step, and the ramp (a convex combination of two yaw-free torques) stays yaw-free in project mode
        tau_from = sim.tau.copy()
        tau_to = fmwr.update_torque(self.params, sim.tau, act, increment_scale=self.s.torque_step,
                                    yaw_mode=self.s.yaw_mode)
        tau_to[~run] = tau_from[~run]
        return tau_from, np.ascontiguousarray(tau_to), np.zeros((sim.B, 2))

    def wrench(self, sim, rows=slice(None)):
        return fmwr.world_force(self.params, sim.q[rows, 2], sim.tau[rows])

    def observe(self, sim, pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, near_idx, rows=slice(None)):
        heading = {}
        if self.s.yaw_mode == "observe":
            heading = {"phi": sim.q[rows, 2], "omega": sim.qd[rows, 2]}
        return observation.robot_state(pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, sim.tau[rows],
                                       sim.scene_size, self.params.tau_max, neighbours=near_idx, **heading)

    def wheels(self, sim, rows=slice(None)):
        return fmwr.inverse_kinematics(self.params, _body_twist(sim.q[rows, 2], sim.qd[rows]))


class PointMassRobot(Robot):
    """The ADM-RL point mass: velocity commands held over the decision (mode ``adm``)."""

    mode, act_dim, kernel = "adm", 2, motion.POINT_MASS

    def command(self, sim, act, run):
        z4 = np.zeros((sim.B, 4))
        return z4, z4, np.ascontiguousarray(point_mass.velocity_from_action(self.pm, act), dtype=np.float64)

    def observe(self, sim, pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, near_idx, rows=slice(None)):
        return observation.adm_state(pos, goal, boundary, ped_pos, ped_vel, ped_mask, sim.scene_size,
                                     neighbours=near_idx)


#: robot kind of each ``NavSettings.mode``
ROBOTS: dict[str, type[Robot]] = {r.mode: r for r in (FMWRRobot, PointMassRobot)}


class NavSim:
    """B navigation episodes advanced together. All arrays are float64 numpy, batch axis first.

    Args:
        settings: :class:`NavSettings`.
        scene: a :class:`idc.sim.scene.Scene`.
        crowd: a crowd from :func:`idc.sim.crowd.make_crowd` with the same batch size.
        robot: :class:`idc.sim.fmwr.FMWRParams` (used for the radius in ``adm`` mode too).
        pm: :class:`idc.sim.point_mass.PointMassParams` for ``adm`` mode.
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
        self.reward_terms = rewards.reward_terms()  # the named terms of rewards.py, fixed at construction
        self.term_names = tuple(t.name for t in self.reward_terms)
        B = self.B = settings.batch_size
        if crowd.pos.shape[0] != B:
            raise ValueError(f"crowd batch {crowd.pos.shape[0]} != env batch {B}")
        xmin, ymin, xmax, ymax = scene.bounds
        self.scene_size = np.array([xmax - xmin, ymax - ymin])
        self.body = ROBOTS[settings.mode](settings, robot, self.pm)  # the robot kind's pieces
        self.layout = self.body.layout
        self.obs_dim = self.layout.dim
        self.act_dim = self.body.act_dim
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
        self.outcome = np.full(B, Outcome.RUNNING, dtype=np.int8)  # an idc.envs.task.Outcome per env
        # a crowd with compiled updates (kernel_state / kernel_params / finish_update) is advanced inside the
        # motion kernel; any other crowd between its calls
        self._inline = callable(getattr(crowd, "kernel_state", None))
        self._crowd_sees_robot = bool(getattr(crowd.params, "robot_visible", False) or settings.respawn_avoid_robot)
        self._reached = np.zeros(crowd.pos.shape[:2], dtype=bool)  # kernel work space of the crowd updates
        self._deepest = np.zeros(B)
        self._scratch = np.zeros((8, crowd.pos.shape[1]))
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
        self.outcome[ids] = Outcome.RUNNING
        self.t_max[ids] = self.s.t_max
        if hasattr(self.crowd, "episode_tasks"):
            # data-driven crowds (ZARA replay) choose the episode: the learner takes the removed target
            # agent's start state and goal (MODEL.md §8.7)
            self.crowd.reset(ids, self.rngs, None)
            ep = self.crowd.episode_tasks(ids)
            self.start[ids], self.goal[ids] = ep["start"], ep["goal"]
            self.qd[ids, :2] = ep.get("start_vel", 0.0)
            if "t_max" in ep:
                self.t_max[ids] = ep["t_max"]
        else:
            self._sample_tasks(ids)
            avoid = np.stack([self.start[ids], self.goal[ids]], axis=1)
            self.crowd.reset(ids, self.rngs, avoid)
        self.q[ids, :2] = self.start[ids]
        self.ped_t[ids] = 0.0
        self._advance_crowd(ids)  # keep the crowd one update ahead of the robot clock

    def _sample_tasks(self, ids: np.ndarray) -> None:
        task.sample_tasks(self.scene, self.rngs, ids, self.start, self.goal, mode=self.s.task,
                          fixed_start=self.s.start, fixed_goal=self.s.goal,
                          min_distance=self.s.min_task_distance, margin=self.robot.radius + 0.15)

    def _advance_crowd(self, ids: np.ndarray) -> None:
        self.ped_prev[ids] = self.crowd.pos[ids]
        if self._crowd_sees_robot:
            self.crowd.step(ids, self.rngs, robot_pos=self.q[:, :2], robot_vel=self.qd[:, :2])
        else:  # the crowd ignores the robot, so a seed fixes the crowd whatever the policy
            self.crowd.step(ids, self.rngs)
        self.ped_t[ids] += self.s.ped_dt

    # ------------------------------------------------------------------------------------------ crowd
    def pedestrians(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pedestrian positions, velocities (B, N, 2) and mask (B, N) at the robot clock ``t``."""
        pos, vel = np.empty_like(self.crowd.pos), np.empty_like(self.crowd.pos)
        motion.pedestrians_at(self.crowd.pos, self.ped_prev, self.crowd.vel, self.ped_t, self.t, self.s.ped_dt,
                              (JUMP_SPEED * self.s.ped_dt) ** 2, pos, vel)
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
        run = ~self.done
        vel_before = self.qd[:, :2].copy()
        collided = self.move(action)
        self.steps[run] += 1

        pos, vel = self.q[:, :2], self.qd[:, :2]
        ped_pos, ped_vel, ped_mask = self.pedestrians()
        near_idx, near_dist = observation.nearest_k(pos, ped_pos, ped_mask, 4)
        boundary = self.scene.ray_distances(pos)
        reached = task.goal_reached(pos, self.goal, s.goal_eps) & ~collided
        target = self.target(pos)
        timeout = task.timed_out(self.t, self.t_max) & ~collided & ~reached

        wrench = self.body.wrench(self)
        accel = (vel - vel_before) / s.decision_dt
        batch = rewards.StepBatch(
            s=s, robot=self.robot, pos=pos, vel=vel, target=target, tau=self.tau,
            wrench=wrench, boundary=boundary, ped_pos=ped_pos, ped_vel=ped_vel,
            ped_mask=ped_mask, near_idx=near_idx, collided=collided, reached=reached, accel=accel,
            social_fn=self.social_fn)
        w = s.weights.by_term()
        raw, scales = rewards.evaluate_terms(batch, w, self.reward_terms)
        total, weighted = rewards.combine(raw, w, scales)
        # frozen (already finished) envs get no reward
        total = np.where(run, total, 0.0)
        weighted = {k: np.where(run, v, 0.0) for k, v in weighted.items()}

        terminated, truncated = task.terminate(run, collided, reached, timeout, self.outcome)
        self.done |= terminated | truncated

        obs = self._observe(pos, vel, boundary, ped_pos, ped_vel, ped_mask, near_idx, target)
        log = self._log(near_dist, np.zeros((self.B, 3)) if wrench is None else wrench, accel)
        return {"obs": obs, "reward": total, "terms": weighted, "raw_terms": raw, "terminated": terminated,
                "truncated": truncated, "outcome": self.outcome.copy(), "log": log}

    def move(self, action: np.ndarray) -> np.ndarray:
        """The physics of one decision for the running envs (no reward, termination or observation): the
        action becomes the robot's command, then the control steps move robot and crowd and find contacts.
        Returns ``collided`` (B,) bool; :meth:`step` builds on it."""
        act = np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64), nan=0.0), -1.0, 1.0)
        run = ~self.done
        collided = np.zeros(self.B, dtype=bool)
        self._move(run, collided, *self.body.command(self, act, run))
        return collided

    def _move(self, run: np.ndarray, collided: np.ndarray, tau_from, tau_to, v_cmd) -> None:
        """The motion of one decision (:func:`idc.sim.motion.control_steps`): every control step moves the
        robot (RK4 for the FMWR with the torque ramp ``tau_from`` → ``tau_to``, or the point mass at ``v_cmd``
        (B, 2)), advances the crowd when due and checks walls (swept), pedestrians and the goal. Marks
        ``collided`` in place. One compiled call per crowd update."""
        s, B = self.s, self.B
        alive = run.copy()
        pending = np.zeros(B, dtype=bool)
        j_next = np.zeros(B, dtype=np.int64)
        due = np.zeros(B, dtype=bool)
        p_old = np.zeros((B, 2))
        reach = self.robot.radius + s.r_ped if s.ped_contact else -1.0
        consts = self.robot._kernel_args
        walls = self.scene.wall_rows
        jump2 = (JUMP_SPEED * s.ped_dt) ** 2
        inline = self._inline
        crowd_args = self._crowd_args()
        while True:
            n_due = motion.control_steps(
                self.body.kernel, s.substeps, alive, pending, j_next, due, collided,
                self.q, self.qd, self.tau, tau_from, tau_to, v_cmd, self.t, self.ped_t, p_old, s.control_dt,
                *consts, s.rk4_substeps, self.crowd.pos, self.ped_prev, self.crowd.vel, self.crowd.active,
                s.ped_dt, jump2, walls, self.robot.radius, reach, self.goal, s.goal_eps, inline, *crowd_args)
            if n_due == 0:
                return
            ids = np.flatnonzero(due)
            if inline:  # the kernel moved the crowd; its random events (new goals, escapes) are drawn here
                self.crowd.finish_update(ids, self._reached[ids], self._deepest[ids], self.rngs,
                                         self.q[:, :2] if self._crowd_sees_robot else None)
            else:
                self._advance_crowd(ids)

    def _crowd_args(self) -> tuple:
        """The crowd's arguments of :func:`idc.sim.motion.control_steps` after ``inline``: the social-force
        crowd's arrays and parameters (it is advanced inside the kernel), or placeholders of the same types."""
        if self._inline:
            st = self.crowd.kernel_state()  # pos, vel (passed already), goal, via, via_point, v0, W, R
            return (*st[2:], bool(self.crowd.params.robot_visible), *self.crowd.kernel_params(), self._reached,
                    self._deepest, 0.5 * self.crowd.radius, self._scratch)
        z3, z2 = np.zeros((1, 1, 2)), np.zeros((1, 1))
        return (z3, np.zeros((1, 1), dtype=bool), z3, z2, self.scene.wall_rows, np.zeros((1, 2)), False,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 0.0, self._reached, self._deepest,
                0.0, self._scratch)

    # ------------------------------------------------------------------------------------------ views
    def observe(self, ids=None) -> np.ndarray:
        """The current (normalised) policy state, (B, obs_dim), or of the envs ``ids`` only (len(ids), obs_dim)."""
        rows = slice(None) if ids is None else np.asarray(ids, dtype=np.int64)
        if ids is not None and rows.size == 0:
            return np.zeros((0, self.obs_dim))
        pos, vel = self.q[rows, :2], self.qd[rows, :2]
        ped_pos, ped_vel, ped_mask = (a[rows] for a in self.pedestrians())
        return self._observe(pos, vel, self.scene.ray_distances(pos), ped_pos, ped_vel, ped_mask, rows=rows)

    def target(self, pos: np.ndarray | None = None, rows=slice(None)) -> np.ndarray:
        """(B, 2) what the state's goal vector points at: the goal, or with ``guidance="route"`` the scene's
        route target (:meth:`idc.sim.scene.Scene.route`, the corner waypoint while the straight path to the
        goal is blocked for a disc of the robot's radius + 0.3 m). ``rows``: of those envs only (``pos`` then
        holds their positions)."""
        pos = self.q[rows, :2] if pos is None else pos
        if self.s.guidance == "route":
            return self.scene.route(pos, self.goal[rows], clearance=self.robot.radius + 0.3)
        return self.goal[rows]

    def _observe(self, pos, vel, boundary, ped_pos, ped_vel, ped_mask, near_idx=None,
                 target=None, rows=slice(None)) -> np.ndarray:
        goal = self.target(pos, rows) if target is None else target
        return self.body.observe(self, pos, vel, goal, boundary, ped_pos, ped_vel, ped_mask, near_idx, rows)

    def log(self, ids=None) -> dict[str, np.ndarray]:
        """The :data:`LOG_KEYS` records of the current state (acceleration 0), of all envs or of ``ids``."""
        rows = slice(None) if ids is None else np.asarray(ids, dtype=np.int64)
        if ids is not None and rows.size == 0:
            return {k: np.zeros((0, w)) for k, w in LOG_KEYS.items()}
        ped_pos, _, ped_mask = (a[rows] for a in self.pedestrians())
        _, dist = observation.nearest_k(self.q[rows, :2], ped_pos, ped_mask, 4)
        n = len(dist)
        wrench = self.body.wrench(self, rows)
        wrench = np.zeros((n, 3)) if wrench is None else wrench
        return self._log(dist, wrench, np.zeros((n, 2)), rows)

    def _log(self, dist, wrench, accel, rows=slice(None)) -> dict[str, np.ndarray]:
        q, qd = self.q[rows], self.qd[rows]
        return {
            "pose": q.copy(),
            "velocity": qd.copy(),
            "acceleration": accel,
            "torque": self.tau[rows].copy(),
            "wheel_speed": self.body.wheels(self, rows),
            "driving_force": wrench,
            "ped_dist": np.where(np.isfinite(dist), dist, 99.0),
            "time": self.t[rows, None].copy(),
        }


def _body_twist(phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """World-frame qdot (B, 3) -> body twist (vx, vy, omega)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * qd[:, 0] + s * qd[:, 1], -s * qd[:, 0] + c * qd[:, 1], qd[:, 2]], axis=1)
