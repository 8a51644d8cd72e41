"""The CIIRL loop pieces (idc/algos/irl/ciirl.py) on the random-walk TE (no data needed)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from idc.algos.irl import ciirl, reward_loss
from idc.algos.irl.maxent import NonFiniteError
from idc.algos.irl.reward_loss import RewardLossMonitor
from idc.config import load_config
from idc.envs import observation
from idc.models.reward_net import RewardNet, make_reward_optimizer
from idc.stages.algo_params import learner_params


@pytest.fixture(scope="module")
def cfg():
    return load_config(["profile=quick", "tracking.enabled=false", "scene=eth", "crowd=random_walk"])


def _frl(cfg, seed=0):
    return ciirl.make_forward_rl(learner_params(cfg), seed=seed)


def _te_env(cfg, batch, social_fn, seed=0, t_max=12.0):
    return ciirl.make_task_env(ciirl.learner_config(cfg, t_max=t_max), batch, social_fn, seed)


def test_learner_config_is_the_irl_reward(cfg):
    lc = ciirl.learner_config(cfg, t_max=7.0)
    assert lc.robot.kind.value == "point_mass" and lc.robot.radius == cfg.irl.learner_radius
    assert lc.reward.c_s == 1.0 and lc.reward.c_com == 0.0 and lc.reward.c_coll == cfg.irl.collision_penalty
    assert lc.reward.social and not lc.reward.force and lc.env.t_max == 7.0
    assert cfg.reward.c_com != 0.0  # the caller's config is untouched


def test_features_and_descriptor_read_off_the_env_match_the_simulator(cfg):
    seen = []

    def record(feats):
        seen.append(np.array(feats))
        return -0.5 * np.ones(feats.shape[0])

    env = _te_env(cfg, 5, record, seed=3)
    td = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(4):
        td["action"] = torch.as_tensor(rng.uniform(-1, 1, (5, 2)), dtype=torch.float32)
        td = env.step(td)
        nxt = td["next"]
        # what NavSim fed R_theta (normalised sigma of s_{t+1}) equals what ciirl reads from the output
        np.testing.assert_allclose(ciirl.social_from_td(nxt).numpy(), seen[-1], atol=2e-6)
        # psi from log + task equals psi from the raw sigma of the same state
        sim = env.sim
        pos, vel = sim.q[:, :2], sim.qd[:, :2]
        pp, pv, pm = sim.pedestrians()
        raw = observation.social_features(pos, vel, sim.goal, sim.scene.ray_distances(pos), pp, pv, pm)
        d0 = np.hypot(*(sim.goal - sim.start).T)
        ref = reward_loss.cell_index(reward_loss.descriptor_from_features(raw, d0))
        got = reward_loss.cell_index(ciirl.psi_from_td(nxt))
        assert (got == ref).all()
        td = td["next"].clone()
        if bool(nxt["done"].any()):
            break


def test_sample_episodes_first_episode_only_and_seeded(cfg):
    net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
    frl = _frl(cfg, seed=1)
    env = _te_env(cfg, 4, ciirl.reward_fn(net), seed=5, t_max=6.0)
    torch.manual_seed(0)
    a = ciirl.sample_episodes(env, frl.actor, seed=11, chunk=4)
    torch.manual_seed(0)
    b = ciirl.sample_episodes(env, frl.actor, seed=11, chunk=7)  # chunking does not matter
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.outcomes, b.outcomes)
    assert a.features.shape == (int(a.lengths.sum()), 24) and a.psi.shape == (a.features.shape[0], 4)
    assert np.bincount(a.episode, minlength=4).tolist() == a.lengths.tolist()
    assert a.lengths.max() <= 15  # 6 s at 0.4 s (+1): one episode each, nothing after the first done
    assert set(a.outcomes.tolist()) <= {1, 2, 3}  # every episode ended (goal, collision or time-out)
    capped = ciirl.sample_episodes(env, frl.actor, seed=11, max_steps=3)
    assert capped.lengths.max() <= 3


def test_forward_rl_updates_the_learner_and_stops_on_nan(cfg):
    net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
    frl = _frl(cfg, seed=1)
    before = [p.detach().clone() for p in frl.actor.parameters()]
    envs = [_te_env(cfg, 3, ciirl.reward_fn(net), seed=s) for s in (1, 2)]
    out = ciirl.forward_rl(frl, envs, steps=6, iterations=2, generator=torch.Generator().manual_seed(0))
    assert all(np.isfinite(v) for v in out.values())
    assert -11.0 <= out["reward"] <= 0.0  # R_theta in [-1, 0], -10 on collision, nothing else
    assert any(not torch.equal(a, b) for a, b in zip(before, frl.actor.parameters()))

    bad = [_te_env(cfg, 3, lambda f: np.full(f.shape[0], np.nan), seed=4)]
    with pytest.raises(NonFiniteError, match="non-finite"):
        ciirl.forward_rl(frl, bad, steps=4, iterations=1, generator=torch.Generator().manual_seed(0))


def test_expert_arrays_histogram_and_normalisation():
    rng = np.random.default_rng(0)
    raw = rng.normal(scale=3.0, size=(6, 24))
    df = pd.DataFrame({f"f{j:02d}": raw[:, j] for j in range(24)})
    df["episode"] = [1, 1, 1, 2, 2, 2]
    df["step"] = [0, 1, 2, 0, 1, 2]
    feats, hist = ciirl.expert_arrays(df.iloc[::-1])  # order does not matter
    np.testing.assert_allclose(feats, observation.normalise_social(raw))
    d = np.hypot(raw[:, 0], raw[:, 1])
    d0 = np.repeat([d[0], d[3]], 3)
    np.testing.assert_allclose(hist, reward_loss.features_histogram(raw, d0))
    assert hist.sum() == pytest.approx(1.0)


def test_irl_state_round_trip(cfg):
    def make():
        net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
        return ciirl.IrlState(net, make_reward_optimizer(net), _frl(cfg, seed=1),
                              RewardLossMonitor(), torch.Generator().manual_seed(0))

    a = make()
    with torch.no_grad():
        a.net.g[0].weight.add_(1.0)
    a.monitor.record("goed", 0.5)
    a.round = 7
    a.generator.manual_seed(123)
    b = make()
    b.load_state_dict(a.state_dict())
    assert b.round == 7 and b.monitor.baselines == {"goed": 0.5}
    assert torch.equal(b.net.g[0].weight, a.net.g[0].weight)
    assert torch.equal(b.generator.get_state(), a.generator.get_state())
    x = torch.randn(3, 24)
    torch.testing.assert_close(b.frl.critic.module(x), a.frl.critic.module(x))


def test_sample_stats_perfect_match_is_zero(cfg):
    psi = np.array([[0.5, 1.0, 1.0, 0.9], [0.1, 4.0, 0.2, 0.0]])
    s = ciirl.Sample(features=np.zeros((2, 24)), psi=psi, episode=np.array([0, 1]),
                     outcomes=np.array([1, 2]), lengths=np.array([1, 1]))
    hist = reward_loss.visitation_histogram(reward_loss.cell_index(psi))
    net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
    st = ciirl.sample_stats(s, hist, net)
    assert st["l_sq"] == 0.0 and st["success_rate"] == 0.5 and st["collision_rate"] == 0.5
    assert -1.0 <= st["reward"] <= 0.0


def test_forward_rl_ppo_learner(cfg):
    import dataclasses

    from idc.errors import ConfigError

    c = dataclasses.replace(cfg, irl=dataclasses.replace(cfg.irl, rl_algo="ppo", rl_epochs=3))
    frl = _frl(c, seed=1)
    assert frl.params.algo == "ppo" and frl.epochs == 3
    a2c = _frl(dataclasses.replace(cfg, irl=dataclasses.replace(cfg.irl, rl_algo="a2c")))
    assert a2c.params.algo == "a2c" and a2c.epochs == 1  # a2c: one pass whatever rl_epochs says
    net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
    before = [p.detach().clone() for p in frl.actor.parameters()]
    envs = [_te_env(c, 3, ciirl.reward_fn(net), seed=s) for s in (1, 2)]
    visits = [[], []]
    out = ciirl.forward_rl(frl, envs, steps=5, iterations=2, generator=torch.Generator().manual_seed(0),
                           visits=visits)
    assert all(np.isfinite(v) for v in out.values())
    assert any(not torch.equal(a, b) for a, b in zip(before, frl.actor.parameters()))
    assert [[v.shape for v in vs] for vs in visits] == [[(3, 5, 4)] * 2] * 2  # (env, time, psi) per iteration
    assert [a.shape for a in ciirl._env_clusters(visits)] == [(3, 10, 4), (3, 10, 4)]
    with pytest.raises(ConfigError, match="rl_algo"):
        learner_params(dataclasses.replace(cfg, irl=dataclasses.replace(cfg.irl, rl_algo="sac")))


def test_expert_histogram_can_cut_long_episodes():
    rng = np.random.default_rng(1)
    raw = rng.normal(scale=3.0, size=(7, 24))
    df = pd.DataFrame({f"f{j:02d}": raw[:, j] for j in range(24)})
    df["episode"] = [1, 1, 1, 1, 1, 2, 2]
    df["step"] = [0, 1, 2, 3, 4, 0, 1]
    feats, hist = ciirl.expert_arrays(df, max_steps=2)
    assert feats.shape == (7, 24)  # B_E keeps every row
    d = np.hypot(raw[:, 0], raw[:, 1])
    keep = [0, 1, 5, 6]
    np.testing.assert_allclose(hist, reward_loss.features_histogram(raw[keep], np.array([d[0]] * 2 + [d[5]] * 2)))


def test_sample_stats_unbiased_estimator_uses_clusters(cfg):
    # expert: half in cell A, half in cell B. Policy: episode 0 all in A, forward-RL env rows all in B, so the
    # pooled histogram equals the expert's (plug-in 0) and so does the cross-cluster estimate.
    a, b = [0.5, 1.0, 1.0, 0.9], [0.1, 4.0, 0.2, 0.0]
    hist = reward_loss.visitation_histogram(reward_loss.cell_index(np.array([a, b])))
    s = ciirl.Sample(features=np.zeros((4, 24)), psi=np.array([a] * 4), episode=np.zeros(4, int),
                     outcomes=np.array([1]), lengths=np.array([4]))
    extra = [np.array([[b] * 2, [b] * 2])]  # (2 envs, 2 steps, 4)
    net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
    plug = ciirl.sample_stats(s, hist, net, extra)
    unb = ciirl.sample_stats(s, hist, net, extra, estimator="unbiased")
    assert plug["l_sq"] == pytest.approx(0.0) and plug["monitor_states"] == 8
    # clusters: the episode (4 x A), env 1 (2 x B), env 2 (2 x B); D_g = h_g - n_g P_E on the cells (A, B)
    p = hist[reward_loss.cell_index(np.array([a, b]))]
    d = np.array([[4 - 4 * p[0], -4 * p[1]], [-2 * p[0], 2 - 2 * p[1]], [-2 * p[0], 2 - 2 * p[1]]])
    tot = d.sum(0)
    want = (tot @ tot - (d * d).sum()) / (64 - 16 - 4 - 4)
    assert unb["l_sq_u"] == pytest.approx(want) and unb["l_sq"] == pytest.approx(max(want, 0.0))
    assert unb["l_sq_plugin"] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="estimator"):
        ciirl.sample_stats(s, hist, net, extra, estimator="median")


def test_forward_rl_critic_only_holds_the_actor(cfg):
    """After a warm start (irl.bc_hold_rounds) the learner's actor is held and only the critic learns."""
    net = RewardNet(observation.SOCIAL_LAYOUT.names, observation.SOCIAL_LAYOUT.version, seed=0)
    frl = _frl(cfg, seed=1)
    actor0 = [p.detach().clone() for p in frl.actor.parameters()]
    critic0 = [p.detach().clone() for p in frl.critic.parameters()]
    envs = [_te_env(cfg, 3, ciirl.reward_fn(net), seed=s) for s in (1, 2)]
    out = ciirl.forward_rl(frl, envs, steps=6, iterations=2, generator=torch.Generator().manual_seed(0),
                           critic_only=True)
    assert np.isfinite(out["value_loss"])
    assert all(torch.equal(a, b) for a, b in zip(actor0, frl.actor.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(critic0, frl.critic.parameters()))


def test_reward_lr_schedule():
    from idc.algos.irl.ciirl import reward_lr
    from idc.errors import ConfigError

    assert load_config([]).irl.lr_schedule == "cosine"
    const = load_config(["irl.rounds=100", "irl.lr=1e-4", "irl.lr_schedule=constant"]).irl
    assert [reward_lr(const, k) for k in (0, 50, 100)] == [1e-4, 1e-4, 1e-4]
    cos = load_config(["irl.rounds=100", "irl.lr=1e-4", "irl.lr_schedule=cosine"]).irl
    assert reward_lr(cos, 0) == 1e-4 and abs(reward_lr(cos, 50) - 5e-5) < 1e-12 and reward_lr(cos, 100) == 0.0
    assert reward_lr(cos, 25) > reward_lr(cos, 26) > reward_lr(cos, 75)
    with pytest.raises(ConfigError, match="irl.lr_schedule must be constant or cosine, got 'linear'"):
        load_config(["irl.lr_schedule=linear"])
    with pytest.raises(ConfigError, match="irl.workers must be 0 or 1, got 3"):
        load_config(["irl.workers=3"])
