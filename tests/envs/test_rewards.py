"""Known-answer and property tests for idc.envs.rewards (MODEL.md §6–§7)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from idc.envs import rewards as R

FAR = [100.0, 100.0, 100.0, 100.0]


def a(*rows):
    return np.asarray(rows, dtype=float)


# ---------------------------------------------------------------------------------------------- force


class TestForceReward:
    def test_aligned_opposed_orthogonal_diagonal(self):
        F = a([10, 0], [-10, 0], [0, 10], [10, 10])
        d = a([5, 0], [5, 0], [1, 0], [1, 0])
        np.testing.assert_allclose(R.force_reward(F, d), [1, -1, 0, 1 / math.sqrt(2)], atol=1e-12)

    def test_dead_zone_and_zero_vectors(self):
        F = a([0.5, 0.5], [0, 0], [10, 0], [1.0, 0])
        d = a([1, 0], [1, 0], [0, 0], [1, 0])
        # |F| = 0.707 < 1 N -> 0; F = 0 -> 0; at the goal -> 0; |F| = F_eps exactly -> cos θ
        np.testing.assert_array_equal(R.force_reward(F, d), [0, 0, 0, 1])

    def test_scale_invariant_in_goal_distance(self):
        F = a([3, 4])
        assert R.force_reward(F, a([1, 0]))[0] == pytest.approx(0.6)
        assert R.force_reward(F, a([1e-9, 0]))[0] == pytest.approx(0.6)
        assert R.force_reward(F, a([1e9, 0]))[0] == pytest.approx(0.6)

    def test_velocity_error_variant(self):
        d = a([1, 0], [1, 0], [1, 0], [0, 0])
        vel = a([1.3, 0], [0, 1], [2, 0], [0.5, 0])
        F = a([10, 0], [13, -10], [-10, 0], [-10, 0])
        out = R.force_reward(F, d, variant="velocity_error", vel=vel)
        # zero velocity error -> 0; F along e = (1.3, -1) -> 1; overshoot: braking -> +1; at goal: e = -v
        np.testing.assert_allclose(out, [0, 1, 1, 1], atol=1e-12)
        # the literal goal variant penalises that same braking
        assert R.force_reward(F[2:3], d[2:3])[0] == -1

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="needs vel"):
            R.force_reward(a([1, 0]), a([1, 0]), variant="velocity_error")
        with pytest.raises(ValueError, match="unknown"):
            R.force_reward(a([1, 0]), a([1, 0]), variant="nope")


# ---------------------------------------------------------------------------------------------- avoidance


def avoid(pos, vel, F, peds=(), boundary=FAR, mask=None, **kw):
    """One-sample wrapper: peds is a list of ((px, py), (vx, vy))."""
    K = len(peds)
    pp = np.array([p for p, _ in peds], float).reshape(1, K, 2)
    pv = np.array([v for _, v in peds], float).reshape(1, K, 2)
    m = np.ones((1, K), bool) if mask is None else np.asarray(mask, bool).reshape(1, K)
    out = R.avoidance_reward(a(pos), a(vel), a(F), pp, pv, m, a(boundary), **kw)
    assert out.shape == (1,)
    return float(out[0])


class TestAvoidanceReward:
    w_head_on = (3.0 - math.sqrt(2)) / (3.0 - 0.61)

    def test_head_on_accelerate_vs_brake(self):
        ped = [((1, 1), (0, 0))]
        assert avoid([0, 0], [1, 1], [10, 10], ped) == pytest.approx(-self.w_head_on)
        assert avoid([0, 0], [1, 1], [-10, -10], ped) == pytest.approx(self.w_head_on)
        # mixed: accelerate on x, brake on y -> 0
        assert avoid([0, 0], [1, 1], [10, -10], ped) == pytest.approx(0.0)
        # only one axis above the dead zone -> half
        assert avoid([0, 0], [1, 1], [10, 0.5], ped) == pytest.approx(-0.5 * self.w_head_on)

    def test_relative_velocity_decides_activation(self):
        # pedestrian running away faster than the robot: not approaching
        assert avoid([0, 0], [1, 1], [10, 10], [((1, 1), (2, 2))]) == 0.0
        # pedestrian walking into a robot at rest: approaching (Δv = -v_ped closes the gap); a force away
        # from the pedestrian opposes the closing velocity (+), a force toward it is penalised (-)
        ped = [((1, 1), (-1, -1))]
        assert avoid([0, 0], [0, 0], [-10, -10], ped) == pytest.approx(self.w_head_on)
        assert avoid([0, 0], [0, 0], [10, 10], ped) == pytest.approx(-self.w_head_on)

    def test_joint_activation_needs_both_axes(self):
        assert avoid([0, 0], [1, 0], [10, 10], [((1, 1), (0, 0))]) == 0.0
        assert avoid([0, 0], [1, 1], [10, 10], [((1, 0), (0, 0))]) == 0.0  # Δp_y = 0

    def test_distance_hinge(self):
        ped_far = [((2.5, 2.5), (0, 0))]  # d = 3.54 > d_act
        assert avoid([0, 0], [1, 1], [10, 10], ped_far) == 0.0
        ped_touch = [((0.3, 0.3), (0, 0))]  # d = 0.42 < d_coll -> w = 1
        assert avoid([0, 0], [1, 1], [10, 10], ped_touch) == pytest.approx(-1.0)

    def test_mask_and_nan_padding(self):
        ped = [((1, 1), (0, 0)), ((np.nan, np.nan), (np.nan, np.nan))]
        assert avoid([0, 0], [1, 1], [10, 10], ped, mask=[False, False]) == 0.0
        assert avoid([0, 0], [1, 1], [10, 10], ped, mask=[True, False]) == pytest.approx(-self.w_head_on)

    def test_sum_over_pedestrians(self):
        ped = [((1, 1), (0, 0)), ((1, 1), (0, 0))]
        assert avoid([0, 0], [1, 1], [10, 10], ped) == pytest.approx(-2 * self.w_head_on)

    def test_no_pedestrians(self):
        assert avoid([0, 0], [1, 1], [10, 10], []) == 0.0

    def test_wall_in_direction_of_motion(self):
        w = (3.0 - 1.0) / (3.0 - 0.36)
        b = [1.0, 0.5, 100, 100]  # +X wall 1 m ahead, -X wall 0.5 m behind
        assert avoid([0, 0], [1, 0], [10, 0], boundary=b) == pytest.approx(-0.5 * w)
        assert avoid([0, 0], [1, 0], [-10, 0], boundary=b) == pytest.approx(0.5 * w)
        # moving away from the close -X wall: only the +X wall (ahead) counts
        b2 = [5.0, 0.5, 100, 100]
        assert avoid([0, 0], [1, 0], [10, 0], boundary=b2) == 0.0
        # at rest: no wall is approached
        assert avoid([0, 0], [0, 0], [10, 0], boundary=b) == 0.0
        # both axes: walls add
        assert avoid([0, 0], [1, -1], [10, -10], boundary=[1.0, 9, 9, 1.0]) == pytest.approx(-w)

    def test_magnitude_scaled(self):
        ped = [((1, 1), (0, 0))]
        Fr = 100.0
        got = avoid([0, 0], [1, 1], [Fr / 2, Fr / 2], ped, magnitude_scaled=True, F_ref=Fr)
        assert got == pytest.approx(-0.5 * self.w_head_on)
        got = avoid([0, 0], [1, 1], [2 * Fr, 2 * Fr], ped, magnitude_scaled=True, F_ref=Fr)
        assert got == pytest.approx(-self.w_head_on)
        assert R.F_REF_DEFAULT == pytest.approx(4 * 2.0 / 0.075)

    def test_batched_rows_are_independent(self):
        pos = a([0, 0], [0, 0])
        vel = a([1, 1], [1, 1])
        F = a([10, 10], [-10, -10])
        pp = np.array([[[1, 1]], [[1, 1]]], float)
        pv = np.zeros((2, 1, 2))
        out = R.avoidance_reward(pos, vel, F, pp, pv, np.ones((2, 1), bool), np.full((2, 4), 100.0))
        np.testing.assert_allclose(out, [-self.w_head_on, self.w_head_on])

    def test_distance_weight(self):
        np.testing.assert_allclose(R.distance_weight([0.0, 0.61, 1.805, 3.0, 9.0]), [1, 1, 0.5, 0, 0])
        with pytest.raises(ValueError):
            R.distance_weight(1.0, d_act=0.5, d_coll=0.61)


# ---------------------------------------------------------------------------------------------- discrete


class TestDiscrete:
    def test_collision_pedestrian_contact_threshold(self):
        pos = a([0, 0], [0, 0], [0, 0])
        pp = np.array([[[0.61, 0]], [[0.62, 0]], [[0.0, 0]]])
        m = np.array([[True], [True], [False]])
        np.testing.assert_array_equal(R.collision(pos, pp, m, np.full((3, 4), 5.0)), [True, False, False])

    def test_collision_boundary_and_wall_hit(self):
        pos = np.zeros((3, 2))
        pp = np.zeros((3, 0, 2))
        m = np.zeros((3, 0), bool)
        b = a([5, 5, 5, 0.36], [5, 5, 5, 0.37], [5, 5, 5, 5])
        np.testing.assert_array_equal(R.collision(pos, pp, m, b), [True, False, False])
        np.testing.assert_array_equal(
            R.collision(pos, pp, m, b, wall_hit=[False, False, True]), [True, False, True]
        )

    def test_goal_reached(self):
        np.testing.assert_array_equal(R.goal_reached(a([0.3, 0], [0.31, 0]), np.zeros((2, 2))), [True, False])

    def test_event_rewards_signs(self):
        np.testing.assert_array_equal(R.collision_reward([True, False]), [-1.0, 0.0])
        np.testing.assert_array_equal(R.completion_reward([True, False]), [1.0, 0.0])
        np.testing.assert_array_equal(R.completion_reward([True, True], collided=[True, False]), [0.0, 1.0])


# ---------------------------------------------------------------------------------------------- regularisers


class TestRegularisers:
    L, r, tmax = 0.40, 0.075, 2.0

    def test_yaw(self):
        full = 4 * self.L * self.tmax / self.r
        np.testing.assert_allclose(
            R.yaw_penalty(np.array([0.0, full, -full / 2, 10 * full]), self.L, self.r, self.tmax),
            [0, -1, -0.5, -1],
        )

    def test_squeeze_is_the_internal_mode_only(self):
        tau = a([2, 2, -2, -2], [1, 1, 1, 1], [-1, 1, 1, -1], [-1, 1, -1, 1], [1, 0, 0, 0])
        np.testing.assert_allclose(R.squeeze_penalty(tau, self.tmax), [-1, 0, 0, 0, -1 / 8])

    def test_discomfort(self):
        c = a([0.25, 0.5, -1.0, 0.0])
        m = np.array([[True, True, True, False]])
        np.testing.assert_allclose(R.discomfort_penalty(c, m), [-(0.5 + 0 + 1)])

    def test_time_penalty_is_minus_the_decision_period(self):
        np.testing.assert_allclose(R.time_penalty(3, 0.2), [-0.2, -0.2, -0.2])
        for bad in (0.0, -0.1, float("nan"), float("inf")):
            with pytest.raises(ValueError, match="decision_dt"):
                R.time_penalty(2, bad)

    def test_comfort_is_zero_up_to_the_limit_then_linear_and_capped(self):
        acc = a([0.0, 0.0], [0.3, 0.0], [0.0, -0.45], [0.36, 0.48], [30.0, 0.0], [np.nan, 0.0])
        np.testing.assert_allclose(R.comfort_penalty(acc, 0.3), [0, 0, -0.5, -1.0, -10.0, -10.0])
        np.testing.assert_allclose(R.comfort_penalty(acc, 0.3, cap=2.0)[4], -2.0)
        with pytest.raises(ValueError, match="a_comfort"):
            R.comfort_penalty(acc, 0.0)


# ---------------------------------------------------------------------------------------------- weights


class TestCombine:
    def test_default_weights_match_model_md(self):
        w = R.RewardWeights()
        assert w.by_term() == {
            "social": 1.0, "force": 0.05, "avoidance": 0.01, "yaw": 0.01, "squeeze": 0.005,
            "collision": 10.0, "completion": 10.0, "discomfort": 0.0, "comfort": 0.0,
            "time_cost": 0.0,
        }  # fmt: skip
        assert dataclasses.replace(w, c_f=0.0).c_f == 0.0
        with pytest.raises(dataclasses.FrozenInstanceError):
            w.c_f = 1.0  # type: ignore[misc]
        with pytest.raises(ValueError):
            R.RewardWeights(c_coll=-10)

    def test_total_and_weighted_terms(self):
        terms = {
            "social": np.array([-1.0, 0.0]),
            "force": np.array([1.0, -1.0]),
            "collision": R.collision_reward([True, False]),
            "completion": R.completion_reward([False, True]),
        }
        total, weighted = R.combine(terms, R.RewardWeights(), scales={"social": R.social_scale()})
        assert R.social_scale() == pytest.approx(0.05)
        np.testing.assert_allclose(weighted["social"], [-0.05, 0.0])
        np.testing.assert_allclose(weighted["collision"], [-10.0, 0.0])
        np.testing.assert_allclose(weighted["completion"], [0.0, 10.0])
        np.testing.assert_allclose(total, [-0.05 + 0.05 - 10.0, -0.05 + 10.0])
        assert set(weighted) == set(terms)

    def test_mapping_weights_and_errors(self):
        total, _ = R.combine({"x": np.ones(3)}, {"x": 2.0})
        np.testing.assert_allclose(total, [2, 2, 2])
        with pytest.raises(KeyError, match="known terms"):
            R.combine({"bogus": np.ones(1)}, R.RewardWeights())
        with pytest.raises(KeyError):
            R.combine({"force": np.ones(1)}, R.RewardWeights(), scales={"bogus": 2.0})
        with pytest.raises(ValueError):
            R.combine({}, R.RewardWeights())


# ---------------------------------------------------------------------------------------------- properties

# finite floats of every size, with zeros and moderate values over-represented
finite = st.one_of(
    st.just(0.0),
    st.floats(-10, 10),
    st.floats(allow_nan=False, allow_infinity=False),
)


@st.composite
def scenes(draw):
    B = draw(st.integers(1, 3))
    K = draw(st.integers(0, 4))
    arr = lambda *shape: draw(hnp.arrays(np.float64, shape, elements=finite))
    pos, vel, F, goal = arr(B, 2), arr(B, 2), arr(B, 2), arr(B, 2)
    ped_pos, ped_vel = arr(B, K, 2), arr(B, K, 2)
    # coincident points: some pedestrians (and the goal) exactly on the robot
    coincide = draw(hnp.arrays(np.bool_, (B, K)))
    ped_pos = np.where(coincide[..., None], pos[:, None, :], ped_pos)
    if draw(st.booleans()):
        goal = pos.copy()
    mask = draw(hnp.arrays(np.bool_, (B, K)))
    boundary = arr(B, 4)
    tau = arr(B, 4)
    names = ("pos", "vel", "F", "goal", "ped_pos", "ped_vel", "mask", "boundary", "tau", "B", "K")
    return dict(zip(names, (pos, vel, F, goal, ped_pos, ped_vel, mask, boundary, tau, B, K), strict=True))


def _bounded(x, lo, hi, B):
    x = np.asarray(x)
    assert x.shape == (B,)
    assert np.all(np.isfinite(x))
    assert np.all((x >= lo - 1e-12) & (x <= hi + 1e-12))


@settings(max_examples=300, deadline=None)
@given(scenes(), st.booleans())
def test_all_terms_finite_and_bounded(s, scaled):
    B, K = s["B"], s["K"]
    with np.errstate(over="ignore"):
        gv = s["goal"] - s["pos"]  # may overflow to ±inf for extreme draws; the terms must cope
    _bounded(R.force_reward(s["F"], gv), -1, 1, B)
    _bounded(R.force_reward(s["F"], gv, variant="velocity_error", vel=s["vel"]), -1, 1, B)
    ro = R.avoidance_reward(
        s["pos"],
        s["vel"],
        s["F"],
        s["ped_pos"],
        s["ped_vel"],
        s["mask"],
        s["boundary"],
        magnitude_scaled=scaled,
    )
    _bounded(ro, -(K + 1), K + 1, B)
    _bounded(R.yaw_penalty(s["tau"][:, 0], 0.4, 0.075, 2.0), -1, 0, B)
    _bounded(R.squeeze_penalty(s["tau"], 2.0), -1, 0, B)
    with np.errstate(over="ignore"):
        dp = s["pos"][:, None, :] - s["ped_pos"]
        clearance = np.hypot(dp[..., 0], dp[..., 1]) - 0.61
    _bounded(R.discomfort_penalty(clearance, s["mask"]), -K, 0, B)
    _bounded(R.comfort_penalty(s["vel"], 0.3), -10, 0, B)
    hit = R.collision(s["pos"], s["ped_pos"], s["mask"], s["boundary"])
    done = R.goal_reached(s["pos"], s["goal"])
    assert hit.dtype == bool and hit.shape == (B,) and done.shape == (B,)
    terms = {"force": R.force_reward(s["F"], gv), "avoidance": ro,
             "collision": R.collision_reward(hit), "completion": R.completion_reward(done, hit)}  # fmt: skip
    total, _ = R.combine(terms, R.RewardWeights())
    _bounded(total, -10 - 0.05 - 0.01 * (K + 1), 10 + 0.05 + 0.01 * (K + 1), B)


@settings(max_examples=200, deadline=None)
@given(scenes())
def test_avoidance_mirror_and_axis_swap_invariance(s):
    """The sign-invariant form (A17) makes R_o invariant under reflecting X and under swapping X and Y."""
    args = [s["pos"], s["vel"], s["F"], s["ped_pos"], s["ped_vel"]]
    base = R.avoidance_reward(*args, s["mask"], s["boundary"])
    flip = np.array([-1.0, 1.0])
    mirrored = R.avoidance_reward(*[x * flip for x in args], s["mask"], s["boundary"][:, [1, 0, 2, 3]])
    swapped = R.avoidance_reward(*[x[..., ::-1] for x in args], s["mask"], s["boundary"][:, [2, 3, 0, 1]])
    np.testing.assert_allclose(mirrored, base, atol=1e-9)
    np.testing.assert_allclose(swapped, base, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(scenes(), st.floats(0.01, 1e6))
def test_force_reward_invariant_to_positive_scaling(s, k):
    with np.errstate(over="ignore"):
        d = s["goal"] - s["pos"]
    F = np.clip(s["F"], -1e6, 1e6)
    F = np.where(np.abs(F) < 1e-100, 0.0, F)  # keep k·F from underflowing to 0
    base = R.force_reward(F, d, F_eps=0.0)
    np.testing.assert_allclose(R.force_reward(k * F, d, F_eps=0.0), base, atol=1e-9)
    np.testing.assert_allclose(R.force_reward(-F, d, F_eps=0.0), -base, atol=1e-9)
