"""The torchrl env: a natively batched ``EnvBase`` (``batch_size=[B]``) around :class:`NavSim`.

The simulation itself is vectorised numpy in :mod:`idc.envs.nav_core`; this module only converts arrays to
tensors and declares the specs. Keys of a step's output (all with batch shape ``[B]``):

* ``observation`` (B, 30 | 33 | 24) float32: the normalised policy state (MODEL.md §5.1 / §5.2);
* ``reward`` (B, 1); ``done``, ``terminated``, ``truncated`` (B, 1) bool — a time-out is a truncation;
* ``terms`` (B, n): every weighted reward term, columns named by ``sim.term_names`` (the registered terms of
  :mod:`idc.envs.rewards`; built in: :data:`TERMS` = ``force``, ``avoidance``, ``yaw``, ``squeeze``,
  ``collision``, ``completion``, ``discomfort``, ``comfort``, ``social``, ``time_cost``);
* ``log`` (B, 26): what evaluation needs per step, columns named by :data:`LOG_COLUMNS` (pose, velocity,
  acceleration, torque, wheel speed, driving force, distances to the 4 nearest pedestrians, time, and the
  :class:`idc.envs.task.Outcome` code). :func:`unpack` turns either back into named
  arrays.

The terms and the log are packed into one tensor each on purpose: a collector copies every key of every
step, and 18 small keys cost more than the whole simulation step (measured in ``bench/bench_env.py``).

The env knows no config: :func:`idc.params.make_env` / :func:`idc.params.make_sim` build it from one.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from idc.envs.nav_core import LOG_KEYS, TERMS, NavSim

#: column names of the packed ``log`` tensor, in order
LOG_COLUMNS: tuple[str, ...] = tuple(
    f"{k}{'' if w == 1 else f'_{j}'}" for k, w in LOG_KEYS.items() for j in range(w)) + ("outcome",)
_LOG_SLICES: dict[str, slice] = {}
_i = 0
for _k, _w in LOG_KEYS.items():
    _LOG_SLICES[_k] = slice(_i, _i + _w)
    _i += _w
_LOG_SLICES["outcome"] = slice(_i, _i + 1)


def unpack(packed, kind: str = "log", names=None) -> dict:
    """Named views of a packed ``log`` (..., 26) or ``terms`` (..., n) array or tensor (``terms`` columns
    named by ``names``, default :data:`TERMS`; a simulator's own are ``sim.term_names``)."""
    if kind == "terms":
        return {name: packed[..., j] for j, name in enumerate(TERMS if names is None else names)}
    return {name: packed[..., sl] for name, sl in _LOG_SLICES.items()}


class NavEnv(EnvBase):
    """Batched torchrl env over a :class:`NavSim` (CPU, float32 tensors)."""

    _batch_locked = True

    def __init__(self, sim: NavSim, device: str = "cpu"):
        B = sim.B
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.sim = sim
        f32 = torch.float32
        self.observation_spec = Composite(
            observation=Unbounded((B, sim.obs_dim), dtype=f32),
            log=Unbounded((B, len(LOG_COLUMNS)), dtype=f32),
            terms=Unbounded((B, len(sim.term_names)), dtype=f32),
            shape=(B,),
        )
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(B, sim.act_dim), dtype=f32)
        self.reward_spec = Unbounded((B, 1), dtype=f32)
        flag = Categorical(n=2, shape=(B, 1), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(B,))

    # -------------------------------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self.sim.seed(0 if seed is None else int(seed))

    @staticmethod
    def _t(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

    def _log_t(self, log: dict, outcome: np.ndarray) -> torch.Tensor:
        return self._t(np.concatenate([*(log[k] for k in LOG_KEYS), outcome[:, None]], axis=1))

    def _terms_t(self, terms: dict | None) -> torch.Tensor:
        if terms is None:
            return torch.zeros(self.sim.B, len(self.sim.term_names))
        return self._t(np.stack([terms[k] for k in self.sim.term_names], axis=1))

    def _reset(self, tensordict=None, **kwargs) -> TensorDict:
        ids = None
        if tensordict is not None and "_reset" in tensordict.keys():  # noqa: SIM118 (TensorDict)
            mask = tensordict.get("_reset").reshape(self.sim.B).numpy()
            ids = np.flatnonzero(mask)
        self.sim.reset(ids)
        done = torch.from_numpy(self.sim.done.copy()).unsqueeze(-1)
        if ids is None or ids.size == self.sim.B:
            obs, log = self._t(self.sim.observe()), self._log_t(self.sim.log(), self.sim.outcome)
        else:  # a partial reset: torchrl takes the reset rows only, so only they are computed
            obs = torch.zeros(self.sim.B, self.sim.obs_dim)
            log = torch.zeros(self.sim.B, len(LOG_COLUMNS))
            obs[ids] = self._t(self.sim.observe(ids))
            log[ids] = self._log_t(self.sim.log(ids), self.sim.outcome[ids])
        return TensorDict._new_unsafe(  # the keys and shapes are the specs' by construction
            {
                "observation": obs,
                "log": log,
                "terms": self._terms_t(None),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
            },
            batch_size=self.batch_size,
        )

    def _step(self, tensordict) -> TensorDict:
        out = self.sim.step(tensordict.get("action").detach().numpy())
        term = torch.from_numpy(out["terminated"]).unsqueeze(-1)
        trunc = torch.from_numpy(out["truncated"]).unsqueeze(-1)
        return TensorDict._new_unsafe(  # the keys and shapes are the specs' by construction
            {
                "observation": self._t(out["obs"]),
                "reward": self._t(out["reward"]).unsqueeze(-1),
                "terms": self._terms_t(out["terms"]),
                "log": self._log_t(out["log"], out["outcome"]),
                "done": term | trunc,
                "terminated": term,
                "truncated": trunc,
            },
            batch_size=self.batch_size,
        )
