"""Sample-based maximum-entropy deep IRL (MEDIRL), MODEL.md §8.1–8.4, plus an exact tabular reference.

The MaxEnt model (§8.1) gives a trajectory ζ = (σ_0 … σ_{T−1}) the probability
p_θ(ζ) ∝ exp(Σ_t R_θ(σ_t)). The log-likelihood gradient of expert data is Eq. (11),

    ∇_θ log L_D = Σ_s (μ_E(s) − E_{π_θ}[μ(s)]) ∂R_θ(s)/∂θ,

and §8.4 replaces both visitation measures by their empirical (sample) measures: expert states from GOED and
states visited by the current policy π_θ (re-trained on R_θ every IRL round, so the weights are uniform;
optional self-normalised importance weights are Guided Cost Learning's, :func:`gcl_weights`). The
surrogate loss :func:`maxent_loss` is

    ℓ(θ) = −mean_{B_E} R_θ + Σ_{B_π} w R_θ / Σ w,

whose gradient is exactly −(1/T)·(11) with μ normalised to a probability per time step (§8.1). The L2
weight decay 10⁻⁴ (the Gaussian prior of §8.3) lives in the optimizer (A29), not in ℓ.
:func:`reward_update` is step 3 of the CIIRL loop (§8.7).

The second half of the module is an exact MaxEnt IRL reference on a finite MDP with deterministic
dynamics (soft value iteration, the MaxEnt policy, exact expected visitation by a forward pass, the exact
log-likelihood and its gradient μ_E − E[μ]). No library ships one that fits the torch API here, so it is
written by hand; it exists to test the estimator and is small enough to audit. It loops over time steps
only.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch

from idc.errors import IdcError

__all__ = [
    "LOSSES",
    "NonFiniteError",
    "chain_adjacency",
    "exact_log_likelihood",
    "exact_loglik_grad",
    "expected_visitation",
    "gcl_weights",
    "logistic_loss",
    "maxent_loss",
    "path_log_prob",
    "reward_update",
    "sample_paths",
    "soft_value_iteration",
]

RewardFn = Callable[[torch.Tensor], torch.Tensor]


class NonFiniteError(IdcError, FloatingPointError):
    """The IRL loss or its gradient became NaN/inf; the reward net was restored to its pre-update state."""


# ------------------------------------------------------------------------------ sample-based estimator


def _rewards(net: RewardFn, feats: torch.Tensor) -> torch.Tensor:
    """R(feats) as a flat ``(N,)`` tensor; ``net`` may return ``(N,)`` or ``(N, 1)``."""
    r = net(feats)
    if r.ndim == 2 and r.shape[-1] == 1:
        r = r.squeeze(-1)
    if r.shape != feats.shape[:1]:
        raise ValueError(
            f"reward function must map ({feats.shape[0]}, D) to ({feats.shape[0]},), got {tuple(r.shape)}"
        )
    return r


def _weighted_mean(r: torch.Tensor, w: torch.Tensor | None, what: str) -> torch.Tensor:
    if w is None:
        return r.mean()
    w = torch.as_tensor(w, dtype=r.dtype, device=r.device).detach()
    if w.shape != r.shape:
        raise ValueError(f"{what} weights must have shape {tuple(r.shape)}, got {tuple(w.shape)}")
    total = w.sum()
    if not bool(torch.isfinite(w).all()) or bool((w < 0).any()) or not bool(total > 0):
        raise ValueError(f"{what} weights must be finite, non-negative and not all zero")
    return (w * r).sum() / total


def maxent_loss(
    net: RewardFn,
    expert_feats: torch.Tensor,
    policy_feats: torch.Tensor,
    policy_weights: torch.Tensor | None = None,
    *,
    expert_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Sample-based MaxEnt IRL loss ℓ(θ) of MODEL.md §8.4 (a scalar tensor to minimise).

    Args:
        net: reward function mapping ``(N, D)`` features to ``(N,)`` (or ``(N, 1)``) rewards, e.g.
            :class:`idc.models.reward_net.RewardNet` on normalised 24-D σ.
        expert_feats: ``(N_E, D)`` expert states (GOED), one row per expert step.
        policy_feats: ``(N_π, D)`` states visited by the current policy π_θ.
        policy_weights: optional ``(N_π,)`` non-negative importance weights, self-normalised here
            (:func:`gcl_weights`); ``None`` means uniform (§8.4 default).
        expert_weights: optional ``(N_E,)`` weights of the expert measure, self-normalised (``None`` =
            uniform). With exact visitation distributions as weights over all states this is the
            tabular Eq. (11).

    Returns ``−Σ w_E R(expert)/Σ w_E + Σ w R(policy)/Σ w``. Weights are treated as constants (detached),
    so the gradient is −(μ̂_E − μ̂_π)·∂R/∂θ, i.e. −(1/T) times Eq. (11) with per-step-normalised
    visitation. The value itself is not a log-likelihood: R's constant offset cancels in it (§8.4).
    """
    if expert_feats.ndim != 2 or policy_feats.ndim != 2 or expert_feats.shape[1] != policy_feats.shape[1]:
        raise ValueError(
            f"expert and policy features must be (N, D) with the same D, got {tuple(expert_feats.shape)} "
            f"and {tuple(policy_feats.shape)}"
        )
    if expert_feats.shape[0] == 0 or policy_feats.shape[0] == 0:
        raise ValueError("maxent_loss needs at least one expert and one policy state")
    r_e = _rewards(net, expert_feats)
    r_p = _rewards(net, policy_feats)
    return -_weighted_mean(r_e, expert_weights, "expert") + _weighted_mean(r_p, policy_weights, "policy")


