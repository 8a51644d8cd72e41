"""The one actor-critic update of the project (MODEL.md §9): A2C and clipped PPO as options of :func:`update`.

Used by RL training (:meth:`idc.algos.rl.trainer.Trainer.iterate`) and by the IRL loop's forward RL
(:func:`idc.algos.irl.forward_rl.forward_rl`), with the options of :class:`UpdateParams`:

* advantages and value targets from torchrl's ``GAE(gamma, lmbda, vectorized=True)``, recomputed with the
  current critic at the start of every epoch, one call per collected (B, T) batch; time-outs are
  truncations that GAE bootstraps (``terminated`` stops the bootstrap, ``done`` the trace);
* ``epochs`` passes over the batch, each split at random into ``minibatches`` Adam steps (gradient norm
  clipped to ``grad_clip``); optional per-minibatch advantage normalisation;
* per minibatch, on flat tensors (observation, action, behaviour log-prob, advantage, value target):

  - ``algo="a2c"``: L_pi = -mean(A · log pi(a|s)), no importance ratio, no clipping;
  - ``algo="ppo"``: L_pi = -mean(min(r A, clip(r, 1-eps, 1+eps) A)), r = pi(a|s) / pi_old(a|s), with the
    clip applied to log r (torchrl's ``ClipPPOLoss``, which this reproduces);
  - L_V = ``value_coef`` · mean((V(s) - G)^2) (torchrl's ``loss_critic_type="l2"``);
  - L_H = -``entropy_coef`` · mean(H[pi(.|s)]) (the Gaussian's analytic entropy);
  - the step minimises L_pi + L_V + L_H, or L_V alone with ``critic_only`` (critic warm-up).

Hand-written on plain tensors, not torchrl's ``A2CLoss`` / ``ClipPPOLoss``: those index a TensorDict per
minibatch, clone it and rebuild the distribution through the ``ProbabilisticActor`` on every call, which was
most of the update's time. :func:`torchrl_loss_terms` computes the same terms with torchrl's losses, and
tests/algos/rl/test_actor_critic.py checks that both agree (A2C and PPO) to float32 rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import distributions as D

from idc.errors import IdcError
from idc.models import policy as pol

__all__ = ["ALGOS", "LearnerParams", "NonFiniteLossError", "UpdateParams", "flat_batch", "make_gae", "policy_loss", "update"]

ALGOS = ("a2c", "ppo")


class NonFiniteLossError(IdcError):
    """A loss or gradient became NaN/inf; the run stops and the last good checkpoint is kept."""


@dataclass(frozen=True)
class UpdateParams:
    """Options of :func:`update` (built by the stages from ``algo.*`` or ``irl.rl_*``)."""

    algo: str = "a2c"  # a2c (no ratio, no clip) | ppo (clipped ratio)
    epochs: int = 1  # passes over each collected batch (GAE recomputed before each)
    minibatches: int = 1  # Adam steps per pass (a random split of the batch)
    gamma: float = 0.99  # discount per decision
    lmbda: float = 0.95  # GAE lambda
    normalize_advantage: bool = False  # per-minibatch (A - mean) / (std + 1e-8)
    entropy_coef: float = 0.0
    value_coef: float = 1.0
    grad_clip: float = 1.0  # max global gradient norm
    clip_epsilon: float = 0.2  # ppo only

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise IdcError(f"actor-critic update: algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.epochs < 1 or self.minibatches < 1:
            raise IdcError(f"actor-critic update: epochs and minibatches must be >= 1, got {self.epochs} and "
                           f"{self.minibatches}")


@dataclass(frozen=True)
class LearnerParams:
    """An actor-critic learner: its update, networks (:func:`idc.models.policy.make_actor` /
    ``make_critic``: hidden sizes, initial log sigma) and Adam (lr, weight decay). The IRL loop's forward RL
    is built from one (:func:`idc.algos.irl.forward_rl.make_forward_rl`; ``irl.rl_*``, ``irl.policy_hidden``,
    ``irl.init_log_std``)."""

    update: UpdateParams
    hidden: tuple[int, ...] = pol.DEFAULT_HIDDEN
    init_log_std: float = pol.DEFAULT_INIT_LOG_STD
    lr: float = 3e-4
    weight_decay: float = 0.0
    obs_dim: int = 24
    act_dim: int = 2


def make_gae(params: UpdateParams, critic):
    """torchrl ``GAE(gamma, lmbda, vectorized=True)`` on ``critic`` (writes ``advantage``, ``value_target``)."""
    from torchrl.objectives.value import GAE

    return GAE(gamma=params.gamma, lmbda=params.lmbda, value_network=critic, vectorized=True)


def flat_batch(gae, batches) -> dict[str, torch.Tensor]:
    """GAE on each (B_i, T) TensorDict of ``batches`` (current critic, no grad), then the flat tensors the
    loss needs, concatenated over the batches: ``obs``, ``action``, ``log_prob`` (behaviour policy), ``adv``
    (N,), ``target`` (N, 1)."""
    parts = []
    with torch.no_grad():
        for b in batches:
            gae(b)
            parts.append((b.get("observation").reshape(-1, b.get("observation").shape[-1]),
                          b.get("action").reshape(-1, b.get("action").shape[-1]),
                          b.get("action_log_prob").reshape(-1),
                          b.get("advantage").reshape(-1),
                          b.get("value_target").reshape(-1, 1)))
    cols = list(zip(*parts))
    return {k: (c[0] if len(c) == 1 else torch.cat(c)) for k, c in
            zip(("obs", "action", "log_prob", "adv", "target"), cols)}


def _dist_module(actor):
    """The actor's plain ``nn.Sequential`` obs -> (loc, scale) (:func:`idc.models.policy.make_actor`)."""
    return actor.module[0].module


