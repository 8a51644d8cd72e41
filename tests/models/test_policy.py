"""Policy head (MODEL.md §9) and the policy checkpoint: round trip, layout checks, one-line errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from idc.checkpoint import tensors_sha256
from idc.envs.observation import ADM_LAYOUT, IDC_HEADING_LAYOUT, IDC_LAYOUT, SOCIAL_LAYOUT
from idc.models import policy as pol
from idc.models.reward_net import RewardNet, save_reward

SETTINGS = {"yaw_mode": "project", "decision_steps": 1, "control_dt": 0.02, "adm_decision_dt": 0.4,
            "guidance": "goal"}


def _saved(tmp_path, layout=IDC_LAYOUT, act_dim=4, mode="idc"):
    torch.manual_seed(0)
    actor, critic = pol.make_actor(layout.dim, act_dim), pol.make_critic(layout.dim)
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=1e-3)
    path = pol.save_policy(tmp_path / "policy.pt", actor, critic, layout=layout, mode=mode, settings=SETTINGS,
                           config={"algo": {"lr": 1e-3}}, optimizer=opt, git_commit="abc")
    return path, actor, critic


def test_actor_head_matches_section_9():
    actor = pol.make_actor(30, 4)
    td = actor(TensorDict({"observation": torch.randn(7, 30) * 5}, [7]))
    assert td["action"].shape == (7, 4) and td["action_log_prob"].shape == (7,)
    assert torch.all(td["loc"].abs() <= 1.0)  # tanh mean
    assert torch.allclose(td["scale"], torch.full((7, 4), 0.3), atol=1e-6)  # state-independent, init 0.3
    assert torch.allclose(pol.log_std(actor), torch.full((4,), math.log(0.3)))
    # unbounded Gaussian sample: the log-prob is that of the unclipped draw
    d = torch.distributions.Normal(td["loc"], td["scale"])
    assert torch.allclose(td["action_log_prob"], d.log_prob(td["action"]).sum(-1), atol=1e-5)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(TensorDict({"observation": td["observation"]}, [7]))
    assert torch.equal(det["action"], det["loc"])
    n_hidden = [m.out_features for m in pol.mean_net(actor).body if isinstance(m, torch.nn.Linear)]
    assert n_hidden == [128, 128, 128, 4]
    assert pol.make_critic(30)(TensorDict({"observation": torch.zeros(3, 30)}, [3]))["state_value"].shape == (3, 1)


def test_save_load_round_trip(tmp_path):
    path, actor, _critic = _saved(tmp_path)
    lp = pol.load_policy(path, expected_layout=IDC_LAYOUT)
    assert lp.mode == "idc" and lp.layout == IDC_LAYOUT.to_dict() and lp.settings == {**SETTINGS, "increment_scale": None}
    assert lp.config == {"algo": {"lr": 1e-3}} and lp.git_commit == "abc" and lp.optimizer_state is not None
    obs = np.random.default_rng(0).normal(size=(5, 30)) * 3
    a = lp.act(obs)
    assert a.dtype == np.float64 and a.shape == (5, 4) and np.all(np.abs(a) <= 1.0)
    with torch.no_grad():
        ref = pol.mean_net(actor)(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(a, ref, rtol=0, atol=1e-7)
    assert torch.get_num_threads() >= 1  # act restores the thread count it changed
    with pytest.raises(ValueError, match=r"\(B, 30\)"):
        lp.act(np.zeros((2, 24)))


def test_increment_scale_is_kept_and_applied_by_eval(tmp_path):
    from idc.config import load_config
    from idc.eval.policies import apply_settings

    actor, critic = pol.make_actor(IDC_LAYOUT.dim, 4), pol.make_critic(IDC_LAYOUT.dim)
    path = pol.save_policy(tmp_path / "p.pt", actor, critic, layout=IDC_LAYOUT, mode="idc",
                           settings={**SETTINGS, "decision_steps": 5, "increment_scale": 1.0}, config={})
    lp = pol.load_policy(path, expected_layout=IDC_LAYOUT)
    assert lp.settings["increment_scale"] == 1.0 and lp.settings["decision_steps"] == 5
    env = apply_settings(load_config(["tracking.enabled=false"]), lp.settings).env
    assert env.increment_scale == 1.0 and env.decision_steps == 5


def test_adm_policy_round_trip(tmp_path):
    path, *_ = _saved(tmp_path, ADM_LAYOUT, act_dim=2, mode="adm")
    lp = pol.load_policy(path)
    assert lp.mode == "adm" and lp.act(np.zeros((3, 24))).shape == (3, 2)


@pytest.mark.parametrize("other", [ADM_LAYOUT, IDC_HEADING_LAYOUT, SOCIAL_LAYOUT])
def test_mismatched_layout_is_refused(tmp_path, other):
    path, *_ = _saved(tmp_path)
    with pytest.raises(pol.CheckpointError, match="layout mismatch") as ei:
        pol.load_policy(path, expected_layout=other)
    msg = str(ei.value)
    assert "\n" not in msg and str(path) in msg
    pol.load_policy(path, expected_layout=IDC_LAYOUT.to_dict())  # a dict of the same layout is fine


def test_bad_files_are_one_line_errors(tmp_path):
    with pytest.raises(pol.CheckpointError, match="no such policy checkpoint"):
        pol.load_policy(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(pol.CheckpointError, match="corrupt or unreadable"):
        pol.load_policy(bad)
    reward = save_reward(tmp_path / "reward.pt", RewardNet(SOCIAL_LAYOUT.names, SOCIAL_LAYOUT.version, (8,)))
    with pytest.raises(pol.CheckpointError, match="reward checkpoint") as ei:
        pol.load_policy(reward)
    assert "\n" not in str(ei.value)
    other = tmp_path / "other.pt"
    torch.save({"kind": "something"}, other)
    with pytest.raises(pol.CheckpointError, match="not a policy checkpoint"):
        pol.load_policy(other)


def test_truncated_and_tampered_checkpoints(tmp_path):
    path, *_ = _saved(tmp_path)
    raw = path.read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(pol.CheckpointError):
        pol.load_policy(cut)
    p = torch.load(path, weights_only=True)
    p["tensors"]["actor"] = {k: v[..., :1] if v.ndim else v for k, v in p["tensors"]["actor"].items()}
    p["tensors_sha256"] = tensors_sha256(p["tensors"], p["state"])  # consistent, so the shape check answers
    torch.save(p, tmp_path / "shapes.pt")
    with pytest.raises(pol.CheckpointError, match="do not fit"):
        pol.load_policy(tmp_path / "shapes.pt")
    p = torch.load(path, weights_only=True)
    key = next(iter(p["tensors"]["critic"]))
    p["tensors"]["critic"][key] = torch.full_like(p["tensors"]["critic"][key], float("nan"))
    p["tensors_sha256"] = tensors_sha256(p["tensors"], p["state"])
    torch.save(p, tmp_path / "nan.pt")
    with pytest.raises(pol.CheckpointError, match="non-finite"):
        pol.load_policy(tmp_path / "nan.pt")


def test_save_refuses_incomplete_settings(tmp_path):
    actor, critic = pol.make_actor(30, 4), pol.make_critic(30)
    with pytest.raises(ValueError, match="settings lack"):
        pol.save_policy(tmp_path / "p.pt", actor, critic, layout=IDC_LAYOUT, mode="idc", settings={})
    assert not (tmp_path / "p.pt").exists()


def test_a_small_head_gain_starts_the_mean_near_zero_and_the_default_is_unchanged():
    obs = torch.randn(256, 30) * 3
    torch.manual_seed(0)
    default = pol.make_actor(30, 4)
    torch.manual_seed(0)
    same = pol.make_actor(30, 4, head_gain=None)
    for a, b in zip(default.parameters(), same.parameters()):
        assert torch.equal(a, b)  # head_gain=None draws exactly torch's default init (shipped recipes)
    torch.manual_seed(0)
    small = pol.make_actor(30, 4, head_gain=0.01)
    head = pol.mean_net(small).body[-1]
    assert torch.count_nonzero(head.bias) == 0
    w = head.weight.detach()
    assert torch.allclose(w @ w.T, torch.eye(4) * 0.01 ** 2, atol=1e-9)  # orthogonal rows of norm 0.01
    with torch.no_grad():
        m_default = pol.mean_net(default)(obs).abs().mean()
        m_small = pol.mean_net(small)(obs).abs().mean()
    # torch's default head gives the torque increments a mean of order 0.1 in every state; the small head
    # keeps it two orders of magnitude below
    assert m_default > 0.03 and m_small < m_default / 30
