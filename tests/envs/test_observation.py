"""Known-answer and property tests for idc.envs.observation (MODEL.md §5.1–§5.3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from idc.envs import observation as obs

# hand-built scene: agent 0 at the origin, three others -------------------------------------------------
P = np.array([[0.0, 0.0], [3.0, 4.0], [1.0, 0.0], [-2.0, 0.0]])  # agent, A (5 m), B (1 m), C (2 m)
V = np.array([[1.0, 0.0], [0.5, 0.0], [0.0, -1.0], [0.0, 0.0]])
GOAL = np.array([[5.0, 2.0]])
BOUND = np.array([[4.0, 1.0, 3.0, 2.0]])
PAD = [7.07, 7.07, 0.0, 0.0]


def _agent0(others=(1, 2, 3)):
    k = list(others)
    return (P[:1], V[:1], GOAL, BOUND, P[None, k], V[None, k], np.ones((1, len(k)), bool))


def test_known_answer_three_others():
    sigma = obs.social_features(*_agent0())
    expected = [5, 2, 4, 1, 3, 2,
                1, 0, 0, -1,      # B, 1 m
                -2, 0, 0, 0,      # C, 2 m
                3, 4, 0.5, 0,     # A, 5 m
                *PAD,
                1, 0]
    np.testing.assert_allclose(sigma, [expected])
    assert sigma.shape == (1, 24) and obs.SOCIAL_LAYOUT.dim == 24


def test_every_pedestrian_of_a_scene_sees_the_others():
    """M = 3 pedestrians at once, each with the other two as neighbours (velocities absolute)."""
    pos = np.array([[0.0, 0.0], [0.0, 3.0], [4.0, 0.0]])
    vel = np.array([[1.0, 0.0], [0.0, -1.0], [-0.5, 0.5]])
    goal = pos + np.array([[10.0, 0.0], [0.0, -10.0], [-10.0, 0.0]])
    others = np.array([[1, 2], [0, 2], [0, 1]])
    sigma = obs.social_features(pos, vel, goal, np.full((3, 4), 5.0), pos[others], vel[others],
                                np.ones((3, 2), bool))
    np.testing.assert_allclose(sigma[:, :2], goal - pos)
    # ped 0: ped 1 at 3 m, ped 2 at 4 m
    np.testing.assert_allclose(sigma[0, 6:14], [0, 3, 0, -1, 4, 0, -0.5, 0.5])
    # ped 1: ped 0 at 3 m, ped 2 at 5 m
    np.testing.assert_allclose(sigma[1, 6:14], [0, -3, 1, 0, 4, -3, -0.5, 0.5])
    # ped 2: ped 0 at 4 m, ped 1 at 5 m
    np.testing.assert_allclose(sigma[2, 6:14], [-4, 0, 1, 0, -4, 3, 0, -1])
    np.testing.assert_allclose(sigma[:, 14:22], np.tile(PAD * 2, (3, 1)))
    np.testing.assert_allclose(sigma[:, 22:], vel)


@pytest.mark.parametrize("others", [(), (2,), (2, 3)])
def test_padding_with_fewer_than_four(others):
    sigma = obs.social_features(*_agent0(others))
    block = sigma[0, 6:22].reshape(4, 4)
    n = len(others)
    np.testing.assert_allclose(block[n:], np.tile(PAD, (4 - n, 1)))
    assert np.all(block[:n, :2] != 7.07)


def test_masked_slots_are_ignored_even_if_nan():
    p, v, g, b, op, ov, mask = _agent0()
    op, ov = op.copy(), ov.copy()
    op[0, 1] = np.nan  # B masked out and garbage
    ov[0, 1] = np.nan
    mask[0, 1] = False
    sigma = obs.social_features(p, v, g, b, op, ov, mask)
    assert np.isfinite(sigma).all()
    np.testing.assert_allclose(sigma[0, 6:14], [-2, 0, 0, 0, 3, 4, 0.5, 0])


def test_more_than_four_keeps_the_nearest_sorted():
    rng = np.random.default_rng(0)
    op = rng.uniform(-8, 8, (1, 9, 2))
    ov = rng.uniform(-1, 1, (1, 9, 2))
    sigma = obs.social_features(np.zeros((1, 2)), np.zeros((1, 2)), GOAL, BOUND, op, ov,
                                np.ones((1, 9), bool))
    d = np.hypot(op[0, :, 0], op[0, :, 1])
    want = np.argsort(d)[:4]
    block = sigma[0, 6:22].reshape(4, 4)
    np.testing.assert_allclose(block[:, :2], op[0, want])
    np.testing.assert_allclose(block[:, 2:], ov[0, want])
    assert np.all(np.diff(np.hypot(block[:, 0], block[:, 1])) >= 0)


def test_nearest_k_missing_slots_and_ties():
    pos = np.zeros((2, 2))
    op = np.array([[[1.0, 0.0], [0.0, 1.0], [5.0, 0.0]], [[2.0, 0.0], [0.0, 0.0], [9.0, 9.0]]])
    mask = np.array([[True, True, True], [True, False, False]])
    idx, dist = obs.nearest_k(pos, op, mask, k=4)
    np.testing.assert_array_equal(idx, [[0, 1, 2, -1], [0, -1, -1, -1]])  # tie 0/1: lower index first
    np.testing.assert_allclose(dist, [[1, 1, 5, np.inf], [2, np.inf, np.inf, np.inf]])
    idx0, dist0 = obs.nearest_k(np.zeros((1, 2)), np.zeros((1, 0, 2)), np.zeros((1, 0), bool), k=4)
    assert idx0.tolist() == [[-1] * 4] and np.isinf(dist0).all()


def test_normalise_social_scales_and_clips():
    raw = np.zeros((1, 24))
    raw[0, :2] = [25.0, -3.0]          # goal vector: ÷10, clip [-1, 1]
    raw[0, 2:6] = [15.0, 5.0, -0.5, 0]  # boundary: ÷10, clip [0, 1]
    raw[0, 6:10] = [-12.0, 4.0, 3.0, -1.5]
    raw[0, 10:22] = np.tile(PAD, 3)
    raw[0, 22:] = [2.25, 0.75]           # velocities: ÷1.5, not clipped
    n = obs.normalise_social(raw)[0]
    np.testing.assert_allclose(n[:6], [1.0, -0.3, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(n[6:10], [-1.0, 0.4, 2.0, -1.0])
    np.testing.assert_allclose(n[10:22], np.tile([0.707, 0.707, 0, 0], 3))
    np.testing.assert_allclose(n[22:], [1.5, 0.5])


def _robot_inputs(m=5, k=7, seed=1):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 20, (m, 2))
    return {"pos": pos, "vel": rng.uniform(-1.5, 1.5, (m, 2)), "goal": rng.uniform(0, 20, (m, 2)),
            "boundary": rng.uniform(0, 15, (m, 4)),
            "ped_pos": pos[:, None] + rng.uniform(-12, 12, (m, k, 2)),
            "ped_vel": rng.uniform(-2, 2, (m, k, 2)), "ped_mask": rng.uniform(size=(m, k)) < 0.5}


def test_robot_state_known_columns_and_shared_block():
    a = _robot_inputs()
    tau = np.random.default_rng(2).uniform(-2, 2, (5, 4))
    s = obs.robot_state(**a, torques=tau, scene_size=(21.6, 17.4), tau_max=2.0)
    assert s.shape == (5, 30) and obs.IDC_LAYOUT.dim == 30
    np.testing.assert_allclose(s[:, 0], a["pos"][:, 0] / 21.6)
    np.testing.assert_allclose(s[:, 1], a["pos"][:, 1] / 17.4)
    np.testing.assert_allclose(s[:, 24:28], tau / 2.0)
    np.testing.assert_allclose(s[:, 28:30], a["vel"] / 1.5)
    sigma = obs.social_features(a["pos"], a["vel"], a["goal"], a["boundary"], a["ped_pos"], a["ped_vel"],
                                a["ped_mask"])
    # the robot's normalised state and the normalised σ agree on every shared column
    np.testing.assert_array_equal(s[:, obs.social_from_state_columns()], obs.normalise_social(sigma))
    assert [obs.IDC_LAYOUT.names[i] for i in obs.social_from_state_columns()] == list(obs.SOCIAL_LAYOUT.names)


def test_adm_and_heading_variants():
    a = _robot_inputs()
    tau = np.zeros((5, 4))
    s30 = obs.robot_state(**a, torques=tau, scene_size=12.0, tau_max=2.0)
    s24 = obs.adm_state(a["pos"], a["goal"], a["boundary"], a["ped_pos"], a["ped_vel"], a["ped_mask"], 12.0)
    np.testing.assert_array_equal(s24, s30[:, :24])
    phi, om = np.linspace(-3, 3, 5), np.linspace(-1, 1, 5)
    s33 = obs.robot_state(**a, torques=tau, scene_size=12.0, tau_max=2.0, phi=phi, omega=om)
    assert s33.shape == (5, 33)
    np.testing.assert_array_equal(s33[:, :30], s30)
    np.testing.assert_allclose(s33[:, 30:], np.c_[np.cos(phi), np.sin(phi), om / np.pi])
    assert obs.ADM_LAYOUT.names == obs.IDC_LAYOUT.names[:24]
    assert obs.IDC_HEADING_LAYOUT.names[:30] == obs.IDC_LAYOUT.names
    with pytest.raises(ValueError, match="together"):
        obs.robot_state(**a, torques=tau, scene_size=12.0, tau_max=2.0, phi=phi)


def test_one_function_builds_the_neighbour_block(monkeypatch):
    """σ, the 30-D, 33-D and 24-D states all take their neighbour block from _neighbour_block."""
    calls = []

    def spy(pos, *args):
        calls.append(len(pos))
        return np.full((len(pos), 16), 0.123)

    monkeypatch.setattr(obs, "_neighbour_block", spy)
    a = _robot_inputs(m=3)
    sig = obs.social_features(a["pos"], a["vel"], a["goal"], a["boundary"], a["ped_pos"], a["ped_vel"],
                              a["ped_mask"])
    s30 = obs.robot_state(**a, torques=np.zeros((3, 4)), scene_size=10.0, tau_max=1.0)
    s24 = obs.adm_state(a["pos"], a["goal"], a["boundary"], a["ped_pos"], a["ped_vel"], a["ped_mask"], 10.0)
    assert calls == [3, 3, 3]
    assert np.all(sig[:, 6:22] == 0.123)
    want = np.tile([0.123 / 10, 0.123 / 10, 0.123 / 1.5, 0.123 / 1.5], 4)
    np.testing.assert_allclose(s30[:, 8:24], np.tile(want, (3, 1)))
    np.testing.assert_allclose(s24[:, 8:24], np.tile(want, (3, 1)))


def test_layout_round_trip_and_mismatch():
    for lay in (obs.SOCIAL_LAYOUT, obs.IDC_LAYOUT, obs.ADM_LAYOUT, obs.IDC_HEADING_LAYOUT):
        d = json.loads(json.dumps(lay.to_dict(), allow_nan=False))  # strict JSON
        assert obs.FeatureLayout.from_dict(d) == lay
        lay.check_compatible(d)
    d = obs.SOCIAL_LAYOUT.to_dict()
    d["scales"][22] = 2.0
    with pytest.raises(ValueError, match="column 22"):
        obs.SOCIAL_LAYOUT.check_compatible(d)
    with pytest.raises(ValueError, match="columns"):
        obs.SOCIAL_LAYOUT.check_compatible(obs.IDC_LAYOUT)
    assert len({lay.version for lay in (obs.SOCIAL_LAYOUT, obs.IDC_LAYOUT, obs.ADM_LAYOUT,
                                        obs.IDC_HEADING_LAYOUT)}) == 4


def test_shape_errors():
    p, v, g, b, op, ov, mask = _agent0()
    with pytest.raises(ValueError, match="boundary"):
        obs.social_features(p, v, g, b[:, :3], op, ov, mask)
    with pytest.raises(ValueError, match="others_mask"):
        obs.social_features(p, v, g, b, op, ov, mask.astype(int))
    with pytest.raises(ValueError, match="vel"):
        obs.social_features(p, np.zeros((2, 2)), g, b, op, ov, mask)


@settings(max_examples=60, deadline=None)
@given(k=st.integers(0, 9), m=st.integers(1, 4), seed=st.integers(0, 2**31 - 1))
def test_property_fixed_shape_finite_and_permutation_invariant(k, m, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-5, 5, (m, 2))
    op = rng.uniform(-20, 20, (m, k, 2))
    ov = rng.uniform(-2, 2, (m, k, 2))
    mask = rng.uniform(size=(m, k)) < 0.7
    args = (pos, rng.normal(size=(m, 2)), rng.normal(size=(m, 2)), rng.uniform(0, 9, (m, 4)))
    sigma = obs.social_features(*args, op, ov, mask)
    assert sigma.shape == (m, 24) and np.isfinite(sigma).all()
    perm = rng.permutation(k)
    np.testing.assert_array_equal(obs.social_features(*args, op[:, perm], ov[:, perm], mask[:, perm]), sigma)
    n_valid = np.minimum(mask.sum(1), 4)
    blocks = sigma[:, 6:22].reshape(m, 4, 4)
    for i in range(m):
        np.testing.assert_array_equal(blocks[i, n_valid[i]:], np.tile(PAD, (4 - n_valid[i], 1)))


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, (3, 24), elements=st.floats(-1e3, 1e3)))
def test_property_normalised_ranges(raw):
    n = obs.normalise_social(raw)
    assert np.all(np.abs(n[:, :2]) <= 1) and np.all((n[:, 2:6] >= 0) & (n[:, 2:6] <= 1))
    rel = n[:, 6:22].reshape(3, 4, 4)[..., :2]
    assert np.all(np.abs(rel) <= 1)
