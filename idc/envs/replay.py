"""ZARA replay crowd: the GOED-replay environment E_G (MODEL.md §8.6–§8.7).

The other pedestrians of a ZARA recording replay their tracks and do not react; the *target agent* of the
episode (a GOED pedestrian: ≥ ``min_frames`` rows, net displacement ≥ ``min_displacement``) is removed and
its place is taken by the learner (the point mass in mode ``adm``, or the FMWR in mode ``idc`` when the
replay serves as an evaluation crowd of real people). The scene is the walkable box fitted to the data
(:func:`idc.data.goed.fit_walkable_box`, padded by ``goed.box_pad``).

Episodes (one per target agent, :func:`build_replay`, all precomputed at load time):

* Episode time 0 is the target's first sample; its task (:meth:`ReplayCrowd.episode_tasks`) is the first
  position (start), the last position (goal), the forward-difference velocity (p₁ − p₀)/Δt_E (start_vel, as
  in the GOED) and the time-out T_j + ``time_slack`` with T_j = (rows − 1)·Δt_E the track's duration.
* The crowd holds everybody else present in the recording during [0, T_j + time_slack + 2Δt_E] (the
  episode plus the one update the sim keeps ahead). Each of them is put in a *slot* by greedy interval
  colouring (sorted by appearance; a slot is reused only by a pedestrian who appears after its previous
  occupant's last sample), which needs exactly as many slots as the maximum number of others present at
  one sample time. ``n`` is the maximum of that over all episodes; unused slots are inactive.
* Stored per episode at the sample interval Δt_E (0.4 s): ``pos`` (rows, n, 2), ``active`` (rows, n),
  ``ped`` (rows, n) (recorded id, −1 for none) and ``cont`` (rows, n) = the same pedestrian is present at
  this sample and the next. All episodes are concatenated along the row axis (``offset`` indexes them).

Stepping (:meth:`ReplayCrowd.step`, one Δt_p = 0.05 s) is a gather of two rows and a linear interpolation,
vectorised over the envs: at episode time t = k·Δt_p, with j = ⌊t/Δt_E⌋ and f = t/Δt_E − j,

* position = p_j + f (p_{j+1} − p_j) if the pedestrian continues to sample j + 1; exactly p_j at a sample
  time (f = 0, integer arithmetic when Δt_E/Δt_p is an integer, as for ZARA's 0.4/0.05 = 8);
* velocity = (p_{j+1} − p_j)/Δt_E while it continues: the piecewise-constant derivative of the linear
  interpolation, so ``pos + vel·Δt_p`` is the next position (the :class:`Crowd` contract);
* active = present at sample j if f = 0, else present at j and j + 1 (in the recording at time t).

Inactive slots (masked by ``active`` everywhere): after a pedestrian's last sample its slot holds that
position at velocity 0; during the Δt_E before a pedestrian's first sample it approaches that sample along
its first segment's velocity (so the difference over the last pedestrian step at its first sample is the
GOED's forward difference); a slot never used in an episode is parked far outside the box (``PARK``).
Beyond the stored rows the state is held.

Episode choice at :meth:`ReplayCrowd.reset` (``order``): ``"uniform"`` (default) draws the episode uniformly
from the env's generator, so with :meth:`idc.envs.nav_core.NavSim.reset` ``seeds`` an episode is a function of
its seed alone; ``"cycle"`` walks one permutation of all episodes drawn from ``default_rng(seed)`` at
construction: env i takes entries i, i + B, i + 2B, … on its successive resets, so a batch covers every
episode once per ⌈E/B⌉ resets per env. :meth:`ReplayCrowd.queue` forces the episodes of the next reset (an
evaluator sweeping all target agents, or IRL rolling out from chosen GOED start states).

Hand-written: torchrl and the crowd simulators we know of have no batched replay of recorded tracks
(SocNavBench replays them inside its own, unbatched simulator).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from idc.sim import crowd as crowd_models
from idc.sim.crowd import DT_PED, Crowd
from idc.sim.scene import Scene

PARK = 1.0e3  # m: never-used slots sit this far below-left of the box (masked out, far from everything)
SPLITS = ("all", "train", "val")
ORDERS = ("uniform", "cycle")


@dataclass(frozen=True)
class ReplayParams:
    """Settings of a replay crowd (units: m, s)."""

    radius: float = 0.25  # r_P
    dt: float = DT_PED  # Δt_p, the env's pedestrian step
    order: str = "uniform"  # episode choice at reset: uniform | cycle (module docstring)
    seed: int = 0  # seed of the "cycle" permutation
    robot_visible: bool = False  # recorded people never react to the robot (read by NavSim)


@dataclass(frozen=True)
class ReplayData:
    """All episodes of one recording (see the module docstring). E episodes, R rows in total, n slots.

    Per episode (E,): ``target`` recorded id of the removed target agent, ``goed_episode`` its GOED episode id
    (``SCENE_CODES[scene] · EPISODE_STRIDE + target``), ``frame0`` its first recorded frame (row j of the
    episode is frame ``frame0 + j · frame_step``), ``t0`` data-clock time of that sample [s],
    ``start``, ``goal`` (E, 2) [m], ``start_vel`` (E, 2) [m/s], ``duration`` T_j [s], ``t_max`` T_j + slack
    [s], ``offset`` first row, ``rows`` number of rows. Per row: ``pos`` (R, n, 2) [m], ``active``,
    ``cont`` (R, n) bool, ``ped`` (R, n) int64, ``lead`` (R, n, 2) [m/s] the entry velocity of a pedestrian
    whose first sample is the next row (else 0).
    """

    scene: str
    sample_dt: float
    frame_step: int
    target: np.ndarray
    goed_episode: np.ndarray
    frame0: np.ndarray
    t0: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    start_vel: np.ndarray
    duration: np.ndarray
    t_max: np.ndarray
    offset: np.ndarray
    rows: np.ndarray
    pos: np.ndarray
    active: np.ndarray
    cont: np.ndarray
    ped: np.ndarray
    lead: np.ndarray
    #: the removed target agent's own recorded track, all episodes concatenated: ``target_pos`` (ΣL_e, 2) [m]
    #: at Δt_E, episode e's samples 0 … L_e − 1 in rows ``target_offset[e]`` … ``target_offset[e + 1] − 1``
    #: (E + 1,); filled by :func:`build_replay` (None in hand-made data)
    target_pos: np.ndarray | None = None
    target_offset: np.ndarray | None = None

    def target_position(self, episodes, sample) -> np.ndarray:
        """(k, 2) [m] recorded position of the target agent of ``episodes`` (k,) at sample index ``sample``
        (k,) of its track (sample j at episode time j·Δt_E), held at the last sample (the goal) beyond its
        end and at the first before 0."""
        if self.target_pos is None or self.target_offset is None:
            raise ValueError("this replay data has no target tracks (build it with build_replay)")
        e = np.asarray(episodes, dtype=np.int64)
        lo, hi = self.target_offset[e], self.target_offset[e + 1] - 1
        return self.target_pos[np.clip(lo + np.asarray(sample, dtype=np.int64), lo, hi)]

    @property
    def n(self) -> int:
        return int(self.pos.shape[1])

    @property
    def n_episodes(self) -> int:
        return int(self.target.size)

    def episode_rows(self, e: int) -> slice:
        return slice(int(self.offset[e]), int(self.offset[e] + self.rows[e]))


# ====================================================================== building
def _tracks_arrays(tracks: pd.DataFrame):
    """Sorted (ped, frame) arrays, the integer sample index of every row, and the per-track bounds."""
    missing = {"frame", "ped", "x", "y"} - set(tracks.columns)
    if missing:
        raise ValueError(f"tracks lack columns {sorted(missing)}")
    step = tracks.attrs.get("frame_step")
    tr = tracks.sort_values(["ped", "frame"], kind="stable")
    ped = tr["ped"].to_numpy(np.int64)
    frame = tr["frame"].to_numpy(np.int64)
    pos = tr[["x", "y"]].to_numpy(np.float64)
    if ped.size == 0:
        raise ValueError("tracks are empty")
    first = np.r_[True, ped[1:] != ped[:-1]]
    if not step:
        d = np.diff(frame)[~first[1:]]
        if d.size == 0:
            raise ValueError("cannot infer the frame step: no pedestrian has two rows")
        vals, cnt = np.unique(d, return_counts=True)
        step = int(vals[np.argmax(cnt)])
    step = int(step)
    bad = np.flatnonzero(~first[1:] & (np.diff(frame) != step))
    if bad.size:
        i = bad[0] + 1
        raise ValueError(f"track of pedestrian {ped[i]} is not contiguous: frame {frame[i - 1]} to {frame[i]}")
    if np.any((frame - frame.min()) % step):
        raise ValueError(f"frames are not on a regular grid of step {step}")
    g = (frame - frame.min()) // step  # sample index on the recording's grid
    starts = np.flatnonzero(first)
    ends = np.r_[starts[1:] - 1, ped.size - 1]
    return ped, g, pos, starts, ends, int(frame.min()), step


def eligible_targets(tracks: pd.DataFrame, min_frames: int = 8, min_displacement: float = 2.0) -> np.ndarray:
    """Sorted ids of the GOED target agents of ``tracks``: ≥ ``min_frames`` rows and ‖p_T − p_0‖ ≥
    ``min_displacement`` m (the eligibility rule of :func:`idc.data.goed.build_goed`, MODEL.md §8.6)."""
    ped, _, pos, starts, ends, _, _ = _tracks_arrays(tracks)
    disp = np.hypot(*(pos[ends] - pos[starts]).T)
    keep = (ends - starts + 1 >= min_frames) & (disp >= min_displacement)
    return np.sort(ped[starts[keep]])


def build_replay(tracks: pd.DataFrame, sample_dt: float, targets: Sequence[int] | np.ndarray,
                 scene: str = "", time_slack: float = 4.0, episode_code: int = 0,
                 park: tuple[float, float] | None = None, hidden: Sequence[int] = ()) -> ReplayData:
    """Precompute the replay episodes of ``targets`` (recorded pedestrian ids, one episode each, in the given
    order) from one recording's ``tracks`` (frame, ped, x, y; contiguous tracks of ≥ 2 rows for targets).

    ``sample_dt`` is Δt_E [s] per frame step; ``time_slack`` [s] extends each episode past T_j;
    ``episode_code`` gives ``goed_episode = episode_code · EPISODE_STRIDE + target``; ``park`` is where
    never-used slots sit (default (min x − PARK, min y − PARK)); ``hidden`` are recorded ids that are never
    part of any episode's crowd (placeholder tracks that only define an episode's window and task, as the
    evaluation's fair replay tasks do, :mod:`idc.eval.fairness`).
    """
    from idc.envs.observation import EPISODE_STRIDE

    if not (np.isfinite(sample_dt) and sample_dt > 0):
        raise ValueError(f"sample_dt must be positive, got {sample_dt!r}")
    if not (np.isfinite(time_slack) and time_slack >= 0):
        raise ValueError(f"time_slack must be >= 0, got {time_slack!r}")
    ped, g, pos, starts, ends, fmin, fstep = _tracks_arrays(tracks)
    ids = ped[starts]  # sorted track ids
    targets = np.asarray(targets, dtype=np.int64).ravel()
    if targets.size == 0:
        raise ValueError("no target pedestrians")
    where = np.searchsorted(ids, targets)
    unknown = targets[(where >= ids.size) | (ids[np.minimum(where, ids.size - 1)] != targets)]
    if unknown.size:
        raise ValueError(f"targets {unknown[:5].tolist()} are not in the tracks")
    g0, g1 = g[starts], g[ends]  # first and last sample index of every track
    is_hidden = np.isin(ids, np.asarray(hidden, dtype=np.int64))
    short = targets[(g1 - g0)[where] < 1]
    if short.size:
        raise ValueError(f"targets {short[:5].tolist()} have a single row")
    park = (float(pos[:, 0].min() - PARK), float(pos[:, 1].min() - PARK)) if park is None else park

    # dense (tracks, samples) table of the recording, padded with inactive samples at the end
    n_tracks, n_g = ids.size, int(g.max()) + 1
    rows_max = math.ceil(((g1 - g0)[where].max() * sample_dt + time_slack) / sample_dt) + 3
    track_of_row = np.repeat(np.arange(n_tracks), ends - starts + 1)
    D_pos = np.zeros((n_tracks, n_g + rows_max, 2))
    D_act = np.zeros((n_tracks, n_g + rows_max), dtype=bool)
    D_pos[track_of_row, g] = pos
    D_act[track_of_row, g] = True

    episodes = []
    for w in where:
        dur = int(g1[w] - g0[w])
        rows = math.ceil((dur * sample_dt + time_slack) / sample_dt) + 3  # + the sim's update ahead
        lo, hi = int(g0[w]), int(g0[w]) + rows  # sample window [lo, hi)
        others = np.flatnonzero((g0 <= hi - 1) & (g1 >= lo) & (np.arange(n_tracks) != w) & ~is_hidden)
        a = np.maximum(g0[others], lo) - lo  # first / last row inside the window
        b = np.minimum(g1[others], hi - 1) - lo
        slot = np.empty(others.size, dtype=np.int64)
        last_row: list[int] = []  # greedy interval colouring: the free slot of lowest index
        for k in np.lexsort((ids[others], a)):
            free = next((s for s, e in enumerate(last_row) if e < a[k]), None)
            if free is None:
                free = len(last_row)
                last_row.append(-1)
            last_row[free] = int(b[k])
            slot[k] = free
        episodes.append((w, dur, rows, lo, others, slot, len(last_row)))

    n = max((e[-1] for e in episodes), default=0)
    R = sum(e[2] for e in episodes)
    P = np.zeros((R, n, 2))
    A = np.zeros((R, n), dtype=bool)
    ID = np.full((R, n), -1, dtype=np.int64)
    offset = np.zeros(len(episodes), dtype=np.int64)
    r0 = 0
    for e, (w, dur, rows, lo, others, slot, _) in enumerate(episodes):
        offset[e] = r0
        act = D_act[others, lo:lo + rows]  # (others, rows)
        o, r = np.nonzero(act)
        P[r0 + r, slot[o]] = D_pos[others[o], lo + r]
        A[r0 + r, slot[o]] = True
        ID[r0 + r, slot[o]] = ids[others[o]]
        r0 += rows
    # hold inactive slots: forward-fill (last position after leaving), then back-fill (first before
    # appearing), then park the never-used ones; fills never cross episode boundaries
    ep_of_row = np.repeat(np.arange(len(episodes)), [e[2] for e in episodes])
    row = np.arange(R)[:, None]
    seen = np.where(A, row, -1)
    fwd = np.maximum.accumulate(seen, axis=0)
    ok = (fwd >= 0) & (ep_of_row[np.maximum(fwd, 0)] == ep_of_row[:, None])
    nxt = np.minimum.accumulate(np.where(A, row, R)[::-1], axis=0)[::-1]
    ok_b = (nxt < R) & (ep_of_row[np.minimum(nxt, R - 1)] == ep_of_row[:, None])
    cols = np.broadcast_to(np.arange(n), (R, n))
    P = np.where(ok[..., None], P[np.maximum(fwd, 0), cols],
                 np.where(ok_b[..., None], P[np.minimum(nxt, R - 1), cols], np.asarray(park)))
    C = np.zeros_like(A)
    C[:-1] = A[:-1] & A[1:] & (ID[:-1] == ID[1:])
    C[np.r_[offset[1:], R] - 1] = False  # nothing continues past the last row of an episode
    # entry velocity: in the interval before a pedestrian's first sample (r inactive or another occupant,
    # r + 1 its first row) it approaches along its first segment's velocity (0 for a one-row track)
    V = np.zeros_like(P)
    V[:-1] = np.where(C[:-1, :, None], (P[1:] - P[:-1]) / sample_dt, 0.0)
    L = np.zeros_like(P)
    enter = ~C[:-1] & A[1:]
    enter[offset[1:] - 1] = False  # the next row belongs to the next episode
    L[:-1] = np.where(enter[..., None], V[1:], 0.0)

    w = np.array([e[0] for e in episodes], dtype=np.int64)
    dur = np.array([e[1] for e in episodes], dtype=np.float64) * sample_dt
    start, second, goal = pos[starts[w]], pos[starts[w] + 1], pos[ends[w]]
    frame0 = fmin + g0[w] * fstep
    return ReplayData(
        scene=scene, sample_dt=float(sample_dt), frame_step=fstep, target=ids[w],
        goed_episode=episode_code * EPISODE_STRIDE + ids[w], frame0=frame0,
        t0=frame0 / fstep * float(sample_dt),
        start=start, goal=goal, start_vel=(second - start) / sample_dt, duration=dur,
        t_max=dur + float(time_slack), offset=offset, rows=np.array([e[2] for e in episodes], dtype=np.int64),
        pos=P, active=A, cont=C, ped=ID, lead=L,
        target_pos=np.concatenate([pos[starts[i]:ends[i] + 1] for i in w]),
        target_offset=np.r_[0, np.cumsum(ends[w] - starts[w] + 1)].astype(np.int64))


# ====================================================================== the crowd
class ReplayCrowd(Crowd):
    """Recorded pedestrians replayed around a removed target agent (module docstring; MODEL.md §8.7).

    Extra state (B,): ``episode`` index into ``data`` (−1 before the first reset) and ``k`` the number of
    pedestrian steps since the episode start. ``goal`` is NaN (recorded people have no goal here).
    """

    kind = "zara_replay"
    Params = ReplayParams

    def __init__(self, scene: Scene, n: int, batch_size: int, params: ReplayParams | None = None, *,
                 data: ReplayData | None = None):
        if data is None:
            raise ValueError("a zara_replay crowd needs its recorded episodes: build it with "
                             "idc.params.make_replay(cfg, batch_size)")
        if int(n) != data.n:
            raise ValueError(f"n = {n} but the replay data has {data.n} slots")
        if data.n_episodes == 0:
            raise ValueError(f"replay of {data.scene or 'the tracks'} has no episodes")
        super().__init__(scene, data.n, batch_size, params)
        if self.params.order not in ORDERS:
            raise ValueError(f"unknown replay order {self.params.order!r}; choose one of {ORDERS}")
        self.data = data
        self.episode = np.full(self.batch_size, -1, dtype=np.int64)
        self.k = np.zeros(self.batch_size, dtype=np.int64)
        self._resets = np.zeros(self.batch_size, dtype=np.int64)
        self._queued = np.full(self.batch_size, -1, dtype=np.int64)
        self._perm = np.random.default_rng(self.params.seed).permutation(data.n_episodes)
        ratio = data.sample_dt / self.dt
        self._ratio = round(ratio) if abs(ratio - round(ratio)) < 1e-9 else None

    # -------------------------------------------------------------- episodes
    def queue(self, env_ids, episodes) -> None:
        """Make the next :meth:`reset` of ``env_ids`` start the given episode indices (then back to ``order``)."""
        ids = self._ids(env_ids)
        ep = np.asarray(episodes, dtype=np.int64).ravel()
        if ep.size != ids.size or (ep.size and (ep.min() < 0 or ep.max() >= self.data.n_episodes)):
            raise ValueError(f"queue: need {ids.size} episode indices in [0, {self.data.n_episodes})")
        self._queued[ids] = ep

    def _choose(self, i: int, rng: np.random.Generator) -> int:
        if self._queued[i] >= 0:
            e, self._queued[i] = int(self._queued[i]), -1
            return e
        if self.params.order == "cycle":
            e = int(self._perm[(i + self._resets[i] * self.batch_size) % self.data.n_episodes])
        else:
            e = int(rng.integers(self.data.n_episodes))
        self._resets[i] += 1
        return e

    def reset(self, env_ids, rngs, avoid=None) -> None:
        """Start an episode in each of ``env_ids`` (``avoid`` is ignored: the task comes from the data)."""
        ids = self._ids(env_ids)
        for i in ids:
            self.episode[i] = self._choose(int(i), rngs[i])
        self.k[ids] = 0
        self.respawns[ids] = 0
        self._gather(ids)

    def _reset_env(self, i, rng):  # the base-class hook; reset() is overridden as a whole
        self.reset([i], {i: rng})

    def episode_tasks(self, env_ids) -> dict[str, np.ndarray]:
        """The learner's task in the current episodes of ``env_ids`` (k envs): the removed target agent's
        ``start``, ``goal``, ``start_vel`` (k, 2) and ``t_max`` = T_j + slack (k,) (MODEL.md §8.7)."""
        e = self.episode[self._ids(env_ids)]
        if np.any(e < 0):
            raise RuntimeError("episode_tasks before reset")
        d = self.data
        return {"start": d.start[e].copy(), "goal": d.goal[e].copy(), "start_vel": d.start_vel[e].copy(),
                "t_max": d.t_max[e].copy()}

    # -------------------------------------------------------------- stepping
    def step(self, env_ids, rngs, robot_pos=None, robot_vel=None) -> None:
        """Advance ``env_ids`` by one Δt_p: a gather (the recorded people ignore the robot)."""
        ids = self._ids(env_ids)
        if ids.size == 0:
            return
        self.k[ids] += 1
        self._gather(ids)

    def _gather(self, ids: np.ndarray) -> None:
        d = self.data
        e = self.episode[ids]
        last = d.rows[e] - 2  # sample j + 1 must exist; beyond it the state is held
        if self._ratio is not None:
            k = np.minimum(self.k[ids], last * self._ratio)
            j, f = k // self._ratio, (k % self._ratio) / self._ratio
        else:
            x = np.minimum(self.k[ids] * self.dt / d.sample_dt, last.astype(np.float64))
            j = np.floor(x + 1e-9).astype(np.int64)
            f = np.clip(x - j, 0.0, 1.0)
            f[f < 1e-9] = 0.0
        r = d.offset[e] + j
        p0, p1 = d.pos[r], d.pos[r + 1]
        a0, a1, c = d.active[r], d.active[r + 1], d.cont[r]
        moving = f[:, None] > 0
        enter = (moving & ~c & a1)[..., None]  # about to appear (inactive): approaching its first sample
        lead = d.lead[r]
        w = ((1.0 - f) * d.sample_dt)[:, None, None]
        hold = np.where(enter, p1 - lead * w, p0)
        self.pos[ids] = np.where(c[..., None], p0 + f[:, None, None] * (p1 - p0), hold)
        self.vel[ids] = np.where(c[..., None], (p1 - p0) / d.sample_dt, np.where(enter, lead, 0.0))
        self.active[ids] = np.where(moving, c, a0)

    # -------------------------------------------------------------- views
    def recorded_ids(self) -> np.ndarray:
        """(B, n) recorded pedestrian id in each slot at the crowd's current time (−1: inactive)."""
        d = self.data
        e = np.maximum(self.episode, 0)
        if self._ratio is not None:
            j = np.minimum(self.k, (d.rows[e] - 2) * self._ratio) // self._ratio
        else:
            j = np.floor(np.minimum(self.k * self.dt / d.sample_dt, d.rows[e] - 2) + 1e-9).astype(np.int64)
        return np.where(self.active, d.ped[d.offset[e] + j], -1)


crowd_models.CROWD_KINDS.setdefault(ReplayCrowd.kind, ReplayCrowd)