def policy_loss(params: UpdateParams, log_prob: torch.Tensor, old_log_prob: torch.Tensor,
                adv: torch.Tensor) -> torch.Tensor:
    """L_pi of one minibatch: A2C -mean(A log pi) or PPO's clipped surrogate (clip on log r, as torchrl)."""
    if params.algo == "a2c":
        return -(log_prob * adv).mean()
    log_w = log_prob - old_log_prob
    gain1 = log_w.exp() * adv
    lo, hi = math.log1p(-params.clip_epsilon), math.log1p(params.clip_epsilon)
    gain2 = log_w.clamp(lo, hi).exp() * adv
    return -torch.minimum(gain1, gain2).mean()


def loss_terms(params: UpdateParams, actor, critic, mb: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``loss_objective`` (L_pi), ``loss_critic`` (L_V), ``loss_entropy`` (L_H) and ``entropy`` of the
    minibatch ``mb`` (keys of :func:`flat_batch`)."""
    loc, scale = _dist_module(actor)(mb["obs"])
    dist = D.Independent(D.Normal(loc, scale, validate_args=False), 1, validate_args=False)
    log_prob = dist.log_prob(mb["action"])
    entropy = dist.entropy().mean()
    value = critic.module(mb["obs"])
    return {"loss_objective": policy_loss(params, log_prob, mb["log_prob"], mb["adv"]),
            "loss_critic": params.value_coef * (mb["target"] - value).pow(2).mean(),
            "loss_entropy": -params.entropy_coef * entropy, "entropy": entropy.detach()}


def torchrl_loss_terms(params: UpdateParams, actor, critic, td) -> dict[str, torch.Tensor]:
    """The same terms from torchrl's ``A2CLoss`` / ``ClipPPOLoss`` on a flat TensorDict ``td`` that holds
    ``advantage`` and ``value_target`` (the reference :func:`loss_terms` is tested against)."""
    from torchrl.objectives import A2CLoss, ClipPPOLoss

    common = {"entropy_bonus": True, "entropy_coeff": params.entropy_coef, "critic_coeff": params.value_coef,
              "loss_critic_type": "l2"}
    loss = (ClipPPOLoss(actor, critic, clip_epsilon=params.clip_epsilon, normalize_advantage=False, **common)
            if params.algo == "ppo" else A2CLoss(actor, critic, **common))
    out = loss(td)
    return {k: out[k] for k in ("loss_objective", "loss_critic", "loss_entropy", "entropy")}


def update(params: UpdateParams, actor, critic, optim: torch.optim.Optimizer, gae, batches,
           generator: torch.Generator | None = None, critic_only: bool = False) -> dict[str, float]:
    """One update on collected batches: ``batches`` is a (B, T) TensorDict or a list of them (e.g. one per
    env of the IRL loop, of different B). ``params.epochs`` passes, each recomputing GAE
    (:func:`flat_batch`), shuffling the N frames with ``torch.randperm(N, generator=generator)`` (``None``:
    the global torch RNG) and taking ``params.minibatches`` Adam steps on the chunks (clip-norm
    ``params.grad_clip`` over the optimizer's parameters); ``critic_only`` minimises L_V alone.

    Returns the means over the steps of ``loss_policy`` (L_pi), ``loss_value`` (L_V), ``entropy`` (nats)
    and ``grad_norm`` (before clipping). Raises :class:`NonFiniteLossError` on a NaN/inf loss or gradient
    (before the step that would apply it)."""
    if not isinstance(batches, (list, tuple)):
        batches = [batches]
    opt_params = [p for g in optim.param_groups for p in g["params"]]
    acc = torch.zeros(4, dtype=torch.float64)  # policy, value, entropy, grad norm: one sync at the end
    n_steps = 0
    for _ in range(params.epochs):
        data = flat_batch(gae, batches)
        n = data["adv"].shape[0]
        perm = torch.randperm(n) if generator is None else torch.randperm(n, generator=generator)
        for idx in perm.chunk(params.minibatches):
            mb = {k: v[idx] for k, v in data.items()}
            if params.normalize_advantage:
                adv = mb["adv"]
                mb["adv"] = (adv - adv.mean()) / (adv.std() + 1e-8)
            out = loss_terms(params, actor, critic, mb)
            total = (out["loss_critic"] if critic_only else
                     out["loss_objective"] + out["loss_critic"] + out["loss_entropy"])
            if not bool(torch.isfinite(total)):
                raise NonFiniteLossError(
                    f"non-finite loss (policy {float(out['loss_objective'].detach()):.4g}, value "
                    f"{float(out['loss_critic'].detach()):.4g}); the run stops, the last good checkpoint is kept")
            optim.zero_grad(set_to_none=True)
            total.backward()
            gn = torch.nn.utils.clip_grad_norm_(opt_params, params.grad_clip, foreach=True)
            if not bool(torch.isfinite(gn)):
                raise NonFiniteLossError("non-finite gradient; the run stops, the last good checkpoint is kept")
            optim.step()
            acc += torch.stack([out["loss_objective"].detach(), out["loss_critic"].detach(), out["entropy"],
                                gn.detach()]).double()
            n_steps += 1
    pol_l, val_l, ent, gn = (acc / n_steps).tolist()
    return {"loss_policy": pol_l, "loss_value": val_l, "entropy": ent, "grad_norm": gn}
