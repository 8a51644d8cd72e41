"""RewardNet (MODEL.md §8.4), its checkpoint format and its optimizer (A28, A29)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from idc.models.reward_net import (
    CheckpointError,
    RewardNet,
    load_reward,
    make_reward_optimizer,
    n_parameters,
    read_reward_checkpoint,
    save_reward,
)

NAMES = [f"f{i}" for i in range(24)]


def make_net(hidden=(128, 128, 128), seed=0) -> RewardNet:
    return RewardNet(NAMES, "v1", hidden_sizes=hidden, seed=seed)


# ------------------------------------------------------------------------------------------- the net


def test_shapes_and_default_architecture():
    net = make_net()
    assert net.in_dim == 24 and net.hidden_sizes == (128, 128, 128)
    assert net.feature_names == NAMES and net.layout_version == "v1"
    linears = [m for m in net.g if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(24, 128), (128, 128), (128, 128), (128, 1)]
    assert net(torch.zeros(7, 24)).shape == (7,)
    assert net(torch.zeros(3, 5, 24)).shape == (3, 5)
    assert net(torch.zeros(24)).shape == ()


def test_two_hidden_layer_ablation():
    net = make_net(hidden=(128, 128))
    assert n_parameters(net) == 24 * 128 + 128 + 128 * 128 + 128 + 128 + 1
    assert n_parameters(make_net()) == n_parameters(net) + 128 * 128 + 128


def test_seeded_init_is_reproducible_and_leaves_global_rng_alone():
    state = torch.random.get_rng_state()
    a, b, c = make_net(seed=5), make_net(seed=5), make_net(seed=6)
    assert torch.equal(torch.random.get_rng_state(), state)
    x = torch.ones(2, 24)
    assert torch.equal(a(x), b(x)) and not torch.equal(a(x), c(x))


def test_reward_is_half_tanh_minus_one_of_logits():
    net = make_net()
    x = torch.randn(50, 24, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(net(x), 0.5 * (torch.tanh(net.logits(x)) - 1.0))


def test_rejects_wrong_feature_count_and_bad_names():
    with pytest.raises(ValueError, match="24 features"):
        make_net()(torch.zeros(2, 23))
    with pytest.raises(ValueError, match="unique"):
        RewardNet(["a", "a"], "v1")
    with pytest.raises(ValueError):
        RewardNet([], "v1")


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, (16, 24), elements=st.floats(-1e6, 1e6, width=32)))
def test_reward_bounded_in_minus_one_zero(x):
    r = make_net()(torch.from_numpy(x))
    assert torch.isfinite(r).all()
    assert (r >= -1.0).all() and (r <= 0.0).all()


def test_reward_reaches_both_bounds_when_saturated():
    net = RewardNet(["a"], "v1", hidden_sizes=())
    with torch.no_grad():
        net.g[0].weight.fill_(1.0)
        net.g[0].bias.zero_()
    r = net(torch.tensor([[-100.0], [0.0], [100.0]]))
    torch.testing.assert_close(r, torch.tensor([-1.0, -0.5, 0.0]))


# ----------------------------------------------------------------------------------------- optimizer


def test_optimizer_is_adam_with_l2_inside():
    net = make_net()
    opt = make_reward_optimizer(net)
    assert type(opt) is torch.optim.Adam
    group = opt.param_groups[0]
    assert group["lr"] == 5e-5 and group["weight_decay"] == 1e-4
    assert not group.get("decoupled_weight_decay", False)


def test_weight_decay_is_coupled_l2_not_adamw():
    """With zero loss gradient, Adam's L2 grad wd·θ is normalised away: the first step moves each weight by
    ≈ lr·sign(θ). Decoupled decay (AdamW) would move it by only lr·wd·θ."""
    net = make_net(hidden=(8,))
    before = [p.detach().clone() for p in net.parameters()]
    opt = make_reward_optimizer(net, lr=1e-3, weight_decay=1e-4)
    loss = sum((p * 0.0).sum() for p in net.parameters())
    loss.backward()
    opt.step()
    for p0, p1 in zip(before, net.parameters()):
        step = (p1.detach() - p0).abs()
        nz = p0.abs() > 1e-2  # keep |wd·θ| ≫ Adam eps
        torch.testing.assert_close(step[nz], torch.full_like(step[nz], 1e-3), rtol=2e-2, atol=0)


# ---------------------------------------------------------------------------------------- checkpoints


def test_round_trip(tmp_path: Path):
    net = make_net(hidden=(32, 16))
    cfg = {"lr": 5e-5, "hidden": [32, 16], "nested": {"a": 1, "b": None}, "name": "eth"}
    extra = {"round": 480, "norm_mean": torch.arange(24.0)}
    path = save_reward(tmp_path / "sub" / "reward.pt", net, cfg, extra)
    assert path.is_file()
    ck = read_reward_checkpoint(path, expected_feature_names=NAMES, expected_layout_version="v1")
    assert ck.config == cfg and ck.extra["round"] == 480
    torch.testing.assert_close(ck.extra["norm_mean"], torch.arange(24.0))
    loaded = load_reward(path)
    assert loaded.hidden_sizes == (32, 16) and loaded.feature_names == NAMES and loaded.layout_version == "v1"
    x = torch.randn(20, 24, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(loaded(x), net(x), rtol=0, atol=0)
    assert not loaded.training


def test_save_leaves_no_temp_files_and_overwrites(tmp_path: Path):
    p = tmp_path / "reward.pt"
    save_reward(p, make_net(seed=0), {}, {})
    save_reward(p, make_net(seed=1), {}, {})
    assert sorted(os.listdir(tmp_path)) == ["reward.pt"]
    x = torch.zeros(1, 24)
    torch.testing.assert_close(load_reward(p)(x), make_net(seed=1)(x))


def test_save_is_atomic_on_crash(tmp_path: Path, monkeypatch):
    p = tmp_path / "reward.pt"
    save_reward(p, make_net(seed=0), {}, {})
    original = p.read_bytes()

    def crash(obj, f, *a, **k):
        f.write(b"partial garbage")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(OSError, match="disk full"):
        save_reward(p, make_net(seed=1), {}, {})
    assert p.read_bytes() == original
    assert os.listdir(tmp_path) == ["reward.pt"]


def test_save_rejects_non_plain_config_before_writing(tmp_path: Path):
    with pytest.raises(TypeError, match=r"config\.obj"):
        save_reward(tmp_path / "r.pt", make_net(), {"obj": object()}, {})
    assert not (tmp_path / "r.pt").exists()


def test_missing_file(tmp_path: Path):
    with pytest.raises(CheckpointError, match="no such reward checkpoint") as e:
        load_reward(tmp_path / "nope.pt")
    assert str(tmp_path / "nope.pt") in str(e.value) and "\n" not in str(e.value)


def test_not_a_reward_checkpoint(tmp_path: Path):
    p = tmp_path / "policy.pt"
    torch.save({"state_dict": {}, "kind": "idc.policy"}, p)
    with pytest.raises(CheckpointError, match="not a reward checkpoint"):
        load_reward(p)
    torch.save(torch.zeros(3), p)
    with pytest.raises(CheckpointError, match="not a reward checkpoint"):
        load_reward(p)


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_corrupt_file(tmp_path: Path, damage):
    p = tmp_path / "reward.pt"
    if damage == "garbage":
        p.write_bytes(b"\x00\x01this is not a checkpoint" * 10)
    else:
        save_reward(p, make_net(), {}, {})
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt or unreadable") as e:
        load_reward(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_weights_do_not_fit_recorded_shapes(tmp_path: Path):
    p = tmp_path / "reward.pt"
    save_reward(p, make_net(hidden=(16,)), {}, {})
    payload = torch.load(p, weights_only=True)
    payload["meta"]["hidden_sizes"] = [32]
    torch.save(payload, p)
    with pytest.raises(CheckpointError, match="do not fit"):
        load_reward(p)


def test_feature_layout_mismatch_names_the_differences(tmp_path: Path):
    p = tmp_path / "reward.pt"
    save_reward(p, make_net(), {}, {})
    renamed = NAMES[:-1] + ["vy_own"]
    with pytest.raises(CheckpointError, match="feature layout mismatch") as e:
        load_reward(p, expected_feature_names=renamed)
    msg = str(e.value)
    assert "'vy_own'" in msg and "'f23'" in msg and "\n" not in msg

    swapped = NAMES.copy()
    swapped[3], swapped[4] = swapped[4], swapped[3]
    with pytest.raises(CheckpointError, match="different order; first difference at column 3"):
        load_reward(p, expected_feature_names=swapped)

    with pytest.raises(CheckpointError, match="layout version mismatch"):
        load_reward(p, expected_feature_names=NAMES, expected_layout_version="v2")
    assert load_reward(p, expected_feature_names=NAMES).in_dim == 24
