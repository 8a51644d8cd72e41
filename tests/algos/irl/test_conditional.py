"""One-step MaxEnt IRL with an importance-sampled partition function (idc/algos/irl/conditional.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from idc.algos.irl import conditional as C
from idc.algos.irl import eval as irl_eval
from idc.algos.irl.ciirl import check_estimator_config, env_round
from idc.algos.irl.maxent import NonFiniteError
from idc.config import IrlConfig
from idc.errors import ConfigError
from idc.models.reward_net import RewardNet, make_reward_optimizer
from tests.algos.irl.test_eval import _straight_walk


def _walks():
    """Two straight walks (different speeds), one toy scene: transitions with known successors."""
    import pandas as pd

    a, b = _straight_walk(n_steps=8, speed=1.2, goal_x=9.5), _straight_walk(n_steps=8, speed=0.9, goal_x=9.5)
    b["episode"] = 8
    return pd.concat([a, b], ignore_index=True)


def test_expert_transitions_pair_each_row_with_its_successor():
    df = _walks()
    tr = C.expert_transitions(df.sample(frac=1.0, random_state=1), {"toy": 0.4})
    assert len(tr) == 14  # 2 × (8 − 1): the last row of each walk has no successor
    cols = [f"f{j:02d}" for j in range(24)]
    first = df[df["episode"] == 7]
    np.testing.assert_allclose(tr.now[0], first[cols].to_numpy()[0])
    np.testing.assert_allclose(tr.next[0], first[cols].to_numpy()[1])
    np.testing.assert_allclose(tr.action[0], [1.2, 0.0])
    assert np.all(tr.dt == 0.4) and tr.state.shape == (14, 24)


def test_sampling_policy_starts_broad_keeps_its_std_bounds_and_is_gaussian():
    q = C.SamplingPolicy(init_std=1.0, min_std=0.3, max_std=1.0, seed=0)
    s = torch.randn(5, 24)
    mean, log_std = q(s)
    assert torch.allclose(mean, torch.zeros(5, 2)) and torch.allclose(log_std.exp(), torch.ones(5, 2))
    a = torch.randn(5, 3, 2)
    ref = torch.distributions.Normal(torch.zeros(2), torch.ones(2)).log_prob(a).sum(-1)
    torch.testing.assert_close(q.log_prob(s, a), ref)
    with torch.no_grad():
        q.net[-1].bias[2:] = -5.0
    assert torch.allclose(q(s)[1].exp(), torch.full((5, 2), 0.3))


def _auc(net, df):
    real, pert = irl_eval.next_step_pairs(df, 0.4)
    return irl_eval.compare_aucs(net, real, pert)["reward/auc"]


def test_conditional_update_learns_to_prefer_the_real_step_and_is_deterministic():
    df = _walks()
    tr = C.expert_transitions(df, 0.4)
    results = []
    for _ in range(2):
        net = RewardNet([f"f{i}" for i in range(24)], "v", hidden_sizes=(32, 32), seed=0)
        opt = make_reward_optimizer(net, 3e-3, 0.0)
        q = C.SamplingPolicy(seed=1)
        q_opt = torch.optim.Adam(q.parameters(), lr=1e-3)
        before = _auc(net, df)
        out = C.conditional_update(net, opt, q, q_opt, tr, generator=torch.Generator().manual_seed(0),
                                   steps=60, batch=32, samples=8)
        results.append((out, _auc(net, df), [p.detach().clone() for p in net.parameters()]))
    (out, after, params), (out2, _, params2) = results
    assert after > max(before, 0.9), (before, after)  # never trained on the rotated / re-speeded steps
    assert out == out2 and all(torch.equal(a, b) for a, b in zip(params, params2))
    assert 1.0 <= out["ess"] <= 9.0 and 0.3 <= out["q_std"] <= 1.0 and out["loss"] >= 0.0


def test_conditional_update_restores_everything_on_a_non_finite_loss():
    df = _walks()
    tr = C.expert_transitions(df, 0.4)
    net = RewardNet([f"f{i}" for i in range(24)], "v", hidden_sizes=(8,), seed=0)
    opt = make_reward_optimizer(net, 1e-3, 0.0)
    q = C.SamplingPolicy(seed=1)
    q_opt = torch.optim.Adam(q.parameters(), lr=1e-3)
    with torch.no_grad():
        net.g[-1].bias.fill_(math.nan)
    saved = [p.detach().clone() for p in (*net.parameters(), *q.parameters())]
    with pytest.raises(NonFiniteError, match="step 1/3"):
        C.conditional_update(net, opt, q, q_opt, tr, generator=torch.Generator().manual_seed(0), steps=3,
                             batch=8, samples=4)
    now = [p.detach() for p in (*net.parameters(), *q.parameters())]
    assert all(torch.equal(a, b) or (a.isnan().all() and b.isnan().all()) for a, b in zip(saved, now))


def test_env_rounds_and_estimator_config_checks():
    irl = SimpleNamespace(env_every=20, rounds=50)
    assert [k for k in range(51) if env_round(irl, k)] == [0, 20, 40, 50]
    assert all(env_round(SimpleNamespace(env_every=1, rounds=3), k) for k in range(4))
    check_estimator_config(IrlConfig())  # the defaults are valid
    for bad, match in (({"estimator": "nope"}, "irl.estimator"), ({"env_every": 0}, "irl.env_every"),
                       ({"cond_samples": 0}, "irl.cond_samples"), ({"sampler_min_std": 2.0}, "sampler_min_std"),
                       ({"replay": -1}, "irl.replay")):
        with pytest.raises(ConfigError, match=match):
            check_estimator_config(IrlConfig(**bad))


def test_memory_transitions_give_every_successor_the_real_previous_velocity():
    df = _walks()
    tr = C.expert_transitions(df, 0.4, memory=True)
    assert tr.layout.dim == 26 and tr.layout.names[:24] == C.SOCIAL_LAYOUT.names
    idx = np.array([0, 3, 9])
    nxt = tr.next_input(idx)
    np.testing.assert_allclose(nxt[:, :24], tr.next[idx])
    np.testing.assert_allclose(nxt[:, 24:], tr.now[idx, 22:24])  # v_t, the own velocity of sigma_t
    acts = np.stack([tr.action[idx], tr.action[idx] * 0.5, -tr.action[idx]], axis=1)
    succ = C._successors(tr, idx, acts)
    assert succ.shape == (3, 3, 26)
    prev = np.repeat((tr.now[idx, 22:24] / 1.5)[:, None, :], 3, axis=1)
    np.testing.assert_allclose(succ[..., 24:], prev)  # the walker's past is the same for every action
    np.testing.assert_allclose(succ[..., 22:24], acts / 1.5)
    np.testing.assert_allclose(succ[:, 0, :24], C.normalise_social(tr.next[idx]))  # j = 0: the expert's


def test_anchor_pins_the_mean_expert_logit_and_memory_nets_train():
    df = _walks()
    tr = C.expert_transitions(df, 0.4, memory=True)
    full = torch.as_tensor(C.normalise_reward_input(tr.next_input(np.arange(len(tr))), tr.layout), dtype=torch.float32)
    real, pert = irl_eval.next_step_pairs(df, 0.4, memory=True)
    g = {}
    for anchor in (0.0, 1.0):
        lay = C.SOCIAL_MEMORY_LAYOUT
        net = RewardNet(lay.names, lay.version, hidden_sizes=(32, 32), seed=0)
        with torch.no_grad():
            net.g[-1].bias.fill_(1.0)  # the level, as irl.reward_init_bias
        opt = make_reward_optimizer(net, 3e-3, 0.0)
        q = C.SamplingPolicy(seed=1)
        q_opt = torch.optim.Adam(q.parameters(), lr=1e-3)
        out = C.conditional_update(net, opt, q, q_opt, tr, generator=torch.Generator().manual_seed(0),
                                   steps=60, batch=32, samples=8, anchor=anchor, level=1.0)
        with torch.no_grad():
            g[anchor] = float(net.logits(full).mean())
        assert out["loss"] >= 0.0 and math.isfinite(out["g_expert"])
        assert irl_eval.compare_aucs(net, real, pert)["reward/auc"] > 0.9  # never trained on the perturbations
    # measured: 1.04 with the anchor, 2.27 without (the likelihood leaves the constant free)
    assert abs(g[1.0] - 1.0) < 0.2 < abs(g[0.0] - 1.0), g


def test_memory_needs_the_conditional_estimator_and_a_non_negative_anchor():
    with pytest.raises(ConfigError, match="irl.memory"):
        check_estimator_config(IrlConfig(estimator="maxent"))
    check_estimator_config(IrlConfig(estimator="maxent", memory=False))
    with pytest.raises(ConfigError, match="irl.anchor"):
        check_estimator_config(IrlConfig(anchor=-1.0))
