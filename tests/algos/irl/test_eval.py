"""Held-out ranking check of a learned reward (idc/algos/irl/eval.py) on hand-made data with known answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from idc.algos.irl import eval as irl_eval
from idc.data.goed import box_boundary
from idc.envs.observation import DIST_SCALE, social_features


def test_paired_auc_known_values():
    # pairs: 1>0 -> 1, 1<3 -> 0, 2=2 -> 0.5, 2>1 -> 1  => 2.5 / 4
    assert irl_eval.paired_auc([1.0, 2.0], [[0.0, 3.0], [2.0, 1.0]]) == pytest.approx(0.625)
    assert irl_eval.paired_auc([1.0, 1.0], [0.0, 0.0]) == 1.0  # 1-D perturbed = one per state
    assert irl_eval.paired_auc([0.0, 0.0], [[1.0], [1.0]]) == 0.0
    assert np.isnan(irl_eval.paired_auc(np.zeros(0), np.zeros((0, 3))))
    with pytest.raises(ValueError, match="NaN"):
        irl_eval.paired_auc([np.nan], [[0.0]])
    with pytest.raises(ValueError, match="must be"):
        irl_eval.paired_auc([1.0, 2.0], [[0.0]])


def test_perturbed_actions_rotate_and_scale():
    a = np.array([[1.0, 0.0], [0.0, 2.0]])
    p = irl_eval.perturbed_actions(a, ("rot_p90", "rot180", "speed_x0.5", "speed_x1.5"))
    assert p.shape == (2, 4, 2)
    np.testing.assert_allclose(p[0, 0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(p[1, 0], [-2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p[0, 1], [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p[1, 2], [0.0, 1.0])
    np.testing.assert_allclose(p[1, 3], [0.0, 3.0])


def test_shift_matches_recomputed_features_in_a_box():
    """With at most 4 others the shifted σ' equals σ computed from scratch at the displaced position."""
    rng = np.random.default_rng(3)
    box = (0.0, 0.0, 12.0, 9.0)
    bfn = box_boundary(box)
    n = 50
    pos = rng.uniform([3, 3], [9, 6], size=(n, 2))
    vel = rng.normal(size=(n, 2))
    goal = rng.uniform([0.5, 0.5], [11.5, 8.5], size=(n, 2))
    k_others = rng.integers(0, 5, size=n)  # 0..4 real neighbours, the rest padding
    others = rng.uniform([0.5, 0.5], [11.5, 8.5], size=(n, 4, 2))
    ovel = rng.normal(size=(n, 4, 2))
    mask = np.arange(4)[None, :] < k_others[:, None]
    raw = social_features(pos, vel, goal, bfn(pos), others, ovel, mask)
    delta = rng.uniform(-0.6, 0.6, size=(n, 3, 2))
    new_vel = rng.normal(size=(n, 3, 2))
    shifted = irl_eval.shift_next_features(raw, delta, new_vel)
    for j in range(3):
        p2 = pos + delta[:, j]
        ref = social_features(p2, new_vel[:, j], goal, bfn(p2), others, ovel, mask)
        np.testing.assert_allclose(shifted[:, j], ref, atol=1e-9)


class _NegGoalDistance(torch.nn.Module):
    """R = −‖normalised goal vector‖: higher when closer to the goal."""

    def forward(self, x):
        return -torch.linalg.vector_norm(x[..., 0:2].double(), dim=-1)


class _Constant(torch.nn.Module):
    def forward(self, x):
        return torch.zeros(x.shape[:-1])


