"""Several scenes in one training batch: :class:`MultiSim` stacks NavSims of different scenes (and crowds)
along the batch axis and presents the :class:`idc.envs.nav_core.NavSim` interface the torchrl env, the trainer
and the evaluator use (``B``, ``obs_dim``, ``act_dim``, ``layout``, ``s``, ``done``, ``outcome``, ``rngs``,
``seed``, ``reset``, ``step``, ``observe``, ``log``).

Used by ``env.train_scenes`` (labelled deviation, docs/DEVIATIONS.md): the policy is trained in scene 1 and
scene 2 at once, so it does not have to generalise from one geometry to the other. Each sub-simulator keeps its
own scene, crowd, generators and time-out; the state layouts must agree (they do: the state is normalised per
scene). Per-pedestrian arrays differ in size between scenes, so :meth:`pedestrians` is not offered; callers
that need the crowd (scripted teachers) go through :meth:`split_apply`.
"""

from __future__ import annotations

import numpy as np


class MultiSim:
    """NavSims ``sims`` (each with its own batch) seen as one batch of ``sum(B_k)`` envs, in order."""

    def __init__(self, sims):
        if not sims:
            raise ValueError("MultiSim needs at least one simulator")
        first = sims[0]
        for s in sims[1:]:
            if (s.obs_dim, s.act_dim, s.s.mode) != (first.obs_dim, first.act_dim, first.s.mode):
                raise ValueError("MultiSim: every scene's simulator must have the same state, action and mode")
            s.layout.check_compatible(first.layout)
        self.sims = list(sims)
        self.B = sum(s.B for s in sims)
        self.obs_dim, self.act_dim, self.layout, self.s = first.obs_dim, first.act_dim, first.layout, first.s
        if any(s.term_names != first.term_names for s in sims[1:]):
            raise ValueError("MultiSim: every scene's simulator must have the same reward terms")
        self.term_names = first.term_names
        self._bounds = np.cumsum([0] + [s.B for s in sims])

    # ------------------------------------------------------------------------------------------ views
    def _cat(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(s, name) for s in self.sims])

    @property
    def done(self) -> np.ndarray:
        return self._cat("done")

    @property
    def outcome(self) -> np.ndarray:
        return self._cat("outcome")

    @property
    def t(self) -> np.ndarray:
        return self._cat("t")

    @property
    def rngs(self) -> list:
        return [g for s in self.sims for g in s.rngs]

    def _split(self, ids) -> list[np.ndarray]:
        """Global env indices ``ids`` → per-simulator local indices."""
        ids = np.asarray(ids, dtype=int)
        return [ids[(ids >= a) & (ids < b)] - a for a, b in zip(self._bounds[:-1], self._bounds[1:])]

    # ------------------------------------------------------------------------------------------ control
    def seed(self, seed: int) -> None:
        for k, s in enumerate(self.sims):
            s.seed(int(seed) + 100_003 * k)

    def reset(self, env_ids=None, seeds=None) -> None:
        if env_ids is None:
            env_ids = np.arange(self.B)
        env_ids = np.asarray(env_ids, dtype=int)
        seeds = None if seeds is None else list(seeds)
        for k, local in enumerate(self._split(env_ids)):
            if local.size == 0:
                continue
            sub_seeds = None
            if seeds is not None:
                mask = (env_ids >= self._bounds[k]) & (env_ids < self._bounds[k + 1])
                sub_seeds = [seeds[i] for i in np.flatnonzero(mask)]
            self.sims[k].reset(local, seeds=sub_seeds)

    def step(self, action: np.ndarray) -> dict:
        action = np.asarray(action)
        outs = [s.step(action[a:b]) for s, a, b in zip(self.sims, self._bounds[:-1], self._bounds[1:])]
        merged = {}
        for key, val in outs[0].items():
            if isinstance(val, dict):
                merged[key] = {k: np.concatenate([o[key][k] for o in outs]) for k in val}
            else:
                merged[key] = np.concatenate([o[key] for o in outs])
        return merged

    def observe(self, ids=None) -> np.ndarray:
        """The states of all envs, or of the envs ``ids`` (ascending)."""
        if ids is None:
            return np.concatenate([s.observe() for s in self.sims])
        return np.concatenate([s.observe(local) for s, local in zip(self.sims, self._split(ids))])

    def log(self, ids=None) -> dict:
        parts = [None] * len(self.sims) if ids is None else self._split(ids)
        logs = [s.log(local) for s, local in zip(self.sims, parts)]
        return {k: np.concatenate([lg[k] for lg in logs]) for k in logs[0]}

    def split_apply(self, fn) -> np.ndarray:
        """``fn(sim) -> (B_k, ...)`` on every sub-simulator, concatenated (scripted teachers)."""
        return np.concatenate([fn(s) for s in self.sims])


def split_batch(total: int, parts: int) -> list[int]:
    """``total`` envs over ``parts`` scenes as evenly as possible (earlier scenes get the remainder)."""
    if parts < 1 or total < parts:
        raise ValueError(f"cannot split {total} envs over {parts} scenes")
    base, rem = divmod(total, parts)
    return [base + (1 if k < rem else 0) for k in range(parts)]
