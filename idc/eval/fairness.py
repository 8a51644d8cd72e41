"""Fair evaluation episodes: nobody stands on the robot's start or goal when the episode begins.

An episode is *fair* when, at t = 0 and for the first ``horizon`` seconds (1 s) of the crowd's motion, no
active pedestrian comes within ``r_R + r_P + margin`` of the robot's start or of its goal. Pedestrians move
linearly between two crowd updates (the :class:`idc.sim.crowd.Crowd` contract), so the check takes
the exact point-to-segment distance over every update interval, not only the update instants.

* Simulated crowds (conditions ``reactive`` and ``blind``): the crowd of a seed is drawn by
  :meth:`NavSim.reset` and stepped alone for ``horizon`` (a reactive crowd sees the robot standing at its
  start). Episode k tries the seeds :func:`candidate_seed` (base, cell, k, attempt) for attempt = 0, 1, …
  and keeps the first fair one, so the episode set is a function of the config alone and every policy faces
  the same seeds.
* Replay (recorded people): a candidate is a start time in the recording and a start–goal pair across the
  fitted walkable box, along the main flow of the people (the principal axis of their net displacements) or
  across it (alternating); :func:`replay_candidates` draws them from a seeded generator and the fair ones
  are kept in order.

Every rejected candidate is counted with its reason (``start``: someone within the distance of the start;
``goal``: of the goal only), and the counts go into the report.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from idc.errors import IdcError

REASONS = ("start", "goal")


class UnfairError(IdcError):
    """No fair episode can be made (one line naming the scene or file)."""


# ------------------------------------------------------------------------------------------ the check
def _segment_distance(p0: np.ndarray, p1: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance from points q (..., 2) to the segments p0→p1 (..., 2)."""
    d = p1 - p0
    dd = (d * d).sum(-1)
    s = np.clip(((q - p0) * d).sum(-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    c = p0 + s[..., None] * d
    return np.sqrt(((q - c) ** 2).sum(-1))


def min_distance_to(pos: np.ndarray, active: np.ndarray, point: np.ndarray) -> np.ndarray:
    """(B,) the closest any active pedestrian comes to ``point`` (B, 2) over the samples ``pos`` (B, T, n, 2)
    (``active`` (B, T, n)), moving linearly between consecutive samples (inf if nobody is active)."""
    q = point[:, None, None, :]
    d_pt = np.where(active, np.sqrt(((pos - q) ** 2).sum(-1)), np.inf)
    best = d_pt.min(axis=(1, 2), initial=np.inf)
    if pos.shape[1] > 1:
        both = active[:, 1:] & active[:, :-1]
        d_seg = np.where(both, _segment_distance(pos[:, :-1], pos[:, 1:], q), np.inf)
        best = np.minimum(best, d_seg.min(axis=(1, 2), initial=np.inf))
    return best


def blocked(pos: np.ndarray, active: np.ndarray, start: np.ndarray, goal: np.ndarray,
            clearance: float) -> np.ndarray:
    """(B,) reason codes: 0 fair, 1 someone within ``clearance`` of the start, 2 of the goal (only)."""
    code = np.zeros(pos.shape[0], dtype=np.int8)
    code[min_distance_to(pos, active, goal) <= clearance] = 2
    code[min_distance_to(pos, active, start) <= clearance] = 1
    return code


@dataclass
class FairCounts:
    """Candidates drawn for a cell, accepted, and rejected by reason."""

    candidates: int = 0
    accepted: int = 0
    rejected: dict = field(default_factory=lambda: {r: 0 for r in REASONS})

    def add(self, codes: np.ndarray, taken: int) -> None:
        self.candidates += int(codes.size)
        self.accepted += int(taken)
        for k, r in enumerate(REASONS, start=1):
            self.rejected[r] += int((codes == k).sum())

    def as_dict(self) -> dict:
        return {"candidates": self.candidates, "accepted": self.accepted,
                **{f"filtered_{r}": v for r, v in self.rejected.items()}}


# ------------------------------------------------------------------------------------------ crowd futures
def crowd_future(sim, ids: np.ndarray, seeds, horizon: float, queue=None):
    """Reset envs ``ids`` of ``sim`` (a :class:`NavSim`) with ``seeds`` and step their crowd alone for
    ``horizon`` seconds. Returns (pos (k, T, n, 2), active (k, T, n)) at the crowd updates 0, Δt_p, …
    (T = ⌈horizon/Δt_p⌉ + 1) with the robot at its start (it is what a crowd that sees the robot reacts to).

    ``horizon`` may be a scalar or per env (k,); the arrays then run to the longest and the rest is masked.
    ``queue``: episode indices for a replay crowd (:meth:`ReplayCrowd.queue`).
    """
    ids = np.asarray(ids, dtype=np.int64)
    if queue is not None:
        sim.crowd.queue(ids, queue)
    sim.reset(ids, seeds=list(seeds))
    c = sim.crowd
    dt = float(sim.s.ped_dt)
    h = np.broadcast_to(np.asarray(horizon, dtype=np.float64), ids.shape)
    T = int(np.ceil(h.max() / dt - 1e-9)) + 1
    pos = np.empty((ids.size, T, c.n, 2))
    act = np.empty((ids.size, T, c.n), dtype=bool)
    pos[:, 0], act[:, 0] = sim.ped_prev[ids], c.active[ids]  # t = 0 (the reset advanced one update)
    if T > 1:
        pos[:, 1], act[:, 1] = c.pos[ids], c.active[ids]
    visible = bool(getattr(c.params, "robot_visible", False))
    robot = sim.q[:, :2].copy()
    still = np.zeros_like(robot)
    for k in range(2, T):
        if visible:
            c.step(ids, sim.rngs, robot_pos=robot, robot_vel=still)
        else:
            c.step(ids, sim.rngs)
        pos[:, k], act[:, k] = c.pos[ids], c.active[ids]
    steps = np.arange(T)[None, :] * dt
    act &= (steps <= h[:, None] + 1e-9)[..., None]
    return pos, act


# ------------------------------------------------------------------------------------------ simulated crowds
def candidate_seed(base: int, cell: str, k: int, attempt: int) -> int:
    """Seed of attempt ``attempt`` for episode k of ``cell``: a function of (eval.seed, cell, k, attempt)."""
    ss = np.random.SeedSequence([int(base) & 0xFFFFFFFF, zlib.crc32(cell.encode()), int(k), int(attempt)])
    return int(ss.generate_state(1, np.uint64)[0])


def fair_seeds(make_sim, base: int, cell: str, repeats: int, clearance: float, horizon: float = 1.0,
               max_attempts: int = 50, batch: int = 100) -> tuple[list[int], FairCounts]:
    """The first fair candidate seed of each of ``repeats`` episodes, and the counts.

    ``make_sim(B)`` builds a B-env :class:`NavSim` of the cell (any policy mode: only the crowd is stepped).
    Raises :class:`UnfairError` when an episode finds no fair seed in ``max_attempts``."""
    counts = FairCounts()
    seeds: list[int | None] = [None] * repeats
    attempt = np.zeros(repeats, dtype=np.int64)
    sim = None
    while True:
        todo = [k for k in range(repeats) if seeds[k] is None]
        if not todo:
            return [int(s) for s in seeds], counts  # type: ignore[arg-type]
        bad = [k for k in todo if attempt[k] >= max_attempts]
        if bad:
            raise UnfairError(f"{cell}: episode {bad[0]} found no fair start in {max_attempts} crowds (nobody "
                              f"within {clearance:.2f} m of the start or goal for {horizon:g} s); the scene is "
                              f"too crowded at its start or goal")
        for a in range(0, len(todo), batch):
            ks = todo[a:a + batch]
            if sim is None or sim.B < len(ks):
                sim = make_sim(min(batch, max(len(ks), 1)))
            cand = [candidate_seed(base, cell, k, int(attempt[k])) for k in ks]
            ids = np.arange(len(ks))
            pos, act = crowd_future(sim, ids, cand, horizon)
            codes = blocked(pos, act, sim.start[ids], sim.goal[ids], clearance)
            counts.add(codes, int((codes == 0).sum()))
            for k, s, c in zip(ks, cand, codes):
                if c == 0:
                    seeds[k] = s
                else:
                    attempt[k] += 1


# ------------------------------------------------------------------------------------------ replay
def flow_axis(tracks) -> np.ndarray:
    """Unit vector of the people's main flow: the principal axis of the tracks' net displacements (the sign
    is irrelevant; returned with a non-negative x, or y when x is 0)."""
    tr = tracks.sort_values(["ped", "frame"], kind="stable")
    g = tr.groupby("ped", sort=False)
    d = (g[["x", "y"]].last() - g[["x", "y"]].first()).to_numpy(np.float64)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-9]
    if d.size == 0:
        return np.array([1.0, 0.0])
    w, v = np.linalg.eigh(d.T @ d)
    a = v[:, int(np.argmax(w))]
    return -a if (a[0] < 0 or (a[0] == 0 and a[1] < 0)) else a


def _chord(box, origin: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """Parameter interval [s0, s1] of the line origin + s·axis inside the box (xmin, ymin, xmax, ymax)."""
    lo, hi = -np.inf, np.inf
    for j, (a, b) in enumerate(((box[0], box[2]), (box[1], box[3]))):
        if abs(axis[j]) < 1e-12:
            if not a <= origin[j] <= b:
                return 0.0, -1.0
            continue
        t0, t1 = sorted(((a - origin[j]) / axis[j], (b - origin[j]) / axis[j]))
        lo, hi = max(lo, t0), min(hi, t1)
    return lo, hi


@dataclass
class ReplayTasks:
    """Accepted replay episodes of one recording: start sample ``g0`` on the recording's grid, ``start``,
    ``goal`` (E, 2) [m], time-out ``t_max`` (E,) [s], ``kind`` ("along" | "across" the main flow)."""

    g0: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    t_max: np.ndarray
    kind: list
    counts: FairCounts


def replay_candidates(rng: np.random.Generator, n: int, box, axis: np.ndarray, g_range: tuple[int, int],
                      sample_dt: float, inset: float, min_length: float, speed: float, slack: float):
    """``n`` candidate tasks (g0, start, goal, t_max, kind): even k along ``axis``, odd k across it, on a
    chord of the box shrunk by ``inset`` at a uniform offset, in a random direction; t_max = length/speed +
    slack; g0 uniform such that the episode ends inside the recording (g_range = first, last sample)."""
    inner = (box[0] + inset, box[1] + inset, box[2] - inset, box[3] - inset)
    centre = np.array([(inner[0] + inner[2]) / 2, (inner[1] + inner[3]) / 2])
    perp = np.array([-axis[1], axis[0]])
    out = []
    for k in range(n):
        a, b = (axis, perp) if k % 2 == 0 else (perp, axis)
        # offsets across the chord direction that keep a chord of min_length inside the box
        corners = np.array([[inner[0], inner[1]], [inner[2], inner[1]], [inner[2], inner[3]], [inner[0], inner[3]]])
        proj = (corners - centre) @ b
        for _ in range(100):
            u = rng.uniform(proj.min(), proj.max())
            s0, s1 = _chord(inner, centre + u * b, a)
            if s1 - s0 >= min_length:
                break
        else:
            continue
        p, q = centre + u * b + s0 * a, centre + u * b + s1 * a
        if rng.random() < 0.5:
            p, q = q, p
        t_max = float(np.hypot(*(q - p)) / speed + slack)
        rows = int(np.ceil(t_max / sample_dt)) + 1
        last = g_range[1] - rows
        if last < g_range[0]:
            continue
        g0 = int(rng.integers(g_range[0], last + 1))
        out.append((g0, p, q, t_max, "along" if k % 2 == 0 else "across"))
    return out


def replay_episodes(tracks, sample_dt: float, tasks: list, scene: str, hidden_base: int | None = None):
    """:class:`idc.envs.replay.ReplayData` of ``tasks`` [(g0, start, goal, t_max, kind), ...]: every recorded
    pedestrian present during an episode is in its crowd; the robot's task is (start, goal, t_max) and it
    starts at rest. Each task is given to :func:`idc.envs.replay.build_replay` as a hidden placeholder track
    (start→goal on the recording's grid from sample g0), which fixes the episode's window and is never part
    of any crowd."""
    import dataclasses

    import pandas as pd

    from idc.envs.replay import build_replay

    step = int(tracks.attrs.get("frame_step") or 1)
    fmin = int(tracks["frame"].min())
    base = int(tracks["ped"].max()) + 1 if hidden_base is None else int(hidden_base)
    parts = [tracks[["frame", "ped", "x", "y"]]]
    ids = []
    for e, (g0, p, q, t_max, _) in enumerate(tasks):
        rows = int(np.ceil(t_max / sample_dt)) + 1
        s = np.linspace(0.0, 1.0, rows)[:, None]
        xy = p[None, :] * (1 - s) + q[None, :] * s
        pid = base + e
        ids.append(pid)
        parts.append(pd.DataFrame({"frame": fmin + step * (g0 + np.arange(rows)), "ped": pid,
                                   "x": xy[:, 0], "y": xy[:, 1]}))
    tr = pd.concat(parts, ignore_index=True)
    tr.attrs["frame_step"] = step
    data = build_replay(tr, sample_dt, ids, scene=scene, time_slack=0.0, hidden=ids)
    E = len(tasks)
    return dataclasses.replace(
        data, start=np.array([t[1] for t in tasks]).reshape(E, 2), goal=np.array([t[2] for t in tasks]).reshape(E, 2),
        start_vel=np.zeros((E, 2)), t_max=np.array([t[3] for t in tasks], dtype=np.float64))
