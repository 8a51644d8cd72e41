"""Tests of the ADM-RL point mass (idc/sim/point_mass.py, MODEL.md §5.2)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from idc.sim import point_mass as pm
from idc.sim.point_mass import PointMassParams

P = PointMassParams()


def test_defaults_and_validation():
    assert (P.v_max, P.radius, P.decision_period) == (1.5, 0.36, 0.4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.v_max = 2.0  # type: ignore[misc]
    for bad in ({"v_max": 0.0}, {"decision_period": -0.4}, {"radius": -1.0}):
        with pytest.raises(ValueError):
            PointMassParams(**bad)


def test_velocity_from_action_scales_and_clips_per_axis():
    np.testing.assert_allclose(pm.velocity_from_action(P, [0.5, -1.0]), [0.75, -1.5])
    np.testing.assert_allclose(pm.velocity_from_action(P, [3.0, -7.0]), [1.5, -1.5])
    np.testing.assert_allclose(pm.velocity_from_action(P, [[1.0, 1.0], [0.0, 0.2]]), [[1.5, 1.5], [0.0, 0.3]])


def test_step_moves_by_velocity_times_decision_period():
    pos, vel = pm.step(P, [1.0, 2.0], [1.0, -0.5])
    np.testing.assert_allclose(vel, [1.5, -0.75])
    np.testing.assert_allclose(pos, [1.0 + 1.5 * 0.4, 2.0 - 0.75 * 0.4])
    pos, _ = pm.step(P, [1.0, 2.0], [1.0, -0.5], dt=0.1)
    np.testing.assert_allclose(pos, [1.15, 1.925])


@settings(max_examples=100, deadline=None)
@given(
    arrays(np.float64, (7, 2), elements=st.floats(-20, 20, allow_nan=False)),
    arrays(np.float64, (7, 2), elements=st.floats(-5, 5, allow_nan=False)),
)
def test_step_is_batched_and_speed_bounded(pos, action):
    new, vel = pm.step(P, pos, action)
    assert new.shape == vel.shape == (7, 2)
    assert np.all(np.abs(vel) <= P.v_max)
    np.testing.assert_allclose(np.abs(new - pos), np.abs(vel) * P.decision_period, atol=1e-12)
    for i in range(7):
        np.testing.assert_array_equal(pm.step(P, pos[i], action[i])[0], new[i])


def test_velocity_changes_stepwise_between_decisions():
    """The baseline's defining trait: one decision can flip the velocity, i.e. |Δv| / Δt_A up to 7.5 m/s²
    per axis (MODEL.md §11.1 puts ADM-RL's peak near 12 m/s²)."""
    _, v1 = pm.step(P, [0.0, 0.0], [1.0, 1.0])
    _, v2 = pm.step(P, [0.0, 0.0], [-1.0, -1.0])
    assert np.linalg.norm(v2 - v1) / P.decision_period == pytest.approx(2 * 1.5 * np.sqrt(2) / 0.4)
