"""The reward-loss monitor of MODEL.md §8.5 (Eq. 10 on the 750-cell descriptor grid), on known answers."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from idc.algos.irl import reward_loss as rl_
from idc.algos.irl.reward_loss import (
    CMIN_EDGES,
    GRID_SHAPE,
    KAPPA_EDGES,
    N_CELLS,
    RHO_EDGES,
    SPEED_EDGES,
    RewardLossMonitor,
    cell_index,
    descriptor,
    descriptor_from_features,
    features_histogram,
    squared_error,
    visitation_histogram,
)

PAD = (7.07, 7.07, 0.0, 0.0)  # §5.1 padding slot: 10 m away, at rest


def psi_rows(*rows):
    return np.array(rows, dtype=np.float64)


def component_bins(k, values):
    """Bin of ``values`` along component k, all other components fixed at their first bin."""
    psi = np.zeros((len(values), 4))
    psi[:, 3] = -1.0
    psi[:, k] = values
    cells = cell_index(psi)
    return np.unravel_index(cells, GRID_SHAPE)[k].tolist()


def test_grid():
    assert GRID_SHAPE == (6, 5, 5, 5) and N_CELLS == 750


@pytest.mark.parametrize(
    "k, edges",
    [(0, RHO_EDGES), (1, CMIN_EDGES), (2, SPEED_EDGES), (3, KAPPA_EDGES)],
)
def test_values_on_edges_go_to_the_bin_above_and_last_edge_is_closed(k, edges):
    n_bins = len(edges) - 1
    finite = [e for e in edges if math.isfinite(e)]
    # every finite edge opens its bin (right-open bins) ...
    expected = [min(i, n_bins - 1) for i in range(len(finite))]
    assert component_bins(k, finite) == expected
    # ... the value just below an interior edge stays in the bin below
    below = [np.nextafter(e, -np.inf) for e in edges[1:-1]]
    assert component_bins(k, below) == list(range(n_bins - 1))
    # the last bin is closed (κ = 1) or unbounded (+∞); out-of-range values are clamped to the end bins
    assert component_bins(k, [edges[-1], 1e9 if edges[-1] == math.inf else 1.0 + 1e-12]) == [n_bins - 1] * 2
    assert component_bins(k, [edges[0] - 1e-12]) == [0]


def test_cells_are_c_order_and_cover_the_grid():
    assert cell_index(psi_rows((0.5, 1.0, 1.0, 0.9)))[0] == 2 * 125 + 1 * 25 + 2 * 5 + 3
    assert cell_index(psi_rows((0.0, 0.0, 0.0, -1.0), (np.inf, np.inf, np.inf, 1.0))).tolist() == [0, 749]
    # the left edge of every bin lies in that bin, so the grid of left edges hits every cell once, in order
    left = [edges[:-1] for edges in (RHO_EDGES, CMIN_EDGES, SPEED_EDGES, KAPPA_EDGES)]
    grid = np.stack(np.meshgrid(*left, indexing="ij"), axis=-1).reshape(-1, 4)
    assert cell_index(grid).tolist() == list(range(N_CELLS))


def test_nan_descriptor_is_an_error():
    with pytest.raises(ValueError, match="NaN"):
        cell_index(psi_rows((np.nan, 1.0, 1.0, 0.0)))


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (20, 4), elements=st.floats(allow_nan=False, allow_infinity=True)))
def test_cell_index_always_in_range(psi):
    c = cell_index(psi)
    assert c.shape == (20,) and c.min() >= 0 and c.max() < N_CELLS


def test_descriptor_zeroes_kappa_below_min_speed():
    psi = descriptor([0.5] * 4, [1.0] * 4, [0.0, 0.0999, 0.1, 1.0], [np.nan, 0.7, 0.7, 1.0 + 1e-15])
    assert psi.shape == (4, 4)
    assert psi[:, 3].tolist() == [0.0, 0.0, 0.7, 1.0]
    with pytest.raises(ValueError, match="differ in length"):
        descriptor([0.5], [1.0, 2.0], [0.0], [0.0])


def test_descriptor_from_features_known_rows():
    x = np.zeros((3, 24))
    # row 0: goal 5 m away (d0 = 10 m), pedestrians 0.5 m (slot 0) and 1 m (slot 1) away, moving straight at
    # the goal at 1 m/s
    x[0, 0:2] = (3.0, 4.0)
    x[0, 2:6] = (9.0, 9.0, 9.0, 9.0)
    x[0, 6:22] = np.array([(0.3, 0.4, 0.0, 0.0), (0.6, 0.8, 1.0, 0.0), PAD, PAD]).reshape(-1)
    x[0, 22:24] = (0.6, 0.8)
    # row 1: no pedestrians (all padding), moving perpendicular to the goal at 0.5 m/s
    x[1, 0:2] = (0.0, 2.0)
    x[1, 6:22] = np.array([PAD] * 4).reshape(-1)
    x[1, 22:24] = (0.5, 0.0)
    # row 2: exactly on the goal and moving: κ is undefined, set to 0
    x[2, 6:22] = np.array([PAD] * 4).reshape(-1)
    x[2, 22:24] = (0.0, -1.3)
    psi = descriptor_from_features(x, np.array([10.0, 4.0, 3.0]))
    np.testing.assert_allclose(psi[0], [0.5, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(psi[1], [0.5, math.hypot(7.07, 7.07), 0.5, 0.0])
    np.testing.assert_allclose(psi[2], [0.0, math.hypot(7.07, 7.07), 1.3, 0.0])
    bins = np.unravel_index(cell_index(psi), GRID_SHAPE)
    assert [b.tolist() for b in bins] == [[2, 2, 0], [1, 4, 4], [2, 1, 3], [4, 1, 1]]


def test_descriptor_from_features_rejects_bad_input():
    with pytest.raises(ValueError, match=r"\(M, 24\)"):
        descriptor_from_features(np.zeros((2, 23)), np.ones(2))
    with pytest.raises(ValueError, match="> 0"):
        descriptor_from_features(np.zeros((2, 24)), np.array([1.0, 0.0]))


def test_visitation_histogram():
    h = visitation_histogram(np.array([0, 3, 3, 749]))
    assert h.shape == (750,) and h.sum() == pytest.approx(1.0)
    assert (h[0], h[3], h[749]) == (0.25, 0.5, 0.25)
    hw = visitation_histogram(np.array([0, 3]), weights=np.array([3.0, 1.0]))
    assert (hw[0], hw[3]) == (0.75, 0.25)
    assert visitation_histogram(np.array([1, 2]), n_cells=3).tolist() == [0.0, 0.5, 0.5]
    for bad in (np.array([750]), np.array([-1]), np.array([0.5])):
        with pytest.raises(ValueError, match="cell ids"):
            visitation_histogram(bad)
    with pytest.raises(ValueError, match="zero total mass"):
        visitation_histogram(np.array([], dtype=np.int64))
    with pytest.raises(ValueError, match="non-negative"):
        visitation_histogram(np.array([1, 2]), weights=np.array([1.0, -1.0]))


def test_squared_error_known_answers():
    p = visitation_histogram(np.array([1, 5, 5, 9]))
    assert squared_error(p, p) == 0.0
    one_a, one_b = np.eye(N_CELLS)[0], np.eye(N_CELLS)[7]
    assert squared_error(one_a, one_b) == 2.0
    assert squared_error([0.5, 0.5, 0.0], [0.0, 0.5, 0.5]) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        squared_error(np.ones(3) / 3, np.ones(4) / 4)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.integers(0, N_CELLS - 1), min_size=1, max_size=50),
    st.lists(st.integers(0, N_CELLS - 1), min_size=1, max_size=50),
)
def test_squared_error_bounded(a, b):
    assert (
        0.0
        <= squared_error(visitation_histogram(np.array(a)), visitation_histogram(np.array(b)))
        <= 2.0 + 1e-12
    )


def test_features_histogram_matches_pipeline():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 24)) * 2
    d0 = np.full(200, 5.0)
    h = features_histogram(x, d0)
    np.testing.assert_array_equal(h, visitation_histogram(cell_index(descriptor_from_features(x, d0))))


def test_monitor_normalises_by_first_value_per_env():
    e = np.eye(N_CELLS)
    p_e = 0.5 * (e[0] + e[1])
    mon = RewardLossMonitor()
    assert mon.update("goed", p_e, e[5]) == 1.0  # L_sq = 0.5 + 1 = 1.5, the baseline
    assert mon.update("te", p_e, e[0]) == 1.0  # separate baseline: L_sq = 0.25 + 0.25 = 0.5
    assert mon.update("goed", p_e, e[0]) == pytest.approx(0.5 / 1.5)
    assert mon.update("goed", p_e, p_e) == 0.0
    assert mon.update("te", p_e, e[5]) == pytest.approx(3.0)
    assert mon.normalised("goed") == pytest.approx([1.0, 1 / 3, 0.0])
    assert mon.history["goed"] == pytest.approx([1.5, 0.5, 0.0])

    restored = RewardLossMonitor()
    restored.load_state_dict(mon.state_dict())
    assert restored.update("goed", p_e, e[0]) == pytest.approx(1 / 3)


def test_monitor_first_report_is_exactly_one_for_any_value():
    for value in (1e-300, 0.37, 2.0):
        mon = RewardLossMonitor()
        assert mon.record("te", value) == 1.0


def test_monitor_zero_baseline_rule():
    mon = RewardLossMonitor()
    with pytest.warns(RuntimeWarning, match="baseline"):
        assert mon.record("goed", 0.0) == 1.0
    assert mon.degenerate("goed")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once only
        assert mon.record("goed", 0.0) == 1.0
        assert mon.record("goed", 0.1) == math.inf
    assert not mon.degenerate("te")
    with pytest.raises(ValueError):
        mon.record("te", -1.0)


def test_unbiased_squared_error_equal_clusters_is_exact():
    # every cluster has the same histogram q: the estimate is exactly ||p - q||^2 (no noise to remove)
    p = np.zeros(rl_.N_CELLS)
    p[[0, 1, 2]] = [0.5, 0.3, 0.2]
    cells = np.tile([0, 0, 1, 3], 5)  # q = (0.5, 0.25, 0, 0.25) in each of 5 clusters
    clusters = np.repeat(np.arange(5), 4)
    q = rl_.visitation_histogram(cells)
    assert rl_.squared_error_unbiased(p, cells, clusters) == pytest.approx(rl_.squared_error(p, q))


def test_unbiased_squared_error_removes_the_sampling_floor():
    # clusters are whole "episodes" stuck in one cell (maximal within-episode correlation), drawn from
    # P_pi; the plug-in value is biased upwards by about (1 - sum P_pi^2)/G, the estimate is not
    rng = np.random.default_rng(0)
    p_e = np.zeros(rl_.N_CELLS)
    p_e[:4] = [0.4, 0.3, 0.2, 0.1]
    p_pi = np.zeros(rl_.N_CELLS)
    p_pi[:4] = [0.25, 0.25, 0.25, 0.25]
    truth = rl_.squared_error(p_e, p_pi)  # 0.05
    g, n = 20, 30
    plug, unb = [], []
    for _ in range(400):
        ep_cell = rng.choice(rl_.N_CELLS, size=g, p=p_pi)
        cells, clusters = np.repeat(ep_cell, n), np.repeat(np.arange(g), n)
        plug.append(rl_.squared_error(p_e, rl_.visitation_histogram(cells)))
        unb.append(rl_.squared_error_unbiased(p_e, cells, clusters))
    floor = (1 - np.sum(p_pi ** 2)) / g  # 0.0375
    assert np.mean(plug) == pytest.approx(truth + floor, rel=0.1)
    assert np.mean(unb) == pytest.approx(truth, abs=0.004)  # standard error ~0.0015


def test_unbiased_squared_error_rejects_bad_input():
    p = rl_.visitation_histogram(np.array([0, 1]))
    with pytest.raises(ValueError, match="2 clusters"):
        rl_.squared_error_unbiased(p, np.array([0, 1]), np.array([7, 7]))
    with pytest.raises(ValueError, match="equal length"):
        rl_.squared_error_unbiased(p, np.array([0, 1]), np.array([0]))
    with pytest.raises(ValueError, match="cell ids"):
        rl_.squared_error_unbiased(p, np.array([0, rl_.N_CELLS]), np.array([0, 1]))
    with pytest.raises(ValueError, match="p_expert"):
        rl_.squared_error_unbiased(p[:10], np.array([0, 1]), np.array([0, 1]))