def logistic_loss(
    net: torch.nn.Module,
    expert_feats: torch.Tensor,
    policy_feats: torch.Tensor,
) -> torch.Tensor:
    """The discriminator (logistic) form of the sample-based MaxEnt estimator, a scalar to minimise:

        ℓ(θ) = mean_{B_E} softplus(−g_θ) + mean_{B_π} softplus(g_θ),

    the cross-entropy of telling expert states from learner states with the logit g_θ(σ) (``net.logits``;
    a net without ``logits`` is used as the logit itself). Its minimiser is g = log μ_E/μ_π, the log density
    ratio of the two visitation measures (Finn et al. 2016, "A connection between GANs, inverse RL and
    energy-based models": with the sampler's density absorbed into the learned energy this is GCL's
    objective). Its gradient is −mean_{B_E} (1 − D) ∂g + mean_{B_π} D ∂g with D = sigmoid(g): the MaxEnt
    gradient (:func:`maxent_loss`) with each state weighted by how badly it is classified, so states the
    reward already separates stop pulling it, where the linear surrogate keeps pushing them to the tanh's
    ends. R_θ = ½(tanh g − 1) is increasing in g, so rankings by R and by g agree.
    """
    if expert_feats.ndim != 2 or policy_feats.ndim != 2 or expert_feats.shape[1] != policy_feats.shape[1]:
        raise ValueError(
            f"expert and policy features must be (N, D) with the same D, got {tuple(expert_feats.shape)} "
            f"and {tuple(policy_feats.shape)}"
        )
    if expert_feats.shape[0] == 0 or policy_feats.shape[0] == 0:
        raise ValueError("logistic_loss needs at least one expert and one policy state")
    logits = getattr(net, "logits", net)
    g_e = _rewards(logits, expert_feats)
    g_p = _rewards(logits, policy_feats)
    return torch.nn.functional.softplus(-g_e).mean() + torch.nn.functional.softplus(g_p).mean()


#: the reward-update losses, by ``irl.estimator``
LOSSES = {"maxent": maxent_loss, "logistic": logistic_loss}


