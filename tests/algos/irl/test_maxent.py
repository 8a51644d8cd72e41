"""Sample-based MaxEnt IRL (MODEL.md §8.3–8.4) against an exact tabular MaxEnt reference."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from idc.algos.irl.maxent import (
    NonFiniteError,
    chain_adjacency,
    exact_log_likelihood,
    exact_loglik_grad,
    expected_visitation,
    gcl_weights,
    maxent_loss,
    path_log_prob,
    reward_update,
    sample_paths,
    soft_value_iteration,
)
from idc.models.reward_net import RewardNet, make_reward_optimizer

F64 = torch.float64
N, T = 10, 12
ADJ = chain_adjacency(N)
EYE = torch.eye(N, dtype=F64)
# A known "true" reward on the chain: a bump around state 7, within [−1, 0] so a RewardNet can represent it.
TRUE_R = -0.9 * (1.0 - torch.exp(-(((torch.arange(N, dtype=F64) - 7.0) / 2.5) ** 2)))
P0 = torch.tensor([1 / 3, 1 / 3, 1 / 3] + [0.0] * (N - 3), dtype=F64)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


class Tabular(torch.nn.Module):
    """Linear reward on one-hot features: R(e_s) = θ_s."""

    def __init__(self, theta: torch.Tensor):
        super().__init__()
        self.theta = torch.nn.Parameter(theta.clone())

    def forward(self, x):
        return x @ self.theta


def visitation(reward, p0, horizon=T):
    """Exact per-step-normalised visitation μ̄ (N,) of the MaxEnt policy for ``reward`` from ``p0``."""
    _, pol = soft_value_iteration(reward, ADJ, horizon)
    return expected_visitation(pol, p0).mean(0)


def brute_force_paths(n_states, horizon, start):
    """All feasible chain paths from ``start`` (test-only enumeration)."""
    out = []
    for steps in itertools.product((-1, 0, 1), repeat=horizon - 1):
        path = [start]
        for a in steps:
            path.append(path[-1] + a)
        if all(0 <= s < n_states for s in path):
            out.append(path)
    return torch.tensor(out)


# ------------------------------------------------------------------------ the reference is exact


def test_soft_value_iteration_matches_path_enumeration():
    n, h = 4, 5
    adj = chain_adjacency(n)
    r = torch.tensor([-0.3, 0.2, -1.0, 0.5], dtype=F64)
    values, pol = soft_value_iteration(r, adj, h)
    assert values.shape == (h, n) and pol.shape == (h - 1, n, n)
    torch.testing.assert_close(pol.sum(-1), torch.ones(h - 1, n, dtype=F64))
    assert (pol[:, ~adj] == 0).all()
    for s0 in range(n):
        paths = brute_force_paths(n, h, s0)
        ret = r[paths].sum(1)
        torch.testing.assert_close(values[0, s0], torch.logsumexp(ret, 0))
        # visitation of the MaxEnt path distribution p(ζ) ∝ exp Σ R equals the forward pass
        p = torch.softmax(ret, 0)
        d_brute = torch.stack([torch.bincount(paths[:, t], weights=p, minlength=n) for t in range(h)])
        d = expected_visitation(pol, torch.nn.functional.one_hot(torch.tensor(s0), n).to(F64))
        torch.testing.assert_close(d, d_brute)
        # and the policy's path probabilities are the MaxEnt ones
        torch.testing.assert_close(path_log_prob(pol, paths), torch.log(p))


def test_exact_gradient_is_expert_minus_expected_counts():
    """∇_R log L = μ_E − E[μ] (the tabular Eq. 11), checked by autograd through soft value iteration."""
    _, pol = soft_value_iteration(TRUE_R, ADJ, T)
    paths = sample_paths(pol, P0, 50, gen(0))
    theta = torch.linspace(-0.5, 0.3, N, dtype=F64).requires_grad_()
    (auto,) = torch.autograd.grad(exact_log_likelihood(theta, ADJ, paths), theta)
    torch.testing.assert_close(exact_loglik_grad(theta.detach(), ADJ, paths), auto)
    # the constant offset of R is unidentifiable: the gradient sums to 0
    assert abs(float(auto.sum())) < 1e-9


# ------------------------------------------------------------------ (a) the loss has gradient (11)


def test_maxent_loss_gradient_with_exact_visitation_is_minus_eq11():
    _, pol = soft_value_iteration(TRUE_R, ADJ, T)
    paths = sample_paths(pol, P0, 200, gen(1))
    mu_e = torch.bincount(paths.reshape(-1), minlength=N).to(F64) / paths.numel()
    p0_e = torch.bincount(paths[:, 0], minlength=N).to(F64) / paths.shape[0]
    theta = torch.linspace(0.2, -0.4, N, dtype=F64)
    mu_pi = visitation(theta, p0_e)

    net = Tabular(theta)
    loss = maxent_loss(net, EYE, EYE, mu_pi, expert_weights=mu_e)
    (grad,) = torch.autograd.grad(loss, net.theta)
    torch.testing.assert_close(grad, -(mu_e - mu_pi))
    # ... which is −(1/(J·T)) × the exact log-likelihood gradient
    torch.testing.assert_close(grad, -exact_loglik_grad(theta, ADJ, paths) / paths.numel())
    # the same with the expert measure given as samples (one one-hot row per expert step)
    loss_rows = maxent_loss(net, EYE[paths.reshape(-1)], EYE, mu_pi)
    (grad_rows,) = torch.autograd.grad(loss_rows, net.theta)
    torch.testing.assert_close(grad_rows, grad)


def test_maxent_loss_gradient_through_reward_net_is_eq11_chain_rule():
    """For a non-linear R_θ: ∇_θ ℓ = −Σ_s (μ_E(s) − μ_π(s)) ∂R_θ(s)/∂θ."""
    net = RewardNet([f"s{i}" for i in range(N)], "chain", hidden_sizes=(16, 16), seed=0).double()
    mu_e = visitation(TRUE_R, P0)
    mu_pi = visitation(torch.zeros(N, dtype=F64), P0)
    grads = torch.autograd.grad(
        maxent_loss(net, EYE, EYE, mu_pi, expert_weights=mu_e), list(net.parameters())
    )
    expected = torch.autograd.grad(-((mu_e - mu_pi) * net(EYE)).sum(), list(net.parameters()))
    for g, e in zip(grads, expected):
        torch.testing.assert_close(g, e)


def test_maxent_loss_weights_are_self_normalised_and_detached():
    net = Tabular(torch.linspace(-1, 0, N, dtype=F64))
    x = EYE[torch.tensor([0, 3, 3, 7])]
    w = torch.tensor([1.0, 2.0, 0.0, 1.0], dtype=F64, requires_grad=True)
    a = maxent_loss(net, EYE, x, w)
    b = maxent_loss(net, EYE, x, 10 * w.detach())
    c = maxent_loss(net, EYE, x[[0, 1, 1, 3]], None)  # weight 2 ≡ duplicated row; weight 0 ≡ dropped
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(a, c)
    a.backward()
    assert w.grad is None
    with pytest.raises(ValueError, match="non-negative"):
        maxent_loss(net, EYE, x, torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=F64))
    with pytest.raises(ValueError, match="same D"):
        maxent_loss(net, EYE, torch.zeros(3, N + 1, dtype=F64))


# --------------------------------------------------- (b) gradient ascent reaches the MaxEnt fixed point


def _fit(net, params, mu_e, p0, reward_of, lr, iters):
    opt = torch.optim.Adam(params, lr=lr)
    for _ in range(iters):
        with torch.no_grad():
            mu_pi = visitation(reward_of(), p0)
        loss = maxent_loss(net, EYE, EYE, mu_pi, expert_weights=mu_e)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return visitation(reward_of(), p0)


def test_tabular_irl_recovers_expert_visitation():
    _, pol = soft_value_iteration(TRUE_R, ADJ, T)
    paths = sample_paths(pol, P0, 2000, gen(2))
    mu_e = torch.bincount(paths.reshape(-1), minlength=N).to(F64) / paths.numel()
    p0_e = torch.bincount(paths[:, 0], minlength=N).to(F64) / paths.shape[0]

    net = Tabular(torch.zeros(N, dtype=F64))
    start = visitation(net.theta.detach(), p0_e)
    mu_pi = _fit(net, [net.theta], mu_e, p0_e, lambda: net.theta, lr=0.1, iters=300)
    assert (mu_e - start).abs().max() > 0.05  # the problem is not trivial
    assert (mu_e - mu_pi).abs().max() < 1e-6  # MaxEnt fixed point μ_E = E[μ]
    # the learned policy also matches the true expert's exact visitation up to sampling noise ...
    assert (mu_pi - visitation(TRUE_R, P0)).abs().max() < 0.01
    # ... and the reward is recovered up to its unidentifiable offset where the expert goes
    learned = net.theta.detach()
    seen = mu_e > 0.01
    err = (learned - learned[seen].mean()) - (TRUE_R - TRUE_R[seen].mean())
    assert err[seen].abs().max() < 0.15


def test_reward_net_irl_recovers_expert_visitation():
    """The same fixed point with the bounded non-linear RewardNet on one-hot features."""
    mu_e = visitation(TRUE_R, P0)
    net = RewardNet([f"s{i}" for i in range(N)], "chain", hidden_sizes=(32, 32), seed=1).double()
    start = visitation(net(EYE).detach(), P0)
    mu_pi = _fit(net, list(net.parameters()), mu_e, P0, lambda: net(EYE), lr=1e-2, iters=300)
    assert (mu_e - start).abs().max() > 0.05
    assert (mu_e - mu_pi).abs().max() < 1e-4


# ---------------------------------------------- (c) the sample-based estimator converges to the exact one


def _sampled_grad(theta, expert_paths, policy_paths, weights=None):
    net = Tabular(theta)
    loss = maxent_loss(net, EYE[expert_paths.reshape(-1)], EYE[policy_paths.reshape(-1)], weights)
    return torch.autograd.grad(loss, net.theta)[0]


def test_sample_estimator_converges_to_exact_gradient():
    theta = torch.linspace(-0.6, 0.0, N, dtype=F64)
    exact = -(visitation(TRUE_R, P0) - visitation(theta, P0))
    _, pol_e = soft_value_iteration(TRUE_R, ADJ, T)
    _, pol_pi = soft_value_iteration(theta, ADJ, T)
    errors = []
    for n in (100, 20000):
        est = _sampled_grad(theta, sample_paths(pol_e, P0, n, gen(10)), sample_paths(pol_pi, P0, n, gen(11)))
        errors.append(float((est - exact).abs().max()))
    assert errors[1] < 0.006
    assert errors[1] < errors[0] / 3


def test_gcl_weights_correct_an_off_policy_sample():
    """Importance-weighted samples of a *different* policy q estimate the exact gradient under π_θ; with
    several start states the weights must be normalised per start (``groups``)."""
    theta = 0.8 * torch.linspace(-1.0, 0.0, N, dtype=F64)  # log Z(s_0) differs strongly between starts
    exact = -(visitation(TRUE_R, P0) - visitation(theta, P0))
    _, pol_e = soft_value_iteration(TRUE_R, ADJ, T)
    _, pol_q = soft_value_iteration(torch.zeros(N, dtype=F64), ADJ, T)  # sampler: the uniform-reward policy
    n = 40000
    expert = sample_paths(pol_e, P0, 20000, gen(20))
    q_paths = sample_paths(pol_q, P0, n, gen(21))
    returns, log_q = theta[q_paths].sum(1), path_log_prob(pol_q, q_paths)
    traj_index = torch.arange(n).repeat_interleave(T)

    w = gcl_weights(returns, log_q, groups=q_paths[:, 0], traj_index=traj_index)
    assert w.shape == (n * T,)
    torch.testing.assert_close(
        w.sum(), torch.tensor(float(T), dtype=F64)
    )  # each trajectory weight × T states
    est = _sampled_grad(theta, expert, q_paths, w)
    assert float((est - exact).abs().max()) < 0.01

    unweighted = _sampled_grad(theta, expert, q_paths)
    ungrouped = _sampled_grad(theta, expert, q_paths, gcl_weights(returns, log_q, traj_index=traj_index))
    assert float((unweighted - exact).abs().max()) > 0.03
    assert float((ungrouped - exact).abs().max()) > 0.03


def test_gcl_weights_single_start_and_properties():
    r = torch.tensor([0.0, 1.0, 2.0], dtype=F64)
    lq = torch.tensor([0.0, 0.0, 1.0], dtype=F64)
    w = gcl_weights(r, lq)
    torch.testing.assert_close(w, torch.softmax(r - lq, 0))
    # groups: each group keeps mass ∝ its count, normalised within the group
    wg = gcl_weights(r, lq, groups=torch.tensor([5, 5, 9]))
    torch.testing.assert_close(
        wg, torch.tensor([2 / 3 * 1 / (1 + torch.e), 2 / 3 * torch.e / (1 + torch.e), 1 / 3], dtype=F64)
    )
    assert not gcl_weights(r.requires_grad_(), lq).requires_grad


# ------------------------------------------------------------------------------------ reward_update


def _data(seed=0, n_e=700, n_p=300, d=24):
    g = gen(seed)
    return torch.randn(n_e, d, generator=g) + 1.0, torch.randn(n_p, d, generator=g) - 1.0


def test_reward_update_is_deterministic_and_learns_the_separation():
    expert, policy = _data()
    outs = []
    for _ in range(2):
        net = RewardNet([f"f{i}" for i in range(24)], "v1", seed=3)
        opt = make_reward_optimizer(net, lr=1e-3)
        with torch.no_grad():
            gap0 = float(net(expert).mean() - net(policy).mean())
        loss = reward_update(net, opt, expert, policy, generator=gen(7), steps=10, batch=512)
        with torch.no_grad():
            gap1 = float(net(expert).mean() - net(policy).mean())
        outs.append((loss, [p.detach().clone() for p in net.parameters()]))
    assert outs[0][0] == outs[1][0]
    assert all(torch.equal(a, b) for a, b in zip(outs[0][1], outs[1][1]))
    assert gap1 > gap0 + 0.05  # expert states now score higher than policy states
    assert -1.0 <= outs[0][0] <= 1.0  # a difference of two means of values in [−1, 0]


def test_reward_update_mean_loss_and_generator_use():
    expert, policy = _data(n_e=40, n_p=30)  # smaller than the batch: sampled with replacement
    net = RewardNet([f"f{i}" for i in range(24)], "v1", hidden_sizes=(8,), seed=0)
    opt = torch.optim.SGD(net.parameters(), lr=0.0)  # frozen net: every step sees the same θ
    g = gen(1)
    loss = reward_update(net, opt, expert, policy, generator=g, steps=3, batch=64)
    g_ref = gen(1)
    with torch.no_grad():
        ref = []
        for _ in range(3):
            ie = torch.randint(0, 40, (64,), generator=g_ref)
            ip = torch.randint(0, 30, (64,), generator=g_ref)
            ref.append(float(maxent_loss(net, expert[ie], policy[ip])))
    assert loss == pytest.approx(sum(ref) / 3, abs=1e-7)
    assert torch.equal(g.get_state(), g_ref.get_state())


def test_reward_update_raises_and_restores_on_non_finite():
    expert, policy = _data()
    net = RewardNet([f"f{i}" for i in range(24)], "v1", hidden_sizes=(16,), seed=0)
    opt = make_reward_optimizer(net, lr=1e-3)
    reward_update(net, opt, expert, policy, generator=gen(0), steps=2, batch=64)  # a good update first
    good = {k: v.clone() for k, v in net.state_dict().items()}
    good_opt_step = opt.state_dict()["state"][0]["step"].clone()

    bad = policy.clone()
    bad[5, 0] = torch.nan  # with this seed row 5 is first drawn at step 7: six good steps precede the failure
    with pytest.raises(NonFiniteError, match=r"step 7/10.*restored"):
        reward_update(net, opt, expert, bad, generator=gen(5), steps=10, batch=64)
    assert all(torch.equal(good[k], v) for k, v in net.state_dict().items())
    assert torch.equal(opt.state_dict()["state"][0]["step"], good_opt_step)
    # the net still works after the failed call
    assert torch.isfinite(
        torch.tensor(reward_update(net, opt, expert, policy, generator=gen(2), steps=1, batch=64))
    )


def test_reward_update_with_weights_resamples_and_never_draws_zero_weight_rows():
    expert, policy = _data(n_e=100, n_p=50)
    bad = policy.clone()
    bad[25:] = torch.nan  # states of weight 0 must never enter a minibatch
    w = torch.cat([torch.ones(25), torch.zeros(25)])
    net = RewardNet([f"f{i}" for i in range(24)], "v1", hidden_sizes=(8,), seed=0)
    opt = torch.optim.SGD(net.parameters(), lr=0.0)
    loss = reward_update(net, opt, expert, bad, generator=gen(0), steps=5, batch=64, policy_weights=w)
    assert math.isfinite(loss)
    with pytest.raises(ValueError, match="all zero"):
        reward_update(net, opt, expert, policy, generator=gen(0), policy_weights=torch.zeros(50))
    with pytest.raises(ValueError, match="non-negative"):
        reward_update(net, opt, expert, policy, generator=gen(0), policy_weights=-torch.ones(50))


def test_logistic_loss_known_value_and_gradient_direction():
    from idc.algos.irl.maxent import logistic_loss

    net = RewardNet([f"f{i}" for i in range(24)], "v1", hidden_sizes=(), seed=0)
    with torch.no_grad():
        net.g[-1].weight.zero_()
        net.g[-1].bias.zero_()
    expert, policy = _data()
    loss = logistic_loss(net, expert, policy)
    assert float(loss.detach()) == pytest.approx(2 * math.log(2.0))  # logit 0 everywhere: log 2 per term
    loss.backward()
    # expert rows have mean +1 per feature, policy rows −1: descending the loss raises the expert's logit
    step = -net.g[-1].weight.grad.squeeze(0)
    assert float(((expert.mean(0) - policy.mean(0)) * step).sum()) > 0
    with pytest.raises(ValueError, match="at least one"):
        logistic_loss(net, expert[:0], policy)


def test_reward_update_logistic_learns_the_separation_and_checks_the_name():
    expert, policy = _data()
    net = RewardNet([f"f{i}" for i in range(24)], "v1", seed=3)
    opt = make_reward_optimizer(net, lr=1e-3)
    with torch.no_grad():
        gap0 = float(net(expert).mean() - net(policy).mean())
    first = reward_update(net, opt, expert, policy, generator=gen(7), steps=5, batch=256, loss="logistic")
    later = reward_update(net, opt, expert, policy, generator=gen(8), steps=5, batch=256, loss="logistic")
    with torch.no_grad():
        gap1 = float(net(expert).mean() - net(policy).mean())
    assert later < first and gap1 > gap0 + 0.05
    with pytest.raises(ValueError, match="loss must be one of"):
        reward_update(net, opt, expert, policy, generator=gen(7), steps=1, loss="nope")
