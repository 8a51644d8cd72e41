"""idc.algos.a2c_extra: the mean-head initial scale and the pre-tanh mean penalty."""

from __future__ import annotations

import pytest
import torch

from idc.algos import a2c_extra
from idc.models import policy as pol


def test_scale_mean_head_shrinks_the_initial_mean_action():
    torch.manual_seed(0)
    actor = pol.make_actor(30, 4, hidden=[16, 16])
    obs = torch.randn(64, 30)
    before = pol.mean_net(actor)(obs).abs().mean()
    a2c_extra.scale_mean_head(actor, 0.01)
    after = pol.mean_net(actor)(obs).abs().mean()
    assert after < 0.02 * before
    with pytest.raises(ValueError):
        a2c_extra.scale_mean_head(actor, 0.0)


def test_mean_penalty_pulls_the_pre_tanh_mean_toward_zero():
    torch.manual_seed(0)
    actor = pol.make_actor(30, 4, hidden=[16, 16])
    obs = torch.randn(64, 30)
    body = pol.mean_net(actor).body
    with torch.no_grad():
        body[-1].bias.fill_(3.0)  # a saturated mean
    opt = torch.optim.SGD(actor.parameters(), lr=0.1)
    start = float(body(obs).pow(2).mean())
    for _ in range(20):
        opt.zero_grad()
        a2c_extra.mean_penalty(actor, obs, 1.0).backward()
        opt.step()
    assert float(body(obs).pow(2).mean()) < 0.5 * start
    assert float(a2c_extra.mean_penalty(actor, obs, 0.0)) == 0.0