def gcl_weights(
    traj_returns: torch.Tensor,
    traj_log_q: torch.Tensor,
    *,
    groups: torch.Tensor | None = None,
    traj_index: torch.Tensor | None = None,
) -> torch.Tensor:
    """Self-normalised Guided-Cost-Learning importance weights (Finn et al. 2016; MODEL.md §8.4 option).

    For J sampled trajectories with returns Σ_t R_θ(σ_t) (``traj_returns``, ``(J,)``) and log-probabilities
    log q(ζ | s_0) under the sampling policy (``traj_log_q``, ``(J,)``; the start-state density cancels),
    ``w_j ∝ exp(R_θ(ζ_j) − log q(ζ_j))`` estimates p_θ(ζ)/q(ζ) up to the partition function Z_θ(s_0).

    Z_θ depends on the start state, so weights are only comparable among trajectories from the same start.
    ``groups`` (``(J,)`` int labels, e.g. the start-state id) normalises within each group, giving each
    group a total mass proportional to its number of samples (the empirical start distribution is kept).
    Without ``groups`` all trajectories are assumed to share one start distribution and are normalised
    together (exact when the start state is fixed). Weights sum to 1 and carry no gradient.

    If ``traj_index`` (``(N_π,)`` int, the trajectory of each policy state) is given, the per-state weights
    ``w[traj_index]`` are returned, ready for ``maxent_loss(policy_weights=...)``: a trajectory's weight is
    then spread over all its states, which is the per-step normalisation of §8.1.
    """
    traj_returns = torch.as_tensor(traj_returns)
    out_dtype = traj_returns.dtype if traj_returns.is_floating_point() else torch.get_default_dtype()
    logw = (traj_returns.to(torch.float64) - torch.as_tensor(traj_log_q).to(torch.float64)).detach()
    if logw.ndim != 1:
        raise ValueError(f"traj_returns and traj_log_q must be (J,), got {tuple(logw.shape)}")
    if groups is None:
        w = torch.softmax(logw, dim=0)
    else:
        g = torch.as_tensor(groups, dtype=torch.long, device=logw.device)
        _, g = torch.unique(g, return_inverse=True)
        n_g = int(g.max()) + 1
        m = torch.full((n_g,), -torch.inf, dtype=logw.dtype).scatter_reduce(0, g, logw, "amax")
        e = torch.exp(logw - m[g])
        z = torch.zeros(n_g, dtype=logw.dtype).index_add(0, g, e)
        counts = torch.bincount(g, minlength=n_g).to(logw.dtype)
        w = e / z[g] * counts[g] / logw.numel()
    w = w.to(out_dtype)
    return w if traj_index is None else w[torch.as_tensor(traj_index, dtype=torch.long)]


def _minibatch(n: int, batch: int, generator: torch.Generator) -> torch.Tensor:
    """``batch`` indices into range(n): without replacement when n ≥ batch, otherwise with replacement."""
    if n >= batch:
        return torch.randperm(n, generator=generator)[:batch]
    return torch.randint(0, n, (batch,), generator=generator)


