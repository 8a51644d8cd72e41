"""The one actor-critic update (idc.algos.rl.actor_critic): A2C has no ratio and no clip, both options agree with
torchrl's losses, and RL training and the IRL loop's forward RL both call it."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from tensordict import TensorDict

from idc.algos.rl import actor_critic as ac
from idc.models import policy as pol


def _batch(n=64, obs_dim=5, act_dim=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, obs_dim, generator=g)
    action = torch.randn(n, act_dim, generator=g)
    return {"obs": obs, "action": action, "log_prob": torch.randn(n, generator=g) - 2.0,
            "adv": torch.randn(n, generator=g), "target": torch.randn(n, 1, generator=g)}


def _nets(obs_dim=5, act_dim=2, seed=1):
    torch.manual_seed(seed)
    return pol.make_actor(obs_dim, act_dim, (16, 16), math.log(0.4)), pol.make_critic(obs_dim, (16, 16))


def test_a2c_gradient_is_minus_advantage_times_grad_log_pi():
    """A2C's policy gradient is the analytic -mean(A grad log pi): for the state-independent log sigma,
    d log N(a; mu, sigma) / d log sigma = ((a - mu) / sigma)^2 - 1 per action dimension."""
    actor, critic = _nets()
    mb = _batch()
    p = ac.UpdateParams(algo="a2c")
    out = ac.loss_terms(p, actor, critic, mb)
    ls = pol.log_std(actor)
    (g,) = torch.autograd.grad(out["loss_objective"], [ls])
    with torch.no_grad():
        mu = pol.mean_net(actor)(mb["obs"])
        z2 = ((mb["action"] - mu) / ls.exp()) ** 2
        expected = -(mb["adv"][:, None] * (z2 - 1.0)).mean(0)
    torch.testing.assert_close(g, expected, rtol=1e-5, atol=1e-6)


def test_a2c_has_no_ratio_and_ppo_has_a_clipped_one():
    """The behaviour log-prob does not enter A2C at all (no importance ratio, hence nothing to clip); PPO's
    loss depends on it and its gradient vanishes where the ratio is clipped on the side of the advantage."""
    actor, critic = _nets()
    mb = _batch()
    a2c, ppo = ac.UpdateParams(algo="a2c"), ac.UpdateParams(algo="ppo", clip_epsilon=0.2)
    far = {**mb, "log_prob": mb["log_prob"] + 5.0}  # a behaviour policy far from the current one
    assert torch.equal(ac.loss_terms(a2c, actor, critic, mb)["loss_objective"],
                       ac.loss_terms(a2c, actor, critic, far)["loss_objective"])
    assert not torch.equal(ac.loss_terms(ppo, actor, critic, mb)["loss_objective"],
                           ac.loss_terms(ppo, actor, critic, far)["loss_objective"])
    # every ratio tiny (log r ~ -5 < log 0.8) and A > 0: min(rA, clip(r)A) = rA, gradient flows; A < 0: the
    # clipped term 0.8 A is the min and constant, so no gradient
    ls = pol.log_std(actor)
    neg = {**far, "adv": -mb["adv"].abs()}
    (g,) = torch.autograd.grad(ac.loss_terms(ppo, actor, critic, neg)["loss_objective"], [ls])
    assert torch.count_nonzero(g) == 0
    pos = {**far, "adv": mb["adv"].abs()}
    (g,) = torch.autograd.grad(ac.loss_terms(ppo, actor, critic, pos)["loss_objective"], [ls])
    assert torch.count_nonzero(g) == g.numel()


@pytest.mark.parametrize("algo", ["a2c", "ppo"])
def test_loss_terms_equal_torchrls_losses(algo):
    """The plain-tensor loss is torchrl's A2CLoss / ClipPPOLoss (l2 critic, entropy bonus) on the same data."""
    actor, critic = _nets()
    mb = _batch()
    with torch.no_grad():  # behaviour log-probs near the current policy, so that PPO clips some and not all
        loc, scale = actor.module[0].module(mb["obs"])
        mb["log_prob"] = torch.distributions.Normal(loc, scale).log_prob(mb["action"]).sum(-1) \
            + 0.3 * torch.randn(len(mb["adv"]), generator=torch.Generator().manual_seed(5))
    p = ac.UpdateParams(algo=algo, entropy_coef=0.01, value_coef=0.5, clip_epsilon=0.1)
    td = TensorDict({"observation": mb["obs"], "action": mb["action"], "action_log_prob": mb["log_prob"],
                     "advantage": mb["adv"][:, None], "value_target": mb["target"]}, batch_size=[len(mb["adv"])])
    ours, ref = ac.loss_terms(p, actor, critic, mb), ac.torchrl_loss_terms(p, actor, critic, td)
    for k in ("loss_objective", "loss_critic", "loss_entropy", "entropy"):
        torch.testing.assert_close(ours[k].reshape(()), ref[k].reshape(()), rtol=1e-5, atol=1e-6, msg=k)
    params = [*actor.parameters(), *critic.parameters()]
    g1 = torch.autograd.grad(ours["loss_objective"] + ours["loss_critic"] + ours["loss_entropy"], params)
    g2 = torch.autograd.grad(ref["loss_objective"] + ref["loss_critic"] + ref["loss_entropy"], params)
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_bad_options_are_one_line_errors():
    with pytest.raises(ac.IdcError, match="algo must be one of a2c, ppo"):
        ac.UpdateParams(algo="sac")
    with pytest.raises(ac.IdcError, match="epochs and minibatches must be >= 1"):
        dataclasses.replace(ac.UpdateParams(), minibatches=0)


def test_rl_training_and_the_irl_forward_rl_call_the_same_update(tmp_path, monkeypatch):
    """Trainer.iterate (idc rl train) and forward_rl (the IRL loop's learner) both go through
    idc.algos.rl.actor_critic.update, with the typed parameters the stages build from the config."""
    import numpy as np

    from idc.algos.irl import ciirl
    from idc.config import load_config
    from idc.stages import rl_setup
    from idc.stages.algo_params import learner_params, update_params

    calls = []
    real = ac.update

    def spy(params, *args, **kwargs):
        calls.append(params)
        return real(params, *args, **kwargs)

    monkeypatch.setattr(ac, "update", spy)
    cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false", "algo=a2c",
                       "algo.num_envs=2", "algo.frames_per_batch=20", "algo.eval_episodes=1", "env.t_max=2",
                       "profile=quick", "scene=eth", "crowd=random_walk"])
    tr = rl_setup.make_trainer(cfg)
    try:
        tr.iterate()
    finally:
        tr.close()
    assert calls == [update_params(cfg)]
    lp = learner_params(cfg)
    frl = ciirl.make_forward_rl(lp, seed=1)
    env = ciirl.make_task_env(ciirl.learner_config(cfg, t_max=4.0), 2, lambda f: -0.1 * np.ones(len(f)), 3)
    ciirl.forward_rl(frl, [env], steps=4, iterations=1, generator=torch.Generator().manual_seed(0))
    assert calls == [update_params(cfg), lp.update]
    assert lp.update.algo == cfg.irl.rl_algo and calls[0].algo == "a2c"
