"""Rollouts of a torchrl actor in a batched :class:`idc.envs.nav_env.NavEnv`, for RL training and the IRL loop.

* :func:`batch_collector`: the torchrl ``Collector`` of (B, T) training batches (stochastic actions), used
  by :class:`idc.algos.rl.trainer.Trainer` (``rl.collector=single``), by the IRL loop's forward RL
  (:func:`idc.algos.irl.forward_rl.forward_rl`) and by its worker process (:mod:`idc.algos.irl.workers`);
* :func:`first_episodes`: one stochastic episode per env from seeded resets, cut at a horizon (the IRL
  loop's sampling step, :func:`idc.algos.irl.sampling.sample_episodes`). A collector cannot do this one: it
  resets finished envs into new episodes and has no seeded reset, so it is batched ``env.rollout`` calls.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

__all__ = ["batch_collector", "first_episodes"]


def batch_collector(env, actor, frames_per_batch: int, total_frames: int = -1):
    """``torchrl.collectors.Collector(env, actor)`` yielding (B, frames_per_batch / B) batches of sampled
    (``ExplorationType.RANDOM``) actions; envs that end are reset by the collector (time-outs are
    truncations: ``truncated`` without ``terminated``)."""
    from torchrl.collectors import Collector

    return Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=total_frames, split_trajs=False,
                     exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)


def first_episodes(env, actor, seeds, chunk: int = 25, max_steps: int | None = None):
    """One stochastic episode per env of the batched ``env``: reset with ``env.reset(seeds=seeds)``, then
    batched ``env.rollout`` calls of ``chunk`` steps (no early break inside a call: envs that finish are
    reset by torchrl and their later steps are discarded), repeated until every env has finished its first
    episode or the longest time-out ``ceil(max t_max / dt)`` (at most ``max_steps``) is reached.

    Returns ``(roll, valid, ended)``: the (B, T) rollout, the (B, T) mask of each env's first episode (up to
    and including its first ``done``) and the (B,) mask of envs whose first episode ended."""
    B = env.batch_size[0]
    td = env.reset(seeds=[int(s) for s in seeds])
    horizon = math.ceil(float(np.max(env.sim.t_max)) / env.sim.s.decision_dt - 1e-9) + 1
    if max_steps is not None:
        horizon = min(horizon, int(max_steps))
    parts, ended, t = [], torch.zeros(B, dtype=torch.bool), 0
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        while t < horizon and not bool(ended.all()):
            n = min(chunk, horizon - t)
            roll = env.rollout(n, actor, auto_reset=False, tensordict=td, break_when_any_done=False)
            parts.append(roll)
            ended |= roll["next", "done"].squeeze(-1).any(1)
            td = step_mdp(roll[:, -1], exclude_action=True)
            t += roll.shape[1]
    roll = torch.cat(parts, dim=1)
    done = roll["next", "done"].squeeze(-1)  # (B, T)
    valid = (done.long().cumsum(1) - done.long()) == 0  # up to and including the first done
    return roll, valid, ended
