"""The IRL loop's sampling step (MODEL.md §8.7, step 2) and the learner-side statistics of its monitor (step 4).

:func:`sample_episodes` rolls out one stochastic episode per env of a batched
:class:`idc.algos.irl.envs.TaskNavEnv` (:func:`idc.algos.rl.rollout.first_episodes`); its states σ_0 … σ_{T−1}
(the decision states, like the GOED rows, which drop the terminal frame) form B_π, normalised exactly as
RewardNet expects (:data:`idc.envs.observation.SOCIAL_LAYOUT`). :func:`sample_stats` scores a sample's
visitation against the expert histogram (§8.5). The 24-D normalised σ of a learner state is read off the
env output without recomputation (:func:`social_from_td`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from idc.algos.irl import reward_loss
from idc.algos.rl.rollout import first_episodes
from idc.envs.nav_env import unpack
from idc.envs.observation import VEL_SCALE
from idc.envs.task import Outcome

__all__ = ["Sample", "merge", "psi_from_td", "sample_episodes", "sample_stats", "social_from_td"]


@dataclass
class Sample:
    """States of sampled first episodes, flattened over (env, time) for valid steps only.

    features (M, 24) normalised σ (RewardNet input); psi (M, 4) §8.5 descriptor; episode (M,) env index;
    outcomes (B,) int :class:`idc.envs.task.Outcome` codes (``RUNNING`` if still running at the horizon);
    lengths (B,).
    """

    features: np.ndarray
    psi: np.ndarray
    episode: np.ndarray
    outcomes: np.ndarray
    lengths: np.ndarray
    prev: np.ndarray | None = None  # (M, 2) normalised own velocity Δt_E earlier (memory columns)

    def inputs(self, width: int = 24) -> np.ndarray:
        """RewardNet inputs: ``features`` (width 24) or with the memory columns appended (width 26)."""
        if width == self.features.shape[1] or self.prev is None:
            return self.features
        return np.concatenate([self.features, self.prev], axis=1)

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.outcomes == Outcome.GOAL)) if self.outcomes.size else math.nan

    @property
    def collision_rate(self) -> float:
        return float(np.mean(self.outcomes == Outcome.COLLISION)) if self.outcomes.size else math.nan


def social_from_td(td) -> torch.Tensor:
    """Normalised σ (..., 24) of the states in ``td`` (ADM observation + logged own velocity)."""
    obs = td["observation"]
    vel = unpack(td["log"])["velocity"][..., :2] / VEL_SCALE
    return torch.cat([obs[..., 2:24], vel], dim=-1)


def prev_velocity_from_td(td) -> torch.Tensor:
    """Normalised own velocity one expert step earlier (..., 2), the memory columns of
    :data:`idc.envs.observation.SOCIAL_MEMORY_LAYOUT`: v − Δt_E · (logged acceleration), as the env's social
    term computes it (:func:`idc.envs.rewards._social`)."""
    from idc.envs.rewards import EXPERT_DT

    log = unpack(td["log"])
    return (log["velocity"][..., :2] - EXPERT_DT * log["acceleration"][..., :2]) / VEL_SCALE


def psi_from_td(td) -> np.ndarray:
    """§8.5 descriptor ψ (M, 4) of flat states ``td`` [M] from the log and the ``task`` key."""
    log = unpack(td["log"])
    pos = log["pose"][:, :2].double().numpy()
    vel = log["velocity"][:, :2].double().numpy()
    task = td["task"].double().numpy()
    d = task[:, 2:] - pos
    dist = np.hypot(d[:, 0], d[:, 1])
    d0 = np.maximum(np.hypot(*(task[:, 2:] - task[:, :2]).T), 1e-6)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    denom = speed * dist
    cos = np.divide((vel * d).sum(1), denom, out=np.zeros_like(denom), where=denom > 0)
    cmin = log["ped_dist"].double().numpy().min(axis=1)
    return reward_loss.descriptor(dist / d0, cmin, speed, cos)


def sample_episodes(env, actor, seed: int, chunk: int = 25, max_steps: int | None = None) -> Sample:
    """Step 2: one stochastic episode per env of the batched ``env`` (a :class:`idc.algos.irl.envs.TaskNavEnv`,
    reset with seeds ``seed·1000 + i``), by :func:`idc.algos.rl.rollout.first_episodes` (batched ``env.rollout``
    calls of ``chunk`` steps up to the longest time-out, at most ``max_steps``); keeps each env's first
    episode (outcome 0 if it was still running when cut).
    """
    B = env.batch_size[0]
    roll, valid, ended = first_episodes(env, actor, [int(seed) * 1000 + i for i in range(B)], chunk=chunk,
                                        max_steps=max_steps)
    done = roll["next", "done"].squeeze(-1)  # (B, T)
    first = torch.argmax(done.long(), dim=1)
    outcome_col = unpack(roll["next", "log"])["outcome"][..., 0]
    outcomes = torch.where(ended, outcome_col[torch.arange(B), first], torch.zeros(B)).long().numpy()
    flat = roll[valid]
    ep = torch.arange(B)[:, None].expand_as(valid)[valid].numpy()
    return Sample(features=social_from_td(flat).double().numpy(), psi=psi_from_td(flat), episode=ep,
                  outcomes=outcomes, lengths=valid.sum(1).numpy(),
                  prev=prev_velocity_from_td(flat).double().numpy())


def merge(samples: Sequence[Sample]) -> Sample:
    """Concatenate samples (episode ids offset so they stay distinct)."""
    off, eps = 0, []
    for s in samples:
        eps.append(s.episode + off)
        off += s.outcomes.size
    prev = None if any(s.prev is None for s in samples) else np.concatenate([s.prev for s in samples])
    return Sample(np.concatenate([s.features for s in samples]), np.concatenate([s.psi for s in samples]),
                  np.concatenate(eps), np.concatenate([s.outcomes for s in samples]),
                  np.concatenate([s.lengths for s in samples]), prev)


def sample_stats(sample: Sample, expert_hist: np.ndarray, net: nn.Module,
                 extra_psi: Sequence[np.ndarray] = (), estimator: str = "plugin") -> dict[str, float]:
    """L_sq against the expert histogram, mean R_θ of the sampled states, success and collision rates.

    The policy histogram pools the sampled states and ``extra_psi`` (the same round's forward-RL decision
    states of the same environment, arrays (B_i, T, 4): row j is env j of batched env i, one cluster
    each): 32 episodes alone are too few, since even 32 *real* GOED
    episodes drawn at random score L̃ ≈ 0.47 against the full expert histogram (128 episodes: 0.08).

    ``estimator``: ``"plugin"`` is Eq. (10) on the pooled histogram; ``"unbiased"`` is
    :func:`idc.algos.irl.reward_loss.squared_error_unbiased` with one cluster per sampled episode and per
    forward-RL env, clipped at 0 (``l_sq``; the unclipped value is ``l_sq_u``, the plug-in ``l_sq_plugin``).
    """
    if estimator not in ("plugin", "unbiased"):
        raise ValueError(f"estimator must be plugin or unbiased, got {estimator!r}")
    parts, groups = [sample.psi], [sample.episode.astype(np.int64)]
    off = int(sample.episode.max()) + 1 if sample.episode.size else 0
    for e in extra_psi:
        e = np.asarray(e, dtype=np.float64)
        if e.ndim == 2:  # flat (M, 4): one cluster per row (no grouping known)
            e = e[:, None, :]
        parts.append(e.reshape(-1, 4))
        groups.append(np.repeat(off + np.arange(e.shape[0]), e.shape[1]))
        off += e.shape[0]
    psi, grp = np.concatenate(parts), np.concatenate(groups)
    cells = reward_loss.cell_index(psi)
    plug = reward_loss.squared_error(expert_hist, reward_loss.visitation_histogram(cells))
    unb = reward_loss.squared_error_unbiased(expert_hist, cells, grp) if np.unique(grp).size > 1 else plug
    with torch.no_grad():
        r = float(net(torch.as_tensor(sample.inputs(int(getattr(net, "in_dim", 24))), dtype=torch.float32)).mean())
    return {"l_sq": max(unb, 0.0) if estimator == "unbiased" else plug, "l_sq_plugin": plug, "l_sq_u": unb,
            "reward": r, "success_rate": sample.success_rate, "collision_rate": sample.collision_rate,
            "episode_steps": float(np.mean(sample.lengths)), "monitor_states": int(psi.shape[0])}
