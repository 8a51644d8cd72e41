"""The measurable "reward loss" of the paper's Fig. 5: Eq. (10) on a fixed descriptor grid, MODEL.md §8.5.

Every state s is mapped to a task-relative descriptor ψ(s) = (ρ, c_min, ‖v‖, κ):

=========  ====================================  ==========================================
component  definition                            bin edges
=========  ====================================  ==========================================
ρ          ‖d‖ / ‖d_0‖ (progress; d = goal − p)   [0, .2, .4, .6, .8, 1, ∞)
c_min      distance to the nearest pedestrian    [0, 0.5, 1.2, 2.0, 3.6, ∞) m (proxemic zones)
‖v‖        own speed                             [0, .3, .8, 1.2, 1.6, ∞) m/s
κ          cos∠(v, d), 0 if ‖v‖ < 0.1 m/s         [−1, 0, .5, .8, .95, 1]
=========  ====================================  ==========================================

giving 6·5·5·5 = 750 cells. Edge handling (:func:`cell_index`): bins are right-open, [e_i, e_{i+1}), so a
value exactly on an interior edge belongs to the bin *above* it; the last bin of each component is closed
(κ = 1 falls into [.95, 1]; ρ, c_min, ‖v‖ = +∞ fall into their last bin). Values below the first edge or
above a finite last edge (round-off such as κ = 1 + 1e−16, or ρ < 0) are clamped into the end bins. NaN is
an error. Cells are numbered in C order over (ρ, c_min, ‖v‖, κ).

L_sq = Σ_b (P_E(b) − P_π(b))² (Eq. (10), :func:`squared_error`) compares the expert's and the policy's
visitation histograms; :class:`RewardLossMonitor` reports L̃_k = L_sq(k) / L_sq(0) per environment
("goed" for GOED-replay, "te" for the training environment), which is 1 at the first report by
construction. Everything here is numpy and vectorised; inputs may be numpy arrays or CPU tensors.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "CMIN_EDGES",
    "GRID_SHAPE",
    "KAPPA_EDGES",
    "KAPPA_MIN_SPEED",
    "N_CELLS",
    "RHO_EDGES",
    "SPEED_EDGES",
    "RewardLossMonitor",
    "cell_index",
    "descriptor",
    "descriptor_from_features",
    "features_histogram",
    "squared_error",
    "squared_error_unbiased",
    "visitation_histogram",
]

RHO_EDGES = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, math.inf)
CMIN_EDGES = (0.0, 0.5, 1.2, 2.0, 3.6, math.inf)
SPEED_EDGES = (0.0, 0.3, 0.8, 1.2, 1.6, math.inf)
KAPPA_EDGES = (-1.0, 0.0, 0.5, 0.8, 0.95, 1.0)
_EDGES = (RHO_EDGES, CMIN_EDGES, SPEED_EDGES, KAPPA_EDGES)
GRID_SHAPE = tuple(len(e) - 1 for e in _EDGES)  # (6, 5, 5, 5)
N_CELLS = int(np.prod(GRID_SHAPE))  # 750
KAPPA_MIN_SPEED = 0.1
"""m/s; below this speed the heading cosine κ is set to 0 (MODEL.md §8.5)."""

# Raw 24-D social feature layout σ of MODEL.md §5.3 (metres, m/s; not normalised).
_GOAL = slice(0, 2)  # goal − position
_BOUNDARY = slice(2, 6)  # d_{+X}, d_{−X}, d_{+Y}, d_{−Y} (unused by ψ)
_NEIGHBOURS = slice(6, 22)  # 4 × (Δx, Δy, vx, vy), padding rows at 10 m
_VELOCITY = slice(22, 24)
N_SOCIAL_FEATURES = 24


def _column(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D (M,), got shape {a.shape}")
    return a


def descriptor(progress_ratio: Any, nearest_ped_dist: Any, speed: Any, cos_to_goal: Any) -> np.ndarray:
    """ψ = (ρ, c_min, ‖v‖, κ), ``(M, 4)`` float64, from four ``(M,)`` arrays.

    ρ is dimensionless, c_min in m, ‖v‖ in m/s. κ is ``cos_to_goal`` clipped to [−1, 1], and set to 0 where
    ``speed < 0.1`` m/s (there it may be anything, NaN included).
    """
    rho = _column(progress_ratio, "progress_ratio")
    cmin = _column(nearest_ped_dist, "nearest_ped_dist")
    v = _column(speed, "speed")
    kappa = _column(cos_to_goal, "cos_to_goal")
    if not (rho.shape == cmin.shape == v.shape == kappa.shape):
        raise ValueError(
            f"descriptor inputs differ in length: {rho.shape}, {cmin.shape}, {v.shape}, {kappa.shape}"
        )
    kappa = np.where(v < KAPPA_MIN_SPEED, 0.0, np.clip(kappa, -1.0, 1.0))
    return np.stack([rho, cmin, v, kappa], axis=1)


def cell_index(psi: Any) -> np.ndarray:
    """Cell id in [0, 750) of each descriptor row ``(M, 4)``: ``(M,)`` int64 (edges: see the module doc)."""
    psi = np.asarray(psi, dtype=np.float64)
    if psi.ndim != 2 or psi.shape[1] != 4:
        raise ValueError(f"psi must be (M, 4), got shape {psi.shape}")
    if np.isnan(psi).any():
        raise ValueError("psi contains NaN; the reward-loss descriptor is undefined there")
    idx = []
    for k, edges in enumerate(_EDGES):  # 4 components, not samples
        inner = np.asarray(edges[1:-1])
        # side="right": a value equal to an inner edge goes to the bin above (right-open bins); values at
        # or beyond the last edge land in the last bin (closed), values below the first in bin 0.
        idx.append(np.searchsorted(inner, psi[:, k], side="right"))
    return np.ravel_multi_index(tuple(idx), GRID_SHAPE).astype(np.int64)


def descriptor_from_features(raw_social_features: Any, initial_goal_dist: Any) -> np.ndarray:
    """ψ ``(M, 4)`` from raw (un-normalised) 24-D σ rows ``(M, 24)`` and ‖d_0‖ per row ``(M,)`` in m.

    Columns (MODEL.md §5.3): 0–1 goal − position, 2–5 boundary distances (unused), 6–21 the 4 nearest
    pedestrians as (Δx, Δy, vx, vy) (padding at 10 m, so it lands in the last c_min bin), 22–23 own velocity.

    * ρ = ‖d‖/‖d_0‖; ``initial_goal_dist`` must be finite and > 0 (ValueError otherwise).
    * c_min = min over the 4 neighbour slots of ‖(Δx, Δy)‖ (centre distance, A39).
    * κ = v·d/(‖v‖‖d‖); 0 if ‖v‖ < 0.1 m/s or the robot is exactly on the goal (‖d‖ = 0).
    """
    x = np.asarray(raw_social_features, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != N_SOCIAL_FEATURES:
        raise ValueError(f"raw_social_features must be (M, {N_SOCIAL_FEATURES}), got shape {x.shape}")
    d0 = _column(initial_goal_dist, "initial_goal_dist")
    if d0.shape[0] != x.shape[0]:
        raise ValueError(f"initial_goal_dist has {d0.shape[0]} rows, features have {x.shape[0]}")
    if not (np.isfinite(d0).all() and (d0 > 0).all()):
        raise ValueError(
            "initial_goal_dist must be finite and > 0 (degenerate episode starting on its goal?)"
        )
    d = x[:, _GOAL]
    dist = np.linalg.norm(d, axis=1)
    peds = x[:, _NEIGHBOURS].reshape(-1, 4, 4)
    cmin = np.hypot(peds[:, :, 0], peds[:, :, 1]).min(axis=1)
    v = x[:, _VELOCITY]
    speed = np.linalg.norm(v, axis=1)
    denom = speed * dist
    ok = denom > 0
    cos = np.divide((v * d).sum(axis=1), denom, out=np.zeros_like(denom), where=ok)
    return descriptor(dist / d0, cmin, speed, cos)


def visitation_histogram(cells: Any, n_cells: int = N_CELLS, weights: Any = None) -> np.ndarray:
    """Visitation probabilities ``(n_cells,)`` (sum 1) of cell ids ``(M,)``, optionally weighted ``(M,)``.

    Raises ValueError for ids outside [0, n_cells), negative or non-finite weights, or zero total mass
    (an empty rollout has no visitation distribution).
    """
    c = np.asarray(cells)
    if c.ndim != 1:
        raise ValueError(f"cells must be 1-D, got shape {c.shape}")
    if c.size and (not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() >= n_cells):
        raise ValueError(f"cell ids must be integers in [0, {n_cells})")
    w = None
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != c.shape:
            raise ValueError(f"weights must have shape {c.shape}, got {w.shape}")
        if not np.isfinite(w).all() or (w < 0).any():
            raise ValueError("weights must be finite and non-negative")
    h = np.bincount(c.astype(np.int64), weights=w, minlength=n_cells).astype(np.float64)
    total = h.sum()
    if not total > 0:
        raise ValueError("visitation histogram of zero total mass (no states)")
    return h / total


def features_histogram(raw_social_features: Any, initial_goal_dist: Any, weights: Any = None) -> np.ndarray:
    """Shortcut: the 750-cell visitation histogram of raw σ rows (descriptor → cell → histogram)."""
    cells = cell_index(descriptor_from_features(raw_social_features, initial_goal_dist))
    return visitation_histogram(cells, N_CELLS, weights)


def squared_error(p_expert: Any, p_policy: Any) -> float:
    """Eq. (10): L_sq = Σ_b (P_E(b) − P_π(b))², in [0, 2] for probability vectors (2: disjoint one-hots)."""
    a = np.asarray(p_expert, dtype=np.float64)
    b = np.asarray(p_policy, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"histograms must be 1-D of equal length, got {a.shape} and {b.shape}")
    return float(np.sum((a - b) ** 2))


def squared_error_unbiased(p_expert: Any, cells: Any, clusters: Any, n_cells: int = N_CELLS) -> float:
    """Eq. (10) without the sampling floor: an estimate of Σ_b (P_E(b) − P_π(b))² whose expectation does not
    grow with the policy's sampling noise (MODEL.md §8.5; labelled deviation, docs/DEVIATIONS.md).

    The plug-in :func:`squared_error` of a histogram of M visited states is biased upwards by Σ_b Var P̂_π(b),
    about (1 − Σ P²)/M_eff for M_eff independent states; states of one episode are strongly correlated, so
    even real expert episodes score far above 0 against the expert histogram. Here the states are grouped in
    ``clusters`` (``(M,)`` labels of independent units: episodes, or the envs of a batch), with counts
    h_g (per cell) and sizes n_g. With D_g = h_g − n_g P_E and D = Σ_g D_g, the plug-in value is
    ‖D‖²/N² (N = Σ n_g); dropping the within-cluster terms,

        L_U = (‖D‖² − Σ_g ‖D_g‖²) / (N² − Σ_g n_g²),

    keeps only products of different, independent clusters, each of expectation ‖P_E − P_π‖² (the exact
    U-statistic for equal-sized clusters; a ratio estimate otherwise). It can be slightly negative when P_π
    is close to P_E. ``p_expert`` ``(n_cells,)`` is taken as fixed. Needs at least two clusters.
    """
    p = np.asarray(p_expert, dtype=np.float64)
    c = np.asarray(cells)
    g = np.asarray(clusters)
    if p.shape != (n_cells,):
        raise ValueError(f"p_expert must be ({n_cells},), got {p.shape}")
    if c.ndim != 1 or g.shape != c.shape:
        raise ValueError(f"cells and clusters must be 1-D of equal length, got {c.shape} and {g.shape}")
    if c.size and (not np.issubdtype(c.dtype, np.integer) or c.min() < 0 or c.max() >= n_cells):
        raise ValueError(f"cell ids must be integers in [0, {n_cells})")
    _, gi = np.unique(g, return_inverse=True)
    n_g = int(gi.max()) + 1 if gi.size else 0
    if n_g < 2:
        raise ValueError(f"squared_error_unbiased needs at least 2 clusters, got {n_g}")
    h = np.bincount(gi * n_cells + c.astype(np.int64), minlength=n_g * n_cells).reshape(n_g, n_cells)
    sizes = h.sum(axis=1).astype(np.float64)
    d = h - sizes[:, None] * p[None, :]
    tot = d.sum(axis=0)
    n = sizes.sum()
    return float((tot @ tot - np.einsum("gc,gc->", d, d)) / (n * n - sizes @ sizes))


class RewardLossMonitor:
    """Normalised reward loss L̃_k = L_sq(k)/L_sq(0) per environment (MODEL.md §8.5, the paper's Fig. 5).

    The first :meth:`update` for an environment name (conventionally ``"goed"`` and ``"te"``) stores its
    L_sq as the baseline L_sq(0) and returns exactly 1.0. Later updates return L_sq(k)/L_sq(0).

    Zero baseline rule: if L_sq(0) = 0 (the policy's histogram equalled the expert's at the first report)
    the ratio is undefined; it is then reported as 1.0 while L_sq(k) stays 0 (0/0 := 1, nothing changed)
    and +inf once L_sq(k) > 0, a warning is issued once, and :meth:`degenerate` says so. The raw L_sq values
    are kept in :attr:`history` either way.
    """

    GOED = "goed"
    TE = "te"

    def __init__(self) -> None:
        self.baselines: dict[str, float] = {}
        self.history: dict[str, list[float]] = {}

    def update(self, env: str, p_expert: Any, p_policy: Any) -> float:
        """Record L_sq for ``env`` from two histograms ``(n_cells,)`` and return L̃ for this report."""
        return self.record(env, squared_error(p_expert, p_policy))

    def record(self, env: str, l_sq: float) -> float:
        """Record an already computed L_sq (≥ 0) for ``env`` and return L̃."""
        l_sq = float(l_sq)
        if not (l_sq >= 0.0 and math.isfinite(l_sq)):
            raise ValueError(f"L_sq must be finite and ≥ 0, got {l_sq}")
        first = env not in self.baselines
        if first:
            self.baselines[env] = l_sq
            if l_sq == 0.0:
                warnings.warn(
                    f"reward loss baseline for {env!r} is 0; L̃ reported as 1 while it stays 0, "
                    "inf afterwards",
                    RuntimeWarning,
                    stacklevel=2,
                )
        self.history.setdefault(env, []).append(l_sq)
        return 1.0 if first else self._ratio(env, l_sq)

    def _ratio(self, env: str, l_sq: float) -> float:
        base = self.baselines[env]
        if base > 0.0:
            return l_sq / base
        return 1.0 if l_sq == 0.0 else math.inf

    def normalised(self, env: str) -> list[float]:
        """L̃_0, L̃_1, … for ``env`` (the curve of Fig. 5)."""
        h = self.history.get(env, [])
        return [1.0] + [self._ratio(env, v) for v in h[1:]] if h else []

    def degenerate(self, env: str) -> bool:
        """True if ``env``'s baseline L_sq(0) was 0 (see the zero-baseline rule)."""
        return self.baselines.get(env) == 0.0

    def state_dict(self) -> dict[str, Any]:
        """Plain-dict state (baselines and raw history), e.g. for a checkpoint's ``extra``."""
        return {"baselines": dict(self.baselines), "history": {k: list(v) for k, v in self.history.items()}}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.baselines = {str(k): float(v) for k, v in state["baselines"].items()}
        self.history = {str(k): [float(x) for x in v] for k, v in state["history"].items()}
