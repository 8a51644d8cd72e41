"""Held-out check of a learned reward: does R_θ rank real next steps above perturbed ones? (issue 4)

For every GOED step t of a validation pedestrian whose next row t+1 exists (same episode) and whose expert
action a_t = (p_{t+1} − p_t)/Δt_E has a speed of at least ``min_speed``, the *real* next state is the GOED
row σ_{t+1}. Each *perturbation* replaces a_t by a' (rotated by ±45°, ±90°, 180°, or its speed scaled by
0.5 or 1.5) from the same state, so the pedestrian would be at p' = p_{t+1} + Δ with Δ = (a' − a_t)·Δt_E,
moving at a'. Its next features σ' (:func:`shift_next_features`) are σ_{t+1} with

* goal vector g − p' = (g − p_{t+1}) − Δ;
* boundary distances of the axis-aligned walkable box moved by Δ (d₊X − Δx, d₋X + Δx, d₊Y − Δy, d₋Y + Δy,
  clipped at 0), which is exact for the GOED box scenes;
* the neighbours of σ_{t+1} re-expressed relative to p' (Δp − Δ, velocities unchanged) and re-sorted by
  distance, padding slots kept last. This is the one approximation: a pedestrian outside the 4 nearest of
  p_{t+1} cannot enter the 4 nearest of p' (the slots carry only the 4 nearest);
* own velocity a' (σ's velocity is the backward difference, which at t+1 is the action taken at t).
* with a reward of the memory layout (:data:`idc.envs.observation.SOCIAL_MEMORY_LAYOUT`, 26 columns) both
  σ_{t+1} and σ' carry the same previous velocity v_t (the real one at t: the walker's past is not perturbed).

The ranking accuracy is the paired AUC (:func:`paired_auc`): the fraction of (state, perturbation) pairs
with R_θ(σ_{t+1}) > R_θ(σ'), ties counting ½, overall, per perturbation, per kind (rotation / speed) and
balanced (the mean of the two kinds, :func:`kind_aucs`). 0.5 is chance, 1 perfect.

Two scorers that learn nothing set the bar (:data:`HEURISTICS`, :func:`heuristic_scores`), computed on the
same raw σ of the same pairs: ``goal``, the cosine of the own velocity with the goal vector, and
``goal_walk``, that cosine minus |speed − 1.3 m/s| (:data:`WALKING_SPEED`). :func:`compare_aucs` scores a
reward and both heuristics on one set of pairs and gives the reward's margin over the better heuristic,
overall and per kind.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
import torch

from idc.envs.observation import (
    N_NEIGHBOURS,
    PAD_REL_POS,
    SOCIAL_LAYOUT,
    SOCIAL_MEMORY_LAYOUT,
    FeatureLayout,
    normalise_reward_input,
)

__all__ = ["HEURISTICS", "PERTURBATIONS", "WALKING_SPEED", "compare_aucs", "heldout_auc", "heuristic_scores", "kind_aucs", "next_step_pairs", "paired_auc", "perturbation_kind",
           "perturbed_actions", "reward_layout", "score_raw", "shift_next_features"]

#: name -> (rotation [deg], speed factor)
PERTURBATIONS: dict[str, tuple[float, float]] = {
    "rot_p45": (45.0, 1.0), "rot_m45": (-45.0, 1.0), "rot_p90": (90.0, 1.0), "rot_m90": (-90.0, 1.0),
    "rot180": (180.0, 1.0), "speed_x0.5": (0.0, 0.5), "speed_x1.5": (0.0, 1.5),
}
_FEATURES = tuple(f"f{i:02d}" for i in range(24))
#: m/s, the walking pace of the ``goal_walk`` heuristic
WALKING_SPEED = 1.3
#: the no-learning scorers (:func:`heuristic_scores`)
HEURISTICS = ("goal", "goal_walk")


def paired_auc(real, perturbed) -> float:
    """Mean over pairs of 1[real_i > perturbed_ik] + ½·1[real_i = perturbed_ik].

    ``real`` (N,), ``perturbed`` (N, K) (or (N,)). NaN pairs are an error; N·K = 0 gives NaN.
    """
    r = np.asarray(real, dtype=np.float64)
    p = np.asarray(perturbed, dtype=np.float64)
    if p.ndim == 1:
        p = p[:, None]
    if r.ndim != 1 or p.ndim != 2 or p.shape[0] != r.shape[0]:
        raise ValueError(f"real must be (N,) and perturbed (N, K), got {r.shape} and {p.shape}")
    if np.isnan(r).any() or np.isnan(p).any():
        raise ValueError("paired_auc: NaN scores")
    if p.size == 0:
        return float("nan")
    diff = r[:, None] - p
    return float(np.mean((diff > 0) + 0.5 * (diff == 0)))


def perturbed_actions(action, names=tuple(PERTURBATIONS)) -> np.ndarray:
    """(N, 2) actions [m/s] → (N, K, 2) perturbed actions, one per name of :data:`PERTURBATIONS`."""
    a = np.asarray(action, dtype=np.float64)
    out = []
    for name in names:
        deg, scale = PERTURBATIONS[name]
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        out.append(scale * np.stack([c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1]], axis=1))
    return np.stack(out, axis=1)


def shift_next_features(raw_next, delta, new_vel) -> np.ndarray:
    """σ' of a displaced next state (module docstring), raw units.

    Args:
        raw_next: (N, D) raw σ_{t+1} (SOCIAL_LAYOUT order, metres and m/s; D = 24, or 26 with the memory
            columns of SOCIAL_MEMORY_LAYOUT, which are copied unchanged).
        delta: (N, K, 2) displacement Δ = p' − p_{t+1} [m]; new_vel: (N, K, 2) own velocity at p' [m/s].
    Returns:
        (N, K, D) raw σ'.
    """
    x = np.asarray(raw_next, dtype=np.float64)
    d = np.asarray(delta, dtype=np.float64)
    v = np.asarray(new_vel, dtype=np.float64)
    n, k = d.shape[:2]
    out = np.repeat(x[:, None, :], k, axis=1)
    out[..., 0:2] -= d
    bnd = out[..., 2:6]
    bnd[..., 0] -= d[..., 0]
    bnd[..., 1] += d[..., 0]
    bnd[..., 2] -= d[..., 1]
    bnd[..., 3] += d[..., 1]
    np.maximum(bnd, 0.0, out=bnd)
    peds = out[..., 6:22].reshape(n, k, N_NEIGHBOURS, 4)  # view into out
    pad = np.all(np.isclose(peds, [PAD_REL_POS[0], PAD_REL_POS[1], 0.0, 0.0], atol=1e-9), axis=-1)
    peds[..., 0:2] = np.where(pad[..., None], peds[..., 0:2], peds[..., 0:2] - d[:, :, None, :])
    dist = np.where(pad, np.inf, np.hypot(peds[..., 0], peds[..., 1]))
    order = np.argsort(dist, axis=-1, kind="stable")
    out[..., 6:22] = np.take_along_axis(peds, order[..., None], axis=2).reshape(n, k, 16)
    out[..., 22:24] = v
    return out


def reward_layout(net) -> FeatureLayout:
    """The input layout of a reward net: :data:`SOCIAL_MEMORY_LAYOUT` for 26 inputs, else :data:`SOCIAL_LAYOUT`."""
    return SOCIAL_MEMORY_LAYOUT if int(getattr(net, "in_dim", SOCIAL_LAYOUT.dim)) == SOCIAL_MEMORY_LAYOUT.dim \
        else SOCIAL_LAYOUT


def score_raw(net: torch.nn.Module, raw) -> np.ndarray:
    """R_θ of raw reward inputs (..., D) (D = the net's layout width), normalised by that layout; no grad."""
    raw = np.asarray(raw, dtype=np.float64)
    lay = reward_layout(net)
    with torch.no_grad():
        x = normalise_reward_input(raw.reshape(-1, raw.shape[-1]), lay)
        return net(torch.as_tensor(x, dtype=torch.float32)).double().numpy().reshape(raw.shape[:-1])


def next_step_pairs(df: pd.DataFrame, dt: float | Mapping[str, float], min_speed: float = 0.2,
                    names=tuple(PERTURBATIONS), memory: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Real and perturbed next raw features of the GOED rows ``df`` (normally one split).

    ``dt``: the sampling interval [s], one float or per ``scene``. Returns ``real`` (N, 24) and
    ``perturbed`` (N, K, 24) raw σ, one row per step t with a successor row and ‖a_t‖ ≥ ``min_speed``.
    ``memory``: 26 columns (:data:`SOCIAL_MEMORY_LAYOUT`), the real previous velocity v_t appended to both.
    """
    df = df.sort_values(["episode", "step"], kind="stable")
    ep, st = df["episode"].to_numpy(), df["step"].to_numpy()
    has_next = np.r_[(ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1), False]
    a = df[["action_vx", "action_vy"]].to_numpy(np.float64)
    keep = has_next & (np.hypot(a[:, 0], a[:, 1]) >= min_speed)
    rows = np.flatnonzero(keep)
    feats = df[list(_FEATURES)].to_numpy(np.float64)
    if isinstance(dt, Mapping):
        dts = df["scene"].map(lambda s: float(dt[s])).to_numpy(np.float64)
    else:
        dts = np.full(len(df), float(dt))
    real = feats[rows + 1]
    if memory:
        real = np.concatenate([real, feats[rows, 22:24]], axis=1)
    act = a[rows]
    new_a = perturbed_actions(act, names)
    delta = (new_a - act[:, None, :]) * dts[rows, None, None]
    return real, shift_next_features(real, delta, new_a)


def heldout_auc(net: torch.nn.Module, df: pd.DataFrame, dt: float | Mapping[str, float],
                min_speed: float = 0.2, max_rows: int = 0, seed: int = 0) -> dict[str, float]:
    """Paired AUC of ``net`` on the rows ``df``: ``{"auc": overall, "auc/<perturbation>": ..., "pairs": N·K}``.

    ``max_rows`` > 0 evaluates a seeded subset of that many steps (``np.random.default_rng(seed)``).
    """
    names = tuple(PERTURBATIONS)
    real, pert = next_step_pairs(df, dt, min_speed, names, memory=reward_layout(net) is SOCIAL_MEMORY_LAYOUT)
    if max_rows and real.shape[0] > max_rows:
        idx = np.sort(np.random.default_rng(seed).choice(real.shape[0], max_rows, replace=False))
        real, pert = real[idx], pert[idx]
    n, k = pert.shape[:2]
    if n == 0:
        return {"auc": float("nan"), **{f"auc/{m}": float("nan") for m in names},
                **{f"auc/{kd}": float("nan") for kd in ("rotation", "speed", "balanced")}, "pairs": 0}
    r, p = score_raw(net, real), score_raw(net, pert)
    out = {"auc": paired_auc(r, p)}
    out.update({f"auc/{m}": paired_auc(r, p[:, j]) for j, m in enumerate(names)})
    out.update(kind_aucs(r, p, names))
    out["pairs"] = int(n * k)
    return out


def perturbation_kind(name: str) -> str:
    """``"rotation"`` or ``"speed"`` for a :data:`PERTURBATIONS` name (rotations keep the speed, speed
    changes keep the direction)."""
    deg, _scale = PERTURBATIONS[name]
    return "speed" if deg == 0.0 else "rotation"


def kind_aucs(real, perturbed, names=tuple(PERTURBATIONS)) -> dict[str, float]:
    """Paired AUC per perturbation kind and their mean, so that no kind dominates the headline.

    ``real`` (N,), ``perturbed`` (N, K) scores with column j perturbed by ``names[j]``. Returns
    ``auc/rotation`` (all rotation pairs), ``auc/speed`` (all speed pairs) and ``auc/balanced``, the mean of
    the kinds present (the all-pairs ``auc`` weighs the 5 rotations 5:2 against the 2 speed changes).
    """
    p = np.asarray(perturbed, dtype=np.float64)
    kinds = np.array([perturbation_kind(m) for m in names])
    out = {}
    for kind in ("rotation", "speed"):
        cols = np.flatnonzero(kinds == kind)
        out[f"auc/{kind}"] = paired_auc(real, p[:, cols]) if cols.size else float("nan")
    present = [out[f"auc/{kd}"] for kd in ("rotation", "speed") if np.any(kinds == kd)]
    out["auc/balanced"] = float(np.mean(present)) if present else float("nan")
    return out


def heuristic_scores(raw, name: str) -> np.ndarray:
    """A no-learning score of raw σ (..., 24): ``goal`` = cos(own velocity, goal vector) (0 when either is
    zero), ``goal_walk`` = that cosine − |‖v‖ − :data:`WALKING_SPEED`|."""
    x = np.asarray(raw, dtype=np.float64)
    g, v = x[..., 0:2], x[..., 22:24]
    speed, gn = np.hypot(v[..., 0], v[..., 1]), np.hypot(g[..., 0], g[..., 1])
    denom = speed * gn
    cos = np.where(denom > 0, (g * v).sum(-1) / np.where(denom > 0, denom, 1.0), 0.0)
    if name == "goal":
        return cos
    if name == "goal_walk":
        return cos - np.abs(speed - WALKING_SPEED)
    raise ValueError(f"unknown heuristic {name!r}; known: {', '.join(HEURISTICS)}")


def _aucs(r, p, names) -> dict[str, float]:
    out = {"auc": paired_auc(r, p)}
    out.update({f"auc/{m}": paired_auc(r, p[:, j]) for j, m in enumerate(names)})
    out.update(kind_aucs(r, p, names))
    return out


def compare_aucs(net: torch.nn.Module | None, real, perturbed, names=tuple(PERTURBATIONS)) -> dict[str, float]:
    """Paired AUCs of ``net`` (if given) and of the :data:`HEURISTICS` on the same pairs of raw σ.

    ``real`` (N, 24), ``perturbed`` (N, K, 24) from :func:`next_step_pairs`. Keys: ``reward/<key>`` and
    ``<heuristic>/<key>`` for every key of the AUC dict (``auc``, ``auc/<perturbation>``, ``auc/rotation``,
    ``auc/speed``, ``auc/balanced``), ``margin/<key>`` = the reward's AUC minus the better heuristic's
    (with ``net``), and ``pairs``.
    """
    real = np.asarray(real, dtype=np.float64)
    pert = np.asarray(perturbed, dtype=np.float64)
    n, k = pert.shape[:2]
    out: dict[str, float] = {"pairs": int(n * k)}
    if n == 0:
        return out
    scored = {h: (heuristic_scores(real, h), heuristic_scores(pert, h)) for h in HEURISTICS}
    if net is not None:
        width = reward_layout(net).dim
        if real.shape[-1] != width:
            raise ValueError(f"compare_aucs: the reward reads {width} columns, the pairs have {real.shape[-1]} "
                             "(next_step_pairs(memory=...) must match the reward's layout)")
        scored = {"reward": (score_raw(net, real), score_raw(net, pert)), **scored}
    res = {name: _aucs(r, p, names) for name, (r, p) in scored.items()}
    for name, d in res.items():
        out.update({f"{name}/{key}": v for key, v in d.items()})
    if net is not None:
        for key, v in res["reward"].items():
            out[f"margin/{key}"] = v - max(res[h][key] for h in HEURISTICS)
    return out
