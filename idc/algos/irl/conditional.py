"""One-step MaxEnt IRL with an importance-sampled partition function (Guided Cost Learning, one decision).

The MaxEnt model (MODEL.md §8.1) says a trajectory's probability grows with exp Σ_t R_θ(σ_t). Conditioned on
the state an expert is in at step t, the model's probability of its next state σ_{t+1} is, for one decision
(no look-ahead, the soft policy of a horizon-1 problem),

    p_θ(σ_{t+1} | s_t) = exp g_θ(σ_{t+1}) / Z_θ(s_t),   Z_θ(s_t) = ∫ exp g_θ(σ'(s_t, a)) da,

with g_θ the reward net's logit (R_θ = ½(tanh g_θ − 1) is increasing in g_θ). The log-likelihood of the
expert transitions is maximised with Z estimated by importance sampling from a *sampling policy* q_φ(a | σ_t)
(Finn et al. 2016, GCL: the demonstration is one of the background samples, each weighted 1/q):

    ℓ(θ) = mean_i [ −g_θ(σ^E_{i,t+1}) + log Σ_{j=0..K} exp(g_θ(σ_{ij}) − log q_φ(a_ij | σ_{i,t})) ],

j = 0 being the expert's own next state, j = 1..K the successors of K actions drawn from q_φ, every member of
the background weighted 1/q_φ (GCL adds the demonstrations to the background samples). This is a
K + 1-way softmax cross-entropy with log-q corrections, ≥ 0.

The sampling policy is the learner of this problem: a Gaussian policy over the velocity [m/s] taken at σ_t
(a small MLP of the normalised σ_t), updated after every reward step towards the current soft-optimal policy
p_θ(a | s_t) by importance-weighted maximum likelihood on its own draws (the M-step of min KL(p_θ ‖ q_φ),
which keeps q_φ covering p_θ, what the estimate of Z needs). Its standard deviation is kept between
``min_std`` (a defensive proposal) and ``max_std`` (the weights ∝ exp g/q favour q's tails, and with a reward
that is flat far from the experts' steps they would widen q without bound, leaving no draws near them). It starts broad (mean 0, std ``init_std``), like an untrained walker.

The successor σ'(s_t, a) of taking velocity a instead of the expert's a_t is the expert's σ_{t+1} moved by
Δ = (a − a_t)·Δt, with own velocity a (:func:`idc.algos.irl.eval.shift_next_features`, exact in a box scene
with at most 4 neighbours; the neighbours are where they are at t+1 whatever the walker does). Training sees
only the draws of q_φ, never the rotated or re-speeded steps the held-out AUC scores.

**Memory** (``memory=True``, :data:`idc.envs.observation.SOCIAL_MEMORY_LAYOUT`, issue 22): g_θ reads σ_{t+1}
and the walker's previous velocity v_t (the own velocity of σ_t), the same for the expert's successor and
every drawn one — one step of the walker's own past, which the issue allows. Without it g_θ cannot tell a
smooth step from a sudden turn of the same speed and heading to the goal.

**Anchor** (``anchor`` > 0): ℓ(θ) is invariant to adding a constant to g_θ (the softmax), so the reward's level
is free and drifts (it did: the IRL loop's learner saw R_θ fall towards −1 and stopped reaching goals).
The loss gets ``anchor · (mean_batch g_θ(σ^E_{t+1}) − level)²``, which pins the batch mean of the expert
logits at ``level`` (R = ½(tanh level − 1) on an average expert step) and leaves the differences, which is
all the likelihood identifies, to ℓ(θ). Not part of MaxEnt: a normalisation of its free constant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch
from torch import nn

from idc.envs.observation import SOCIAL_LAYOUT, SOCIAL_MEMORY_LAYOUT, normalise_reward_input, normalise_social

__all__ = ["SamplingPolicy", "Transitions", "conditional_update", "expert_transitions"]

_FEATURES = tuple(f"f{i:02d}" for i in range(24))


@dataclass
class Transitions:
    """Expert transitions: raw σ_t (N, 24), raw σ_{t+1} (N, 24), the action a_t (N, 2) [m/s], Δt (N,) [s];
    ``state`` is σ_t normalised (the sampling policy's input)."""

    now: np.ndarray
    next: np.ndarray
    action: np.ndarray
    dt: np.ndarray
    memory: bool = False

    @property
    def layout(self):
        """The reward's input layout: :data:`SOCIAL_MEMORY_LAYOUT` with ``memory``, else :data:`SOCIAL_LAYOUT`."""
        return SOCIAL_MEMORY_LAYOUT if self.memory else SOCIAL_LAYOUT

    def next_input(self, idx) -> np.ndarray:
        """Raw reward inputs of the expert's successors σ_{t+1} at ``idx`` (n, 24 or 26: v_t appended)."""
        nxt = self.next[idx]
        return np.concatenate([nxt, self.now[idx, 22:24]], axis=1) if self.memory else nxt

    @property
    def state(self) -> np.ndarray:
        return normalise_social(self.now)

    def __len__(self) -> int:
        return int(self.now.shape[0])


def expert_transitions(df: pd.DataFrame, dt, memory: bool = False) -> Transitions:
    """Every GOED row t of ``df`` whose successor row t+1 (same episode) exists. ``dt``: one float or a
    mapping scene → seconds; ``memory``: the reward reads v_t beside σ_{t+1} (module docstring)."""
    df = df.sort_values(["episode", "step"], kind="stable")
    ep, st = df["episode"].to_numpy(), df["step"].to_numpy()
    rows = np.flatnonzero(np.r_[(ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1), False])
    feats = df[list(_FEATURES)].to_numpy(np.float64)
    act = df[["action_vx", "action_vy"]].to_numpy(np.float64)
    if isinstance(dt, (int, float)):
        dts = np.full(len(df), float(dt))
    else:
        dts = df["scene"].map(lambda s: float(dt[s])).to_numpy(np.float64)
    return Transitions(feats[rows], feats[rows + 1], act[rows], dts[rows], memory=bool(memory))


class SamplingPolicy(nn.Module):
    """q_φ(a | σ_t): a Gaussian over the velocity [m/s] with a mean and per-axis log std from an MLP of the
    normalised σ_t; ``min_std`` ≤ std ≤ ``max_std``. Starts at mean 0, std ``init_std``."""

    def __init__(self, hidden=(64, 64), init_std: float = 1.0, min_std: float = 0.2, max_std: float = 1.0,
                 seed: int = 0):
        super().__init__()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            layers, width = [], 24
            for h in hidden:
                layers += [nn.Linear(width, h), nn.Tanh()]
                width = h
            layers.append(nn.Linear(width, 4))
            self.net = nn.Sequential(*layers)
        with torch.no_grad():
            self.net[-1].weight.zero_()
            self.net[-1].bias.copy_(torch.tensor([0.0, 0.0, math.log(init_std), math.log(init_std)]))
        self.min_log_std, self.max_log_std = math.log(min_std), math.log(max_std)

    def forward(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net(state)
        return out[..., :2], torch.clamp(out[..., 2:], min=self.min_log_std, max=self.max_log_std)

    def log_prob(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """log q(a | σ) for ``action`` (N, K, 2) at ``state`` (N, 24): (N, K)."""
        mean, log_std = self(state)
        z = (action - mean[:, None, :]) / log_std.exp()[:, None, :]
        return (-0.5 * z.pow(2) - log_std[:, None, :] - 0.5 * math.log(2 * math.pi)).sum(-1)


def _successors(tr: Transitions, idx: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Normalised σ' (n, K, D) of taking ``actions`` (n, K, 2) at the states ``idx`` of ``tr`` (D = 24, or
    26 with ``tr.memory``: the previous velocity v_t is the same for every action)."""
    from idc.algos.irl.eval import shift_next_features

    delta = (actions - tr.action[idx, None, :]) * tr.dt[idx, None, None]
    raw = shift_next_features(tr.next_input(idx), delta, actions)
    n, k, d = raw.shape
    return normalise_reward_input(raw.reshape(n * k, d), tr.layout).reshape(n, k, -1)


def conditional_update(net: nn.Module, opt: torch.optim.Optimizer, policy: SamplingPolicy,
                       policy_opt: torch.optim.Optimizer, tr: Transitions, *, generator: torch.Generator,
                       steps: int, batch: int, samples: int, broad: float = 0.0,
                       broad_std: float = 1.0, anchor: float = 0.0, level: float = 1.0) -> dict[str, float]:
    """``steps`` reward steps on ℓ(θ) (module docstring), each on ``batch`` expert transitions of ``tr``
    (drawn with ``generator``) with ``samples`` draws per transition, each followed by one
    importance-weighted maximum-likelihood step of ``policy``. A fraction ``broad`` of the draws comes from
    the initial sampling policy (mean 0, std ``broad_std`` [m/s], state-independent) and the weights use the
    mixture's density (defensive importance sampling), so states far from the experts' steps stay in the
    background after ``policy`` has narrowed onto them. Returns the mean loss ℓ(θ) (without the anchor), the mean effective
    sample size of the weights (1 … K + 1), the policy's mean std [m/s] and the mean expert logit
    ``g_expert`` (``anchor`` > 0 adds ``anchor · (mean g_expert − level)²`` to the loss, module docstring).

    Raises :class:`idc.algos.irl.maxent.NonFiniteError` on a NaN/inf loss or gradient (parameters restored)."""
    import copy

    from idc.algos.irl.maxent import NonFiniteError

    backup = (copy.deepcopy(net.state_dict()), copy.deepcopy(opt.state_dict()),
              copy.deepcopy(policy.state_dict()), copy.deepcopy(policy_opt.state_dict()))
    logits = getattr(net, "logits", net)
    state_all = torch.as_tensor(tr.state, dtype=torch.float32)
    sums = {"loss": 0.0, "ess": 0.0, "q_std": 0.0, "g_expert": 0.0}
    width = tr.layout.dim
    for step in range(steps):
        idx = torch.randint(0, len(tr), (batch,), generator=generator).numpy()
        s = state_all[idx]
        n_broad = round(broad * samples)
        with torch.no_grad():
            mean, log_std = policy(s)
            eps = torch.randn((batch, samples, 2), generator=generator)
            draws = mean[:, None, :] + log_std.exp()[:, None, :] * eps
            draws[:, samples - n_broad:] = broad_std * eps[:, samples - n_broad:]
        acts = torch.cat([torch.as_tensor(tr.action[idx])[:, None, :], draws.double()], dim=1)  # j = 0: expert
        succ = torch.as_tensor(_successors(tr, idx, acts.numpy()), dtype=torch.float32)
        with torch.no_grad():  # importance weights 1/q̄ of every background member, the expert's included
            log_q = policy.log_prob(s, acts.float())
            if n_broad:
                log_b = (-0.5 * (acts.float() / broad_std).pow(2) - math.log(broad_std)
                         - 0.5 * math.log(2 * math.pi)).sum(-1)
                frac = n_broad / samples
                log_q = torch.logaddexp(log_q + math.log1p(-frac), log_b + math.log(frac)) if frac < 1 else log_b
        g = logits(succ.reshape(-1, width)).reshape(batch, samples + 1)
        scores = g - log_q
        ce = (-scores[:, 0] + torch.logsumexp(scores, dim=1)).mean()
        g_expert = g[:, 0].mean()
        loss = ce + anchor * (g_expert - level).pow(2) if anchor > 0 else ce
        opt.zero_grad(set_to_none=True)
        loss.backward()
        params = [p for p in net.parameters() if p.grad is not None]
        if not bool(torch.isfinite(loss)) or not all(bool(torch.isfinite(p.grad).all()) for p in params):
            net.load_state_dict(backup[0]), opt.load_state_dict(backup[1])
            policy.load_state_dict(backup[2]), policy_opt.load_state_dict(backup[3])
            raise NonFiniteError(f"conditional_update: non-finite loss or gradient at step {step + 1}/{steps}")
        opt.step()
        # the sampling policy's step: importance-weighted ML on its own draws, weights ∝ exp g / q
        w = torch.softmax(scores[:, 1:].detach(), dim=1)
        lp = policy.log_prob(s, acts[:, 1:].float())
        q_loss = -(w * lp).sum(1).mean()
        policy_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        policy_opt.step()
        sums["loss"] += float(ce.detach())
        sums["ess"] += float((1.0 / torch.softmax(scores.detach(), 1).pow(2).sum(1)).mean())
        sums["q_std"] += float(log_std.exp().mean())
        sums["g_expert"] += float(g_expert.detach())
    return {k: v / steps for k, v in sums.items()}
