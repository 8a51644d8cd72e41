"""The TE random walk crowd (MODEL.md §10.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from idc.errors import require
from idc.sim.crowd.base import DT_PED, Crowd


@dataclass(frozen=True)
class RandomWalkParams:
    """TE random walk (MODEL.md §10.1, A33). Speeds in m/s, lengths in m."""

    dv: float = 0.05  # per-axis velocity increment bound per step
    v_max: float = 1.8  # speed cap
    v_init: float = 1.2  # per-axis initial velocity bound
    v_init_min: float = 0.5  # initial speed resampled until in [v_init_min, v_init_max]
    v_init_max: float = 1.7
    robot_clearance: float = 1.5  # spawn distance from the robot's start/goal (and current position)
    ped_clearance: float = 0.6  # spawn distance between pedestrians
    radius: float = 0.25
    dt: float = DT_PED
    wall_margin: float | None = None  # centre-to-wall margin defining "inside Ω"; None → radius

    def __post_init__(self) -> None:
        for name in ("radius", "dt", "v_max"):
            require(getattr(self, name) > 0, f"RandomWalkParams.{name} must be > 0, got {getattr(self, name)}")
        for name in ("dv", "v_init", "v_init_min", "robot_clearance", "ped_clearance"):
            require(getattr(self, name) >= 0, f"RandomWalkParams.{name} must be >= 0, got {getattr(self, name)}")
        require(self.v_init_min <= self.v_init_max and self.v_init_min < self.v_init * math.sqrt(2),
                f"RandomWalkParams: initial speeds [{self.v_init_min}, {self.v_init_max}] cannot be drawn with "
                f"per-axis velocities within +-{self.v_init}")


class RandomWalkCrowd(Crowd):
    """v ← clip_{‖v‖≤v_max}(v + U[−dv, dv]²), p ← p + v·Δt_p; respawn (new position and velocity) when the
    next position would leave Ω. "Inside Ω" means the whole body: centre ≥ ``wall_margin`` (= r_P) from every
    wall, so a walker never overlaps a wall."""

    kind = "random_walk"
    Params = RandomWalkParams

    @property
    def _margin(self) -> float:
        m = self.params.wall_margin
        return self.radius if m is None else float(m)

    def _init_vel(self, rng: np.random.Generator, count: int) -> np.ndarray:
        p = self.params
        v = np.empty((count, 2))
        bad = np.ones(count, dtype=bool)
        while bad.any():
            v[bad] = rng.uniform(-p.v_init, p.v_init, size=(int(bad.sum()), 2))
            s = np.hypot(v[:, 0], v[:, 1])
            bad = (s < p.v_init_min) | (s > p.v_init_max)
        return v

    def _reset_env(self, i, rng):
        self.pos[i] = self._spawn(i, rng, None, self._margin, None)
        self.vel[i] = self._init_vel(rng, self.n)

    def step(self, env_ids, rngs, robot_pos=None, robot_vel=None):
        ids = self._ids(env_ids)
        if ids.size == 0:
            return
        p = self.params
        v = self.vel[ids] + np.stack([rngs[i].uniform(-p.dv, p.dv, size=(self.n, 2)) for i in ids])
        speed = np.hypot(v[..., 0], v[..., 1])
        v *= np.minimum(1.0, p.v_max / np.maximum(speed, 1e-12))[..., None]
        nxt = self.pos[ids] + v * self.dt
        out = ~self.scene.contains(nxt, self._margin)
        self.pos[ids], self.vel[ids] = nxt, v
        for k in np.flatnonzero(out.any(axis=1)):
            i, which = ids[k], out[k]
            self.pos[i, which] = self._spawn(i, rngs[i], which, self._margin, robot_pos)
            self.vel[i, which] = self._init_vel(rngs[i], int(which.sum()))
            self.respawns[i, which] += 1