def _straight_walk(n_steps=4, speed=1.0, dt=0.4, goal_x=6.0) -> pd.DataFrame:
    """One pedestrian walking along +x straight at its goal, no neighbours (all slots padding)."""
    x = np.arange(n_steps) * speed * dt + 1.0
    pos = np.stack([x, np.full(n_steps, 4.0)], axis=1)
    goal = np.tile([goal_x, 4.0], (n_steps, 1))
    vel = np.tile([speed, 0.0], (n_steps, 1))
    raw = social_features(pos, vel, goal, box_boundary((0.0, 0.0, 10.0, 8.0))(pos),
                          np.zeros((n_steps, 0, 2)), np.zeros((n_steps, 0, 2)), np.zeros((n_steps, 0), bool))
    df = pd.DataFrame({f"f{j:02d}": raw[:, j] for j in range(24)})
    df["episode"], df["step"], df["scene"] = 7, np.arange(n_steps), "toy"
    df["action_vx"], df["action_vy"] = speed, 0.0
    return df


def test_heldout_auc_known_answer_on_a_straight_walk():
    df = _straight_walk()
    assert (df["f00"] / DIST_SCALE < 1).all()  # no clipping of the goal vector
    out = irl_eval.heldout_auc(_NegGoalDistance(), df, dt=0.4)
    # every rotation and slowing down leaves the walker farther from the goal; 1.5x speed brings it closer
    for name in ("rot_p45", "rot_m45", "rot_p90", "rot_m90", "rot180", "speed_x0.5"):
        assert out[f"auc/{name}"] == 1.0, name
    assert out["auc/speed_x1.5"] == 0.0
    assert out["auc"] == pytest.approx(6 / 7)
    assert out["pairs"] == 3 * 7  # 4 rows, the last has no successor
    const = irl_eval.heldout_auc(_Constant(), df, dt={"toy": 0.4})
    assert const["auc"] == 0.5


def test_next_step_pairs_skip_slow_and_last_rows():
    df = _straight_walk(n_steps=5)
    df.loc[1, ["action_vx", "action_vy"]] = [0.05, 0.0]  # below min_speed: skipped
    real, pert = irl_eval.next_step_pairs(df.sample(frac=1.0, random_state=0), dt=0.4, min_speed=0.2)
    assert real.shape == (3, 24) and pert.shape == (3, len(irl_eval.PERTURBATIONS), 24)
    # real next of the first kept row (step 0) is the row of step 1
    np.testing.assert_allclose(real[0], df.loc[1, [f"f{j:02d}" for j in range(24)]].to_numpy(float))


def test_kind_aucs_weigh_rotation_and_speed_equally():
    names = ("rot_p45", "rot_m45", "rot180", "speed_x0.5")
    real = np.array([1.0, 1.0])
    pert = np.array([[0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0]])  # rotations always lower, speed never
    out = irl_eval.kind_aucs(real, pert, names)
    assert out["auc/rotation"] == 1.0 and out["auc/speed"] == pytest.approx(0.25)  # one loss, one tie
    assert out["auc/balanced"] == pytest.approx(0.625)
    assert irl_eval.paired_auc(real, pert) == pytest.approx(0.8125)  # all pairs: dominated by rotations
    assert irl_eval.perturbation_kind("speed_x1.5") == "speed" and irl_eval.perturbation_kind("rot180") == "rotation"
    only_rot = irl_eval.kind_aucs(real, pert[:, :1], names[:1])
    assert np.isnan(only_rot["auc/speed"]) and only_rot["auc/balanced"] == 1.0


