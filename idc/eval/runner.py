"""Seeded, paired evaluation episodes on :class:`idc.envs.nav_core.NavSim` (MODEL.md §11.1).

* **Pairing.** Episode k of a cell (condition, scene; :mod:`idc.eval.conditions`) gets the k-th fair seed of
  the cell (:func:`idc.eval.fairness.fair_seeds`) through ``sim.reset(ids, seeds=...)``, or in a replay cell
  the k-th fair recorded episode (queued on the replay crowd). Every policy faces the same seeds. In the blind
  and replay conditions the crowd ignores the robot, so the same seed gives the same task and the same crowd
  for every policy; in the reactive condition the pedestrians step aside for the robot, so only the task and
  the initial crowd are shared.
* **Batching.** A :class:`ChunkJob` holds up to ``eval.batch_size`` consecutive episodes of one (scene,
  policy); they are stepped together in one simulator, and a slot whose episode ends starts the chunk's next
  episode. The chunking depends on the config only, never on the number of workers, so a parallel run gives
  exactly the rows of a sequential one (each env draws from its own generator; batched policy calls see the
  same batches either way).
* **Logs.** Every decision's ``log`` of ``sim.step`` (pose, velocity, torque, wheel speeds, driving force,
  distances to the 4 nearest pedestrians, time) is kept per episode and reduced to one row of
  :func:`idc.report.metrics.episode_metrics`; the first ``record`` episodes also keep the full trace with the
  pedestrians' positions (``sim.pedestrians()``) for figures and GIFs.
* **Computation time per decision** (Table 1): for one decision of each env every ``eval.timing_period``
  simulated seconds (0.2 s: every 10th FMWR decision, every ADM decision), the wall-clock time of
  assembling that one robot's state (:class:`EnvView`, the single-env equivalent of ``sim.observe()``) plus
  the policy's forward pass on it (``policy.act``), single-threaded, in :func:`time.perf_counter` seconds.
  The actions actually applied come from the batched call on the same state (identical for these
  deterministic policies), so timing never changes the episodes. Only the first ``eval.timing_episodes``
  episodes of each (cell, policy) are timed (the timing is the evaluation's largest overhead). The thread CPU time of the same calls is
  reported beside it (``decision_cpu_ms``): on a shared machine the wall clock includes preemption.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from idc.envs.nav_core import NavSim
from idc.envs.task import Outcome
from idc.eval.policies import Learned, PolicySpec, apply_settings, make_policy
from idc.report import metrics

TRACE_KEYS = ("pose", "velocity", "acceleration", "torque", "wheel_speed", "driving_force", "ped_dist", "time")


def episode_seed(base: int, scene: str, k: int) -> int:
    """The seed of episode k in ``scene``: a function of (eval.seed, scene name, k) only."""
    ss = np.random.SeedSequence([int(base) & 0xFFFFFFFF, zlib.crc32(scene.encode()), int(k)])
    return int(ss.generate_state(1, np.uint64)[0])


# ------------------------------------------------------------------------------------------ one-env view
class EnvView:
    """Env ``i`` of a :class:`NavSim` seen as a one-env simulator (read-only slices of its arrays).

    It has what policies and ``observe()`` read (``q, qd, tau, goal, start, t, s, scene, robot, pm, layout,
    obs_dim, act_dim, pedestrians()``), and reuses NavSim's own state-assembly code on the slices, so a
    timed single-robot decision runs exactly the code of the batched one.
    """

    observe = NavSim.observe
    _observe = NavSim._observe
    target = NavSim.target
    pedestrians = NavSim.pedestrians

    def __init__(self, sim: NavSim, i: int):
        sl = slice(i, i + 1)
        self.B = 1
        self.s, self.scene, self.robot, self.pm = sim.s, sim.scene, sim.robot, sim.pm
        self.body = sim.body  # the robot kind's pieces (idc.envs.nav_core.ROBOTS)
        self.layout, self.obs_dim, self.act_dim, self.scene_size = sim.layout, sim.obs_dim, sim.act_dim, \
            sim.scene_size
        self.q, self.qd, self.tau = sim.q[sl], sim.qd[sl], sim.tau[sl]
        self.goal, self.start, self.t = sim.goal[sl], sim.start[sl], sim.t[sl]
        self.ped_t, self.ped_prev = sim.ped_t[sl], sim.ped_prev[sl]
        c = sim.crowd
        self.crowd = SimpleNamespace(pos=c.pos[sl], vel=c.vel[sl], active=c.active[sl], params=c.params)


def time_decision(sim: NavSim, i: int, policy) -> tuple[float, float]:
    """(wall-clock, thread CPU) seconds to assemble env i's state and run the policy on it (one robot, one
    decision). The CPU time is what the decision costs when the machine is shared with other work."""
    c0, t0 = time.thread_time(), time.perf_counter()
    view = EnvView(sim, i)
    policy.act(view, view.observe())
    return time.perf_counter() - t0, time.thread_time() - c0


# ------------------------------------------------------------------------------------------ jobs
@dataclass(frozen=True)
class ChunkJob:
    """Consecutive episodes ``episodes`` (indices k) of one (scene, policy), stepped in one batch."""

    cfg: object  # the cell's Config (idc.eval.conditions.Cell.cfg)
    scene: str
    spec: PolicySpec
    episodes: tuple[int, ...]
    seeds: tuple[int, ...]
    batch_size: int
    record: frozenset = field(default_factory=frozenset)  # episode indices whose full trace is kept
    timing_period: float = 0.2  # simulated seconds between timed decisions of an env; 0 = off
    condition: str = "reactive"
    replay: object = None  # replay cells: the ReplayData of exactly these episodes, in order
    box: tuple | None = None  # replay cells: the walkable box
    timed: frozenset = field(default_factory=frozenset)  # episode indices whose decisions are timed

    @property
    def cost(self) -> float:
        """A rough relative cost for scheduling (control steps per decision × episodes × pedestrians)."""
        steps = 1.0 / self.cfg.env.control_dt if self.spec.mode == "idc" else 1.0 / self.cfg.env.adm_decision_dt
        return len(self.episodes) * steps * self.cfg.scene.t_max * (1 + self.cfg.scene.n_pedestrians / 10)


@dataclass
class EpisodeResult:
    row: dict  # one row of episodes.csv
    trace: dict | None = None  # arrays of the whole episode (recorded episodes only)


def scene_config(cfg, scene: str, sections, condition: str = "reactive"):
    """The Config of the simulated cell (condition, scene) (:func:`idc.eval.conditions.cell_config`;
    ``sections``: :func:`idc.stages.sections.eval_sections`)."""
    from idc.eval.conditions import cell_config

    return cell_config(cfg, condition, scene, sections)


def _as_cells(cfg, cells):
    """Cells, or a {scene: Config} mapping as cells with the plain seeds :func:`episode_seed` (no fairness
    filter; for benchmarks and tests that build their own configs)."""
    if not isinstance(cells, dict):
        return list(cells)
    from idc.eval.conditions import Cell

    e = cfg.eval
    return [Cell("reactive" if c.crowd.robot_visible else "blind", s, c,
                 tuple(episode_seed(e.seed, s, k) for k in range(e.repeats))) for s, c in cells.items()]


def plan_jobs(cfg, cells, specs: list[PolicySpec]) -> list[ChunkJob]:
    """Every (cell, policy) split into chunks of ``eval.batch_size`` episodes, heaviest chunks first
    (``cells``: :class:`idc.eval.conditions.Cell` list, or {scene: Config})."""
    e = cfg.eval
    cells = _as_cells(cfg, cells)
    # the figure-free path keeps no traces
    record = frozenset(range(max(e.figure_episode + 1, e.closeups))) if (e.figures or e.gif) else frozenset()
    timed = frozenset(range(e.timing_episodes))
    jobs = []
    for cell in cells:
        n = len(cell.seeds)
        for a in range(0, n, e.batch_size):
            ks = tuple(range(a, min(a + e.batch_size, n)))
            data = cell.replay_data(ks)
            for spec in specs:
                jobs.append(ChunkJob(cell.cfg, cell.scene, spec, ks, tuple(cell.seeds[k] for k in ks), e.batch_size,
                                     record & frozenset(ks), e.timing_period, cell.condition, data, cell.box,
                                     timed & frozenset(ks)))
    order = sorted(range(len(jobs)), key=lambda j: -jobs[j].cost)
    return [jobs[j] for j in order]


def build_sim(job: ChunkJob, batch_size: int):
    from idc.eval.conditions import make_sim

    cfg = apply_settings(job.cfg, job.spec.settings)
    return make_sim(cfg, batch_size, job.spec.mode, job.replay, job.box), cfg


def check_learned(cells, specs: list[PolicySpec]) -> None:
    """Build a one-env simulator per (cell, learned policy) and check that the policy fits it, so a
    mismatched file fails before any episode runs (:class:`idc.eval.policies.PolicyFileError`)."""
    for cell in (cells.values() if isinstance(cells, dict) else cells):
        if isinstance(cells, dict):
            from idc.eval.conditions import Cell

            cell = Cell("reactive", cell.scene.name, cell, (0,))
        for spec in specs:
            if spec.kind == "learned":
                job = ChunkJob(cell.cfg, cell.scene, spec, (0,), (0,), 1, condition=cell.condition,
                               replay=cell.replay_data((0,)), box=cell.box)
                make_policy(spec).check(build_sim(job, 1)[0])


def run_chunk(job: ChunkJob) -> list[EpisodeResult]:
    """Run the episodes of ``job``; results in the order of ``job.episodes``."""
    n = len(job.episodes)
    B = min(job.batch_size, n)
    sim, cfg = build_sim(job, B)
    policy = make_policy(job.spec)
    if isinstance(policy, Learned):
        policy.check(sim)
    queue = list(range(n))
    slot = np.full(B, -1)
    buf: list[dict | None] = [None] * B
    results: list[EpisodeResult | None] = [None] * n

    def snapshot(ids, log):
        ped_pos, _, ped_mask = sim.pedestrians()
        for i in ids:
            b = buf[i]
            for key in TRACE_KEYS:
                b[key].append(log[key][i].copy())
            if b["peds"] is not None:
                b["peds"].append(ped_pos[i].copy())
                b["mask"].append(ped_mask[i].copy())

    def start(ids):
        ids = list(ids)[: len(queue)]  # more free slots than episodes left: the rest stay idle
        if not ids:
            return []
        js = [queue.pop(0) for _ in ids]
        if job.replay is not None:  # the chunk's replay data holds exactly its episodes, in order
            sim.crowd.queue(np.array(ids), js)
        sim.reset(np.array(ids), seeds=[job.seeds[j] for j in js])
        policy.reset(np.array(ids))
        for i, j in zip(ids, js):
            slot[i] = j
            rec = job.episodes[j] in job.record
            buf[i] = {**{k: [] for k in TRACE_KEYS}, "times": [], "peds": [] if rec else None,
                      "mask": [] if rec else None, "timed": job.episodes[j] in job.timed}
        snapshot(ids, sim.log())
        return ids

    every = max(1, round(job.timing_period / sim.s.decision_dt)) if job.timing_period > 0 else 0
    start(list(range(B)))
    sim.done[slot < 0] = True
    obs = sim.observe()
    while not sim.done.all():
        running = np.flatnonzero(~sim.done)
        if every:
            for i in running[sim.steps[running] % every == 0]:
                if buf[i]["timed"]:
                    buf[i]["times"].append(time_decision(sim, i, policy))
        out = sim.step(policy.act(sim, obs))
        obs = out["obs"]
        snapshot(running, out["log"])
        ended = [i for i in running if sim.done[i]]
        for i in ended:
            results[slot[i]] = _finish(job, cfg, sim, i, int(slot[i]), buf[i])
            slot[i], buf[i] = -1, None
        fresh = start(ended)
        if fresh:
            obs = obs.copy()
            obs[fresh] = sim.observe()[fresh]
    return results  # type: ignore[return-value]


def _finish(job: ChunkJob, cfg, sim: NavSim, i: int, j: int, b: dict) -> EpisodeResult:
    arr = {k: np.stack(b[k]) for k in TRACE_KEYS}
    outcome = Outcome.label_of(sim.outcome[i])
    t = arr["time"][:, 0]
    dist = np.where(arr["ped_dist"] >= 99.0, np.inf, arr["ped_dist"])
    idc_mode = job.spec.mode == "idc"
    r_r, r_p = cfg.robot.radius, cfg.env.r_ped
    row = {"policy": job.spec.name, "condition": job.condition, "scene": job.scene, "crowd": cfg.crowd.kind.value,
           "robot": "fmwr" if idc_mode else "point_mass", "episode": job.episodes[j], "seed": job.seeds[j]}
    row.update(metrics.episode_metrics(
        t=t, pos=arr["pose"][:, :2], vel=arr["velocity"][:, :2], outcome=outcome, goal=sim.goal[i],
        torques=arr["torque"] if idc_mode else None, wheel_speeds=arr["wheel_speed"] if idc_mode else None,
        ped_dist=dist, decision_times=[w for w, _ in b["times"]] if b["times"] else None, dt_log=cfg.eval.dt_log,
        r_robot=r_r, r_ped=r_p, goal_eps=cfg.env.goal_eps))
    hit_ped = outcome == "collision" and np.isfinite(dist[-1]).any() and dist[-1].min() <= r_r + r_p + 1e-9
    cpu = np.asarray([c for _, c in b["times"]]) * 1e3
    row["decision_cpu_ms"] = float(cpu.mean()) if cpu.size else float("nan")
    row["decision_cpu_ms_p95"] = float(np.percentile(cpu, 95)) if cpu.size else float("nan")
    row["collision_with"] = ("pedestrian" if hit_ped else "wall") if outcome == "collision" else ""
    row.update({"start_x": sim.start[i, 0], "start_y": sim.start[i, 1],
                "goal_x": sim.goal[i, 0], "goal_y": sim.goal[i, 1]})
    trace = None
    if b["peds"] is not None:
        trace = {**arr, "t": t, "ped_pos": np.stack(b["peds"]), "ped_mask": np.stack(b["mask"]),
                 "start": sim.start[i].copy(), "goal": sim.goal[i].copy(), "outcome": outcome,
                 "walls": np.asarray(sim.scene.walls), "robot_radius": r_r, "ped_radius": r_p,
                 "mode": job.spec.mode, "tau_max": cfg.robot.tau_max, "policy": job.spec.name,
                 "scene": job.scene, "condition": job.condition, "episode": job.episodes[j],
                 "seed": job.seeds[j]}
    return EpisodeResult(row, trace)
