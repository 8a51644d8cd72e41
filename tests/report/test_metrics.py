"""Known-answer tests for idc.report.metrics on hand-made trajectories (MODEL.md §11.1)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from idc.report import metrics as M

DT = 0.02


def straight(T_end=10.0, speed=(0.6, 0.8), dt=DT):
    t = np.arange(round(T_end / dt) + 1) * dt
    v = np.tile(np.asarray(speed, float), (t.size, 1))
    p = t[:, None] * v
    return t, p, v


# ------------------------------------------------------------------------------------------ kinematics


def test_straight_line_constant_speed():
    t, p, v = straight()
    assert M.path_length(p) == pytest.approx(10.0)  # |v| = 1 m/s for 10 s
    assert M.time_to_goal(t, "goal") == pytest.approx(10.0)
    assert math.isnan(M.time_to_goal(t, "timeout"))
    for dl in (None, 0.4):
        assert np.max(M.accelerations(v, DT, dl)) == pytest.approx(0.0, abs=1e-12)
        assert np.max(M.jerk(v, DT, dl)) == pytest.approx(0.0, abs=1e-12)
    assert M.accelerations(v, DT, None).shape == (t.size - 1,)
    assert M.accelerations(v, DT, 0.4).shape == (25,)  # 26 samples at 0.4 s over 10 s


def test_time_to_goal_first_arrival():
    t, p, _ = straight()
    goal = p[-1]  # 0.3 m before the end is reached at t = 9.7 s
    assert M.time_to_goal(t, "goal", p, goal, eps=0.3) == pytest.approx(9.7)


@pytest.mark.parametrize("dt_native", [0.02, 0.03])
def test_constant_acceleration_both_rates(dt_native):
    acc = np.array([0.3, 0.4])  # |a| = 0.5 m/s²
    t = np.arange(round(8.0 / dt_native) + 1) * dt_native
    v = t[:, None] * acc
    for dl in (None, 0.4):
        a = M.accelerations(v, dt_native, dl)
        np.testing.assert_allclose(a, 0.5, rtol=1e-9)
        np.testing.assert_allclose(M.jerk(v, dt_native, dl), 0.0, atol=1e-9)


def test_velocity_step_depends_on_rate():
    """A 1 m/s step between two native samples: 50 m/s² at 0.02 s, 2.5 m/s² at 0.4 s (A38)."""
    t = np.arange(201) * DT
    v = np.zeros((t.size, 2))
    v[101:, 0] = 1.0  # the step falls between t = 2.00 and 2.02 s
    assert M.accelerations(v, DT, None).max() == pytest.approx(50.0)
    assert M.accelerations(v, DT, 0.4).max() == pytest.approx(2.5)
    assert M.accelerations(v, DT, 0.4).mean() == pytest.approx(2.5 / 10)


def test_constant_jerk():
    c = 0.2  # m/s³ along y
    t = np.arange(401) * DT
    v = np.stack([np.zeros_like(t), 0.5 * c * t**2], axis=1)
    for dl in (None, 0.4):
        np.testing.assert_allclose(M.jerk(v, DT, dl), c, rtol=1e-6)


def test_resample_rules():
    x = np.arange(41, dtype=float)
    np.testing.assert_array_equal(M.resample(x, 0.02, 0.4), [0.0, 20.0, 40.0])
    assert M.resample(x, 0.02, None) is not None and M.resample(x, 0.02, None).shape == (41,)
    with pytest.raises(ValueError):
        M.resample(x, 0.4, 0.02)


# ------------------------------------------------------------------------------------------ proxemics


def test_proxemic_intrusion_three_of_ten_seconds():
    t = np.arange(501) * DT  # 0 … 10 s
    d = np.full((t.size, 4), 3.0)
    d[:, 1] = 5.0
    inside = (t >= 2.0 - 1e-9) & (t < 5.0 - 1e-9)  # [2, 5) s
    d[inside, 2] = 1.0  # a pedestrian within 1.2 m for exactly 3 s
    d[:, 3] = np.nan  # an absent slot
    assert M.time_fraction_within(d, 1.2, t) == pytest.approx(0.3)
    assert M.time_fraction_within(d, 0.5, t) == 0.0
    assert M.time_fraction_within(d, 1.0, t) == 0.0  # strict "<"
    assert M.min_distance(d) == pytest.approx(1.0)
    assert M.min_clearance(d) == pytest.approx(1.0 - 0.61)
    # clearance-based: 1.0 − 0.61 = 0.39 < 0.5 for the same 3 s
    assert M.time_fraction_within(d - 0.61, 0.5, t) == pytest.approx(0.3)
    # without times: fraction of samples (150 of 501)
    assert M.time_fraction_within(d, 1.2) == pytest.approx(150 / 501)


def test_proxemics_no_pedestrians():
    d = np.full((10, 4), np.nan)
    assert math.isnan(M.min_distance(d))
    assert M.time_fraction_within(d, 1.2, np.arange(10.0)) == 0.0


# ------------------------------------------------------------------------------------------ effort, timing


def test_energy_proxy():
    tau = np.array([[1.0, -1.0, 0.5, 0.0]] * 10)
    w = np.array([[2.0, 2.0, -4.0, 9.0]] * 10)
    # per step |2| + |−2| + |−2| + 0 = 6 W, 10 steps of 0.02 s
    assert M.energy_proxy(tau, w, 0.02) == pytest.approx(1.2)
    assert M.energy_proxy(tau, w, np.full(10, 0.02)) == pytest.approx(1.2)


def test_decision_time_stats():
    s = M.decision_time_stats(np.arange(1, 101) * 1e-3)  # 1 … 100 ms
    assert s["decision_ms"] == pytest.approx(50.5)
    assert s["decision_ms_p95"] == pytest.approx(np.percentile(np.arange(1, 101), 95))
    assert s["decision_ms_std"] == pytest.approx(np.std(np.arange(1, 101), ddof=1))
    assert s["n_decisions"] == 100
    assert math.isnan(M.decision_time_stats([])["decision_ms"])


# ------------------------------------------------------------------------------------------ episode row


def test_episode_metrics_row():
    t, p, v = straight()
    d = np.full((t.size, 4), 2.0)
    d[:100, 0] = 0.55  # contact (clearance −0.06 m) during the first 2 s
    row = M.episode_metrics(
        t=t, pos=p, vel=v, outcome="collision", ped_dist=d,
        torques=np.ones((t.size, 4)), wheel_speeds=np.ones((t.size, 4)),
        decision_times=np.full(t.size, 0.004),
    )  # fmt: skip
    assert row["outcome"] == "collision"
    assert row["path_length"] == pytest.approx(10.0)
    assert math.isnan(row["time_to_goal"])
    assert row["acc_max_log"] == pytest.approx(0.0, abs=1e-12)
    assert row["acc_max_native"] == pytest.approx(0.0, abs=1e-12)
    assert row["min_clearance"] == pytest.approx(0.55 - 0.61)
    assert row["frac_center_below_0.5"] == 0.0
    assert row["frac_center_below_1.2"] == pytest.approx(0.2)
    assert row["frac_clear_below_0.5"] == pytest.approx(0.2)
    assert row["energy"] == pytest.approx(4 * t.size * 0.02)
    assert row["decision_ms"] == pytest.approx(4.0)
    assert all(isinstance(k, str) for k in row)


def test_episode_metrics_point_mass_without_optional_logs():
    t = np.arange(11) * 0.4
    v = np.zeros((11, 2))
    v[5:, 1] = 1.2  # ADM-RL velocity step at a 0.4 s decision
    p = np.cumsum(v * 0.4, axis=0)
    row = M.episode_metrics(t=t, pos=p, vel=v, outcome="timeout")
    assert row["acc_max_log"] == pytest.approx(3.0)
    assert row["acc_max_native"] == pytest.approx(3.0)
    for k in ("energy", "min_distance", "frac_center_below_1.2", "decision_ms"):
        assert math.isnan(row[k])
    with pytest.raises(ValueError):
        M.episode_metrics(t=t, pos=p, vel=v, outcome="crash")


# ------------------------------------------------------------------------------------------ summaries


def test_wilson_interval_hand_computed():
    # k = 5, n = 10, z = 1.96: centre 0.5, half-width (1.96/1.38416)·sqrt(0.025 + 0.009604) = 0.263410
    # (textbook value [0.2366, 0.7634])
    lo, hi = M.wilson_interval(5, 10)
    assert lo == pytest.approx(0.236590, abs=1e-6)
    assert hi == pytest.approx(0.763410, abs=1e-6)
    lo, hi = M.wilson_interval(0, 10)  # centre = half = 0.19208/1.38416 = 0.138770
    assert lo == 0.0 and hi == pytest.approx(0.277540, abs=1e-6)
    lo, hi = M.wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.277540, abs=1e-6)
    assert all(math.isnan(x) for x in M.wilson_interval(0, 0))


def test_bootstrap_deterministic_and_contains_mean():
    x = np.random.default_rng(1).normal(2.0, 1.0, size=50)
    r1 = M.bootstrap_mean_ci(x, np.random.default_rng(7))
    r2 = M.bootstrap_mean_ci(x, np.random.default_rng(7))
    assert r1 == r2
    mean, lo, hi = r1
    assert mean == pytest.approx(x.mean())
    assert lo < mean < hi
    # the CI width is close to the normal-theory 2·1.96·s/√n
    assert hi - lo == pytest.approx(2 * 1.96 * x.std(ddof=1) / math.sqrt(50), rel=0.15)
    assert M.bootstrap_mean_ci([3.0, np.nan], np.random.default_rng(0)) == (3.0, 3.0, 3.0)
    assert all(math.isnan(v) for v in M.bootstrap_mean_ci([], np.random.default_rng(0)))


def test_outcome_rates_sum_to_one():
    outs = ["goal"] * 7 + ["collision"] * 2 + ["timeout"]
    r = M.outcome_rates(outs)
    assert r["n"] == 10
    assert (r["completion_rate"], r["collision_rate"], r["timeout_rate"]) == (0.7, 0.2, 0.1)
    assert r["completion_rate"] + r["collision_rate"] + r["timeout_rate"] == pytest.approx(1.0)
    assert (r["collision_rate_lo"], r["collision_rate_hi"]) == M.wilson_interval(2, 10)
    with pytest.raises(ValueError):
        M.outcome_rates(["goal", "crashed"])


def _fake_episodes():
    rows = []
    for policy, peak in (("idc_sran", 1.0), ("adm_rl", 12.0)):
        for scene in ("scene1", "scene2"):
            for i in range(20):
                outcome = "collision" if i < 2 else ("timeout" if i == 2 else "goal")
                rows.append({
                    "policy": policy, "scene": scene, "seed": i, "outcome": outcome,
                    "acc_max_log": peak * (1 + 0.01 * (i % 3)) if scene == "scene1" else peak,
                    "time_to_goal": 20.0 + i if outcome == "goal" else np.nan,
                    "decision_ms": 2.0, "decision_ms_std": 0.0, "n_decisions": 100.0,
                })  # fmt: skip
    return pd.DataFrame(rows)


def test_summarise_table1():
    df = _fake_episodes()
    s = M.summarise(df, n_boot=500)
    assert list(s[["policy", "scene"]].itertuples(index=False, name=None)) == [
        ("adm_rl", "scene1"), ("adm_rl", "scene2"), ("idc_sran", "scene1"), ("idc_sran", "scene2"),
    ]  # fmt: skip
    np.testing.assert_allclose(s["collision_rate"], 0.1)
    np.testing.assert_allclose(s["timeout_rate"], 0.05)
    np.testing.assert_allclose(s["completion_rate"] + s["collision_rate"] + s["timeout_rate"], 1.0)
    assert (s["completion_rate_lo"] < s["completion_rate"]).all()
    assert (s["completion_rate"] < s["completion_rate_hi"]).all()
    np.testing.assert_allclose(s["comp_time_ms_mean"], 2.0)
    np.testing.assert_allclose(s["comp_time_ms_std"], 0.0)
    np.testing.assert_allclose(s["time_to_goal_mean"], np.mean(np.arange(3, 20) + 20.0))  # goals only
    assert "seed_mean" not in s.columns and "n_decisions_mean" not in s.columns
    assert (s["acc_max_log_lo"] <= s["acc_max_log_mean"]).all()
    pd.testing.assert_frame_equal(s, M.summarise(df, n_boot=500))  # deterministic
    # a group's CI does not depend on other groups or columns being present
    s1 = M.summarise(df[df.scene == "scene1"].drop(columns="time_to_goal"), n_boot=500)
    row = s[(s.policy == "idc_sran") & (s.scene == "scene1")].iloc[0]
    row1 = s1[s1.policy == "idc_sran"].iloc[0]
    assert row["acc_max_log_lo"] == row1["acc_max_log_lo"]


def test_summarise_pooled_computation_time():
    df = pd.DataFrame({
        "policy": ["p", "p"], "outcome": ["goal", "goal"],
        "decision_ms": [1.0, 3.0], "decision_ms_std": [0.0, 0.0], "n_decisions": [1.0, 3.0],
    })  # fmt: skip
    s = M.summarise(df, by=("policy",))
    # all decisions: [1, 3, 3, 3] -> mean 2.5, sample std sqrt(3/3) = 1
    assert s["comp_time_ms_mean"].iloc[0] == pytest.approx(2.5)
    assert s["comp_time_ms_std"].iloc[0] == pytest.approx(1.0)
    assert s["n"].iloc[0] == 2


def test_collision_episodes_flow_into_the_table():
    t, p, v = straight(T_end=2.0)
    rows = [
        {"policy": "idc_sran", **M.episode_metrics(t=t, pos=p, vel=v, outcome="collision")},
        {"policy": "idc_sran", **M.episode_metrics(t=t, pos=p, vel=v, outcome="goal")},
    ]
    s = M.summarise(pd.DataFrame(rows), by=("policy",), n_boot=200)
    assert s["collision_rate"].iloc[0] == 0.5 and s["completion_rate"].iloc[0] == 0.5
    assert s["path_length_mean"].iloc[0] == pytest.approx(2.0)


def test_peak_acceleration_ratio():
    s = M.summarise(_fake_episodes(), n_boot=200)
    r = M.peak_acceleration_ratio(s)
    assert list(r.index) == ["scene1", "scene2"]
    np.testing.assert_allclose(r.to_numpy(), [1 / 12, 1 / 12], rtol=1e-12)
    s2 = M.summarise(_fake_episodes()[lambda d: d.scene == "scene2"], by=("policy",), n_boot=200)
    r2 = M.peak_acceleration_ratio(s2)
    assert list(r2.index) == ["all"] and r2.iloc[0] == pytest.approx(1 / 12)
    with pytest.raises(KeyError):
        M.peak_acceleration_ratio(s, num="nobody")