def reward_update(
    net: torch.nn.Module,
    opt: torch.optim.Optimizer,
    expert_feats: torch.Tensor,
    policy_feats: torch.Tensor,
    *,
    generator: torch.Generator,
    steps: int = 10,
    batch: int = 512,
    policy_weights: torch.Tensor | None = None,
    loss: str = "maxent",
) -> float:
    """Step 3 of the CIIRL loop (MODEL.md §8.7): ``steps`` optimizer steps on :func:`maxent_loss`
    (``loss="maxent"``) or :func:`logistic_loss` (``"logistic"``).

    Each step draws ``batch`` expert rows of ``expert_feats`` ``(N_E, D)`` and ``batch`` policy rows of
    ``policy_feats`` ``(N_π, D)`` using only ``generator``: without replacement when a set has at least
    ``batch`` rows, with replacement otherwise. With ``policy_weights`` ``(N_π,)`` (e.g. from
    :func:`gcl_weights`; any non-negative scale) the policy rows are instead drawn with replacement with
    probability ∝ w and averaged uniformly, an unbiased minibatch estimate of the self-normalised weighted
    mean of :func:`maxent_loss` (rows of weight 0 are never drawn). ``opt`` is normally
    :func:`idc.models.reward_net.make_reward_optimizer`.

    Returns the mean loss over the steps. Raises :class:`NonFiniteError` if a loss or gradient is NaN/inf;
    the net's parameters and the optimizer state are then restored to what they were when the call began
    (the caller keeps its last good checkpoint as well).
    """
    if steps < 1 or batch < 1:
        raise ValueError(f"steps and batch must be ≥ 1, got steps={steps}, batch={batch}")
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    loss_fn = LOSSES[loss]
    params = [p for p in net.parameters() if p.requires_grad]
    dtype = params[0].dtype if params else torch.get_default_dtype()
    expert_feats = torch.as_tensor(expert_feats, dtype=dtype)
    policy_feats = torch.as_tensor(policy_feats, dtype=dtype)
    if policy_weights is not None:
        policy_weights = torch.as_tensor(policy_weights, dtype=torch.float64).detach()
        if policy_weights.shape != policy_feats.shape[:1]:
            raise ValueError(
                f"policy_weights must be ({policy_feats.shape[0]},), got {tuple(policy_weights.shape)}"
            )
        if not bool(torch.isfinite(policy_weights).all()) or bool((policy_weights < 0).any()):
            raise ValueError("policy_weights must be finite and non-negative")
        if not bool(policy_weights.sum() > 0):
            raise ValueError("policy_weights are all zero")

    net_backup = copy.deepcopy(net.state_dict())
    opt_backup = copy.deepcopy(opt.state_dict())
    losses = []
    for _ in range(steps):
        ie = _minibatch(expert_feats.shape[0], batch, generator)
        if policy_weights is None:
            ip = _minibatch(policy_feats.shape[0], batch, generator)
        else:  # importance resampling: uniform mean over rows drawn ∝ w (unbiased for the weighted mean)
            ip = torch.multinomial(policy_weights, batch, replacement=True, generator=generator)
        value = loss_fn(net, expert_feats[ie], policy_feats[ip])
        opt.zero_grad(set_to_none=True)
        finite = bool(torch.isfinite(value))
        if finite:
            value.backward()
            finite = all(p.grad is None or bool(torch.isfinite(p.grad).all()) for p in params)
        if not finite:
            net.load_state_dict(net_backup)
            opt.load_state_dict(opt_backup)
            opt.zero_grad(set_to_none=True)
            raise NonFiniteError(
                f"reward_update: non-finite loss or gradient at step {len(losses) + 1}/{steps} "
                f"(loss={float(value.detach())}); reward net restored to its state before the update"
            )
        opt.step()
        losses.append(float(value.detach()))
    return sum(losses) / len(losses)


# ------------------------------------------------------------------------- exact tabular reference


def chain_adjacency(n_states: int) -> torch.Tensor:
    """``(N, N)`` bool successor matrix of a 1-D chain with actions left / stay / right.

    Moves off either end are not available (rather than turning into "stay"), so every state path has
    exactly one action sequence and the MaxEnt path distribution has no multiplicity factors.
    """
    idx = torch.arange(n_states)
    return (idx[:, None] - idx[None, :]).abs() <= 1


