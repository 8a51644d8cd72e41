"""DAgger (Ross, Gordon & Bagnell 2011): imitation of a labeller on the student's own state distribution.

The one loop behind both warm starts of the project (labelled deviations, docs/DEVIATIONS.md):

* the robot's, :func:`idc.algos.rl.trainer.pretrain_bc`: a scripted controller (goal-PD or the social-force robot)
  labels the training scenes' states with torque increments or velocity commands;
* the IRL learner's, :func:`idc.algos.irl.bc.warm_start`: a tracking controller on the replaced GOED
  experts' recorded tracks labels GOED-replay states with velocity commands.

Round 0 rolls out the labeller itself; every later round rolls out the student's mean action and labels
every visited state with the labeller's action, so the student learns to recover from its own mistakes
(plain behaviour cloning drifts off the teacher's states). After each round the student's mean
tanh(MLP(s)) is fitted to all labels so far (MSE) and, if given, the critic to the discounted returns of
the rollouts (unfinished tails bootstrapped with 0), ``epochs`` passes of Adam over minibatches.
Hand-written: torchrl has no DAgger.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import torch

from idc.envs.task import Outcome

__all__ = ["dagger"]


def dagger(sims: Sequence, mean: torch.nn.Module, critic: torch.nn.Module | None,
           teacher: Callable[[object], np.ndarray], *, rounds: int, steps: int, epochs: int, lr: float,
           gamma: float, generator: torch.Generator, batch: int = 512, progress=None,
           weight: Callable[[object], np.ndarray] | None = None) -> dict[str, float]:
    """DAgger of ``mean`` (obs (M, D) → action (M, A) in [−1, 1]) on the batched simulators ``sims``
    (:class:`idc.envs.nav_core.NavSim` or :class:`idc.envs.multi.MultiSim`, already reset), labelled by
    ``teacher(sim) -> (B, A)``. Each round steps every sim ``steps`` decisions (envs restart when they end).

    ``critic`` (obs → (M, 1)) is fitted to the discounted returns (``gamma`` per decision) along with the
    actor (None: actor only); one Adam (lr ``lr``) over both. ``progress(round, success, action_mse)`` is
    called after each round. ``weight(sim) -> (B,)`` (None: all 1) weighs each visited state's squared action
    error (the actor's loss is then the weighted mean, sum w e² / sum w; the critic's stays unweighted).
    Returns ``action_mse`` / ``value_mse`` (last minibatch), ``frames`` (decisions rolled out in all) and per
    round ``success_<k>`` / ``collision_<k>`` of the episodes that ended in it (``success_0`` is the teacher's
    own; NaN if none ended).
    """
    T = max(1, int(steps))
    params = [*mean.parameters(), *(critic.parameters() if critic is not None else [])]
    opt = torch.optim.Adam(params, lr=float(lr))
    Xs, Ys, Gs, Ws = [], [], [], []
    out: dict[str, float] = {}
    la = lv = math.nan
    for rnd in range(max(1, int(rounds))):
        outcomes = []
        for s in sims:
            obs = np.zeros((T, s.B, s.obs_dim), np.float32)
            act = np.zeros((T, s.B, s.act_dim), np.float32)
            rew = np.zeros((T, s.B))
            done = np.zeros((T, s.B), bool)
            wts = np.ones((T, s.B), np.float32)
            for t in range(T):
                obs[t] = s.observe()
                if weight is not None:
                    wts[t] = weight(s)
                label = teacher(s)
                if rnd == 0:
                    a = label
                else:
                    with torch.inference_mode():
                        a = mean(torch.as_tensor(obs[t])).numpy().astype(np.float64)
                res = s.step(a)
                act[t], rew[t] = label, res["reward"]
                done[t] = res["terminated"] | res["truncated"]
                if done[t].any():
                    outcomes.append(res["outcome"][done[t]])
                    s.reset(np.flatnonzero(done[t]))
            ret, g = np.zeros((T, s.B)), np.zeros(s.B)
            for t in range(T - 1, -1, -1):
                g = rew[t] + gamma * g * (~done[t])
                ret[t] = g
            Xs.append(torch.as_tensor(obs.reshape(-1, s.obs_dim)))
            Ys.append(torch.as_tensor(act.reshape(-1, s.act_dim)))
            Gs.append(torch.as_tensor(ret.reshape(-1, 1), dtype=torch.float32))
            Ws.append(torch.as_tensor(wts.reshape(-1, 1)))
        oc = np.concatenate(outcomes) if outcomes else np.zeros(0, np.int8)
        out[f"success_{rnd}"] = float(np.mean(oc == Outcome.GOAL)) if oc.size else math.nan
        out[f"collision_{rnd}"] = float(np.mean(oc == Outcome.COLLISION)) if oc.size else math.nan
        X, Y, G, W = torch.cat(Xs), torch.cat(Ys), torch.cat(Gs), torch.cat(Ws)
        for _ in range(max(1, int(epochs))):
            for idx in torch.randperm(len(X), generator=generator).split(int(batch)):
                if weight is None:
                    loss_a = ((mean(X[idx]) - Y[idx]) ** 2).mean()
                else:
                    w = W[idx]
                    loss_a = (w * (mean(X[idx]) - Y[idx]) ** 2).mean(1, keepdim=True).sum() / w.sum().clamp_min(1e-12)
                loss = loss_a
                if critic is not None:
                    loss_v = ((critic(X[idx]) - G[idx]) ** 2).mean()
                    loss = loss + loss_v
                    lv = float(loss_v.detach())
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                la = float(loss_a.detach())
        if progress is not None:
            progress(rnd, out[f"success_{rnd}"], la)
    out.update({"action_mse": la, "value_mse": lv, "frames": float(T * sum(s.B for s in sims) * max(1, int(rounds)))})
    return out
