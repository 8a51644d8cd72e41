"""The crowd base class: storage, reset bookkeeping and spawn rules (the interface: :mod:`idc.sim.crowd`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from idc.sim.scene import Scene

DT_PED = 0.05  # pedestrian update period [s] (MODEL.md §11.2)


class Crowd:
    """Base class: storage, reset bookkeeping, spawn rules (see the module docstring for the interface)."""

    kind: ClassVar[str] = ""
    Params: ClassVar[type] = object

    def __init__(self, scene: Scene, n: int, batch_size: int, params: Any = None):
        self.scene, self.n, self.batch_size = scene, int(n), int(batch_size)
        self.params = self.Params() if params is None else params
        self.radius = float(self.params.radius)
        self.dt = float(self.params.dt)
        shape = (self.batch_size, self.n)
        self.pos = np.zeros(shape + (2,))
        self.vel = np.zeros(shape + (2,))
        self.goal = np.full(shape + (2,), np.nan)
        self.active = np.zeros(shape, dtype=bool)
        self.respawns = np.zeros(shape, dtype=np.int64)
        self._avoid = [np.empty((0, 2)) for _ in range(self.batch_size)]

    # -------------------------------------------------------------- interface
    def reset(self, env_ids: np.ndarray, rngs: Sequence[np.random.Generator],
              avoid: np.ndarray | None = None) -> None:
        ids = self._ids(env_ids)
        for k, i in enumerate(ids):
            self._avoid[i] = np.empty((0, 2)) if avoid is None else np.asarray(avoid[k], float).reshape(-1, 2)
            self._reset_env(i, rngs[i])
        self.active[ids] = True
        self.respawns[ids] = 0

    def step(self, env_ids: np.ndarray, rngs: Sequence[np.random.Generator],
             robot_pos: np.ndarray | None = None, robot_vel: np.ndarray | None = None) -> None:
        raise NotImplementedError

    def positions_at(self, dt_since_update: float) -> np.ndarray:
        """(B, n, 2) positions ``dt_since_update`` seconds after the last update (constant velocity)."""
        return self.pos + self.vel * dt_since_update

    # -------------------------------------------------------------- helpers for subclasses
    def _reset_env(self, i: int, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def _ids(self, env_ids) -> np.ndarray:
        ids = np.arange(self.batch_size) if env_ids is None else np.asarray(env_ids, dtype=np.int64).ravel()
        if ids.size and (ids.min() < 0 or ids.max() >= self.batch_size):
            raise IndexError(f"env ids {ids} out of range for batch size {self.batch_size}")
        return ids

    def _spawn(self, i: int, rng: np.random.Generator, which: np.ndarray | None, margin: float,
               robot_pos: np.ndarray | None) -> np.ndarray:
        """Spawn points for env i: all pedestrians (``which`` None) or those in the bool mask ``which``.

        Uniform in Ω, ≥ ``margin`` from walls, ≥ robot_clearance from the avoid points (and the robot's
        current position), ≥ ped_clearance from the other pedestrians and from each other (MODEL.md §10.1).
        """
        p = self.params
        pts = [self._avoid[i]]
        if robot_pos is not None:
            pts.append(np.asarray(robot_pos[i], dtype=np.float64).reshape(1, 2))
        dists = [np.full(len(a), p.robot_clearance) for a in pts]
        count = self.n
        if which is not None:
            pts.append(self.pos[i][~which])
            dists.append(np.full(len(pts[-1]), p.ped_clearance))
            count = int(which.sum())
        return self.scene.sample_free(rng, count, margin, avoid=np.concatenate(pts),
                                      avoid_dist=np.concatenate(dists), min_sep=p.ped_clearance)