def test_heuristic_scores_known_values():
    raw = np.zeros((3, 24))
    raw[0, 0:2], raw[0, 22:24] = [3.0, 0.0], [1.3, 0.0]  # at walking pace straight at the goal
    raw[1, 0:2], raw[1, 22:24] = [0.0, 2.0], [-0.5, 0.0]  # across, slow
    raw[2, 0:2] = [1.0, 1.0]  # standing: no direction, cosine 0
    np.testing.assert_allclose(irl_eval.heuristic_scores(raw, "goal"), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(irl_eval.heuristic_scores(raw, "goal_walk"), [1.0, -0.8, -1.3])
    with pytest.raises(ValueError, match="unknown heuristic"):
        irl_eval.heuristic_scores(raw, "nope")


class _GoalWalk(torch.nn.Module):
    """The goal_walk heuristic computed from normalised σ (goal not clipped in the toy walk)."""

    def forward(self, x):
        raw = x.double().numpy().copy()
        raw[..., 0:2] *= DIST_SCALE
        raw[..., 22:24] *= 1.5
        return torch.as_tensor(irl_eval.heuristic_scores(raw, "goal_walk"))


def test_compare_aucs_scores_reward_and_heuristics_on_the_same_pairs():
    df = _straight_walk(n_steps=6, speed=1.3, goal_x=9.0)
    real, pert = irl_eval.next_step_pairs(df, dt=0.4)
    cmp = irl_eval.compare_aucs(_NegGoalDistance(), real, pert)
    assert cmp["pairs"] == 5 * 7
    assert cmp["reward/auc"] == pytest.approx(6 / 7)  # as in the known-answer test above
    # at walking pace straight at the goal: every rotation lowers the cosine, both speed changes the pace term
    assert cmp["goal_walk/auc"] == 1.0 and cmp["goal/auc/rotation"] == 1.0
    assert cmp["goal/auc/speed"] == pytest.approx(0.5)  # cosine unchanged by a speed change: ties
    for key in ("auc", "auc/rotation", "auc/speed", "auc/balanced", "auc/speed_x1.5"):
        best = max(cmp[f"goal/{key}"], cmp[f"goal_walk/{key}"])
        assert cmp[f"margin/{key}"] == pytest.approx(cmp[f"reward/{key}"] - best)
    assert cmp["margin/auc/speed_x1.5"] == -1.0
    same = irl_eval.compare_aucs(_GoalWalk(), real, pert)
    assert same["margin/auc"] == pytest.approx(0.0, abs=1e-12)  # a reward equal to a heuristic: no margin
    no_net = irl_eval.compare_aucs(None, real, pert)
    assert "reward/auc" not in no_net and not any(k.startswith("margin/") for k in no_net)
    assert no_net["goal_walk/auc"] == cmp["goal_walk/auc"]


def test_memory_pairs_carry_the_real_previous_velocity_and_match_the_reward_width():
    df = _straight_walk(n_steps=5, speed=1.1)
    df.loc[2:, "f22"] = 1.3  # the walker speeds up: v_t differs from v_{t+1} at step 1
    real, pert = irl_eval.next_step_pairs(df, dt=0.4, memory=True)
    assert real.shape == (4, 26) and pert.shape == (4, len(irl_eval.PERTURBATIONS), 26)
    np.testing.assert_allclose(real[:, 24], df["f22"].to_numpy()[:4])  # v_t of row t beside sigma_{t+1}
    np.testing.assert_allclose(pert[..., 24:], np.repeat(real[:, None, 24:], pert.shape[1], axis=1))
    plain = irl_eval.next_step_pairs(df, dt=0.4)
    np.testing.assert_allclose(real[:, :24], plain[0])
    np.testing.assert_allclose(pert[..., :24], plain[1])
    from idc.envs.observation import SOCIAL_LAYOUT, SOCIAL_MEMORY_LAYOUT
    from idc.models.reward_net import RewardNet

    net26 = RewardNet(SOCIAL_MEMORY_LAYOUT.names, SOCIAL_MEMORY_LAYOUT.version, hidden_sizes=(4,), seed=0)
    assert irl_eval.reward_layout(net26) is SOCIAL_MEMORY_LAYOUT
    assert irl_eval.reward_layout(RewardNet(SOCIAL_LAYOUT.names, "v", hidden_sizes=(4,))) is SOCIAL_LAYOUT
    assert irl_eval.heldout_auc(net26, df, dt=0.4)["pairs"] == 4 * len(irl_eval.PERTURBATIONS)
    with pytest.raises(ValueError, match="26 columns"):
        irl_eval.compare_aucs(net26, *plain)