def soft_value_iteration(
    reward: torch.Tensor, adjacency: torch.Tensor, horizon: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Finite-horizon soft value iteration on a deterministic MDP given by its successor matrix.

    Args:
        reward: ``(N,)`` state reward R(s) (differentiable).
        adjacency: ``(N, N)`` bool, ``adjacency[s, s']`` if s' is reachable from s in one step; every row
            needs at least one successor.
        horizon: T, the number of states in a path (s_0 … s_{T−1}).

    Returns ``values`` ``(T, N)`` with V_{T−1} = R and V_t(s) = R(s) + log Σ_{s'} exp V_{t+1}(s'), so that
    V_0(s_0) = log Z(s_0) = log Σ_{paths from s_0} exp Σ_t R(s_t); and the MaxEnt policy ``(T−1, N, N)``,
    ``policy[t, s, s'] = P(s_{t+1} = s' | s_t = s) = exp(V_{t+1}(s') − V_t(s) + R(s))``.
    """
    if horizon < 1:
        raise ValueError("horizon must be ≥ 1")
    adjacency = adjacency.to(torch.bool)
    if not bool(adjacency.any(dim=1).all()):
        raise ValueError("every state needs at least one successor")
    log_a = torch.zeros(adjacency.shape, dtype=reward.dtype).masked_fill(~adjacency, -torch.inf)
    values = [reward]
    logits = []
    for _ in range(horizon - 1):
        q = values[0][None, :] + log_a  # (N, N): successor values seen from each state
        logits.insert(0, q)
        values.insert(0, reward + torch.logsumexp(q, dim=1))
    v = torch.stack(values)
    pol = torch.softmax(torch.stack(logits), dim=2) if logits else reward.new_zeros((0, *adjacency.shape))
    return v, pol


def expected_visitation(policy: torch.Tensor, p0: torch.Tensor) -> torch.Tensor:
    """Exact state-visitation distributions D_t, ``(T, N)``, by the forward pass D_{t+1} = D_t · P_t.

    ``policy`` ``(T−1, N, N)`` from :func:`soft_value_iteration`; ``p0`` ``(N,)`` the start distribution (any
    non-negative mass: counts give expected counts). ``D.sum(0)`` is E[μ] in counts, ``D.mean(0)`` the
    per-time-step-normalised visitation of §8.1.
    """
    d = [p0.to(policy.dtype)]
    for t in range(policy.shape[0]):
        d.append(d[-1] @ policy[t])
    return torch.stack(d)


def sample_paths(policy: torch.Tensor, p0: torch.Tensor, n: int, generator: torch.Generator) -> torch.Tensor:
    """``n`` state paths ``(n, T)`` (long) drawn from the MaxEnt policy, vectorised over paths."""
    s = torch.multinomial(p0.to(torch.float64), n, replacement=True, generator=generator)
    out = [s]
    for t in range(policy.shape[0]):
        s = torch.multinomial(policy[t].detach().to(torch.float64)[s], 1, generator=generator).squeeze(1)
        out.append(s)
    return torch.stack(out, dim=1)


def path_log_prob(policy: torch.Tensor, paths: torch.Tensor) -> torch.Tensor:
    """log P(s_1 … s_{T−1} | s_0) of each path ``(n, T)`` under ``policy`` ``(T−1, N, N)``: ``(n,)``."""
    t = torch.arange(paths.shape[1] - 1)
    return torch.log(policy[t[None, :], paths[:, :-1], paths[:, 1:]]).sum(dim=1)


def exact_log_likelihood(reward: torch.Tensor, adjacency: torch.Tensor, paths: torch.Tensor) -> torch.Tensor:
    """Σ_j log p_θ(ζ_j | s_0^j) = Σ_j [Σ_t R(s_t^j) − log Z(s_0^j)] for paths ``(J, T)``; differentiable."""
    values, _ = soft_value_iteration(reward, adjacency, paths.shape[1])
    return reward[paths].sum() - values[0][paths[:, 0]].sum()


def exact_loglik_grad(reward: torch.Tensor, adjacency: torch.Tensor, paths: torch.Tensor) -> torch.Tensor:
    """∂/∂R(s) of :func:`exact_log_likelihood`, ``(N,)``: expert counts μ_E minus expected counts E[μ].

    E[μ] is taken from each demonstration's own start state (the start distribution is the expert's),
    so this is the tabular Eq. (11) with ∂R(s)/∂θ = one-hot.
    """
    n = adjacency.shape[0]
    _, policy = soft_value_iteration(reward, adjacency, paths.shape[1])
    mu_e = torch.bincount(paths.reshape(-1), minlength=n).to(reward.dtype)
    p0 = torch.bincount(paths[:, 0], minlength=n).to(reward.dtype)
    return mu_e - expected_visitation(policy, p0).sum(0)
