"""Episode metrics and their summaries (MODEL.md §11.1, A38–A41).

Per episode, from logged arrays (SI units): path length, time to goal, accelerations and jerk at the
common log period Δt_log = 0.4 s and at the native step (A38), distances and clearances to the nearest
pedestrians with proxemic time fractions on both (A39), an energy proxy, and decision timing.
:func:`episode_metrics` flattens them into one row; :func:`summarise` turns a DataFrame of rows into
Table 1 (rates with Wilson CIs summing to 1, A41; computation time) plus a bootstrap CI on the mean of
every other metric. The statistics are scipy.stats' (``binomtest(...).proportion_ci(method="wilson")``,
``bootstrap(method="percentile")``, the exact binomial test for McNemar); randomness only through a seeded
Generator.

Conventions:

* A metric that does not apply (no torques for ADM-RL, no time to goal for a failed run, no pedestrian
  ever observed) is NaN, and summaries ignore NaNs.
* Time fractions weight each sample by the interval that follows it (zero-order hold), so a log over
  [0, 10] s sampled every 0.02 s with a pedestrian within 1.2 m on [2, 5) s gives exactly 0.3.
* "Within" a threshold is strict: d < threshold.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence
from statistics import NormalDist

import numpy as np
import pandas as pd

from idc.envs.task import Outcome

__all__ = [
    "OUTCOMES",
    "accelerations",
    "bootstrap_mean_ci",
    "decision_time_stats",
    "energy_proxy",
    "episode_metrics",
    "jerk",
    "mcnemar_exact",
    "min_clearance",
    "min_distance",
    "outcome_rates",
    "path_length",
    "peak_acceleration_ratio",
    "resample",
    "summarise",
    "time_fraction_within",
    "time_to_goal",
    "wilson_interval",
]

OUTCOMES = tuple(o.label for o in Outcome.finished())  # ("goal", "collision", "timeout")
_RATE_NAMES = {"goal": "completion_rate", "collision": "collision_rate", "timeout": "timeout_rate"}


def _stat(x: np.ndarray, fn) -> float:
    return float(fn(x)) if np.size(x) else float("nan")


# ------------------------------------------------------------------------------------------ kinematics


def path_length(pos) -> float:
    """Σ_k ‖p_{k+1} − p_k‖ in m; pos (T, 2)."""
    dp = np.diff(np.asarray(pos, dtype=float), axis=0)
    return float(np.hypot(dp[:, 0], dp[:, 1]).sum())


def time_to_goal(t, outcome: str, pos=None, goal=None, eps: float = 0.3) -> float:
    """Time (s) from the first log sample to reaching the goal; NaN unless ``outcome == "goal"``.

    With ``pos`` (T, 2) and ``goal`` (2,), the first sample with ‖p − p_g‖ ≤ eps (Eq. 23) marks the
    arrival; otherwise the last sample does (the env ends the episode on arrival).
    """
    t = np.asarray(t, dtype=float)
    if outcome != "goal" or t.size == 0:
        return float("nan")
    k = t.size - 1
    if pos is not None and goal is not None:
        d = np.hypot(*(np.asarray(pos, float) - np.asarray(goal, float)).T)
        hits = np.flatnonzero(d <= eps)
        if hits.size:
            k = int(hits[0])
    return float(t[k] - t[0])


def resample(x, dt_native: float, dt_log: float | None) -> np.ndarray:
    """Sample a uniformly logged series x (T, ...) every ``dt_log`` seconds, starting at its first sample.

    When dt_log/dt_native is an integer this is exact subsampling ``x[::m]``; otherwise it interpolates
    linearly. ``dt_log=None`` (or equal to dt_native) returns x unchanged.
    """
    x = np.asarray(x, dtype=float)
    if dt_log is None or np.isclose(dt_log, dt_native):
        return x
    if dt_log < dt_native:
        raise ValueError(f"dt_log={dt_log} is finer than the native step {dt_native}")
    ratio = dt_log / dt_native
    m = round(ratio)
    if np.isclose(ratio, m, rtol=0, atol=1e-9):
        return x[::m]
    t_nat = np.arange(x.shape[0]) * dt_native
    grid = np.arange(0.0, t_nat[-1] + 1e-9 * dt_native, dt_log)
    flat = x.reshape(x.shape[0], -1)
    out = np.stack([np.interp(grid, t_nat, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((grid.size,) + x.shape[1:])


def _diff_rate(v: np.ndarray, dt: float) -> np.ndarray:
    return np.diff(v, axis=0) / dt


def accelerations(vel, dt_native: float, dt_log: float | None = 0.4) -> np.ndarray:
    """Acceleration magnitudes ‖a_k‖ (m/s²) with a_k = (v_{k+1} − v_k)/Δt (MODEL.md §11.1, A38).

    vel (T, 2) sampled every ``dt_native`` s is first resampled every ``dt_log`` s (the common 0.4 s rate
    of the cross-method comparison); ``dt_log=None`` gives the native series. Returns (T' − 1,).
    """
    dt = dt_native if dt_log is None else dt_log
    a = _diff_rate(resample(vel, dt_native, dt_log), dt)
    return np.hypot(a[:, 0], a[:, 1])


def jerk(vel, dt_native: float, dt_log: float | None = 0.4) -> np.ndarray:
    """Jerk magnitudes ‖(a_{k+1} − a_k)/Δt‖ (m/s³) on the same resampled grid as :func:`accelerations`."""
    dt = dt_native if dt_log is None else dt_log
    j = _diff_rate(_diff_rate(resample(vel, dt_native, dt_log), dt), dt)
    return np.hypot(j[:, 0], j[:, 1])


# ------------------------------------------------------------------------------------------ proxemics


def min_distance(dist) -> float:
    """Minimum centre distance (m) over time and the K logged pedestrians; dist (T,) or (T, K).

    Non-finite entries (absent pedestrians) are ignored; NaN if none is finite.
    """
    d = np.asarray(dist, dtype=float)
    d = d[np.isfinite(d)]
    return _stat(d, np.min)


def min_clearance(dist, r_robot: float = 0.36, r_ped: float = 0.25) -> float:
    """Minimum clearance c = d − r_R − r_P (m) (MODEL.md §11.1, A39); ≤ 0 means contact."""
    return min_distance(dist) - r_robot - r_ped


def time_fraction_within(dist, threshold: float, t=None) -> float:
    """Fraction of the episode's duration with some pedestrian strictly closer than ``threshold``.

    dist: (T,) or (T, K) distances (centre distances, or clearances for the clearance-based variant);
    NaN/inf entries count as absent. With ``t`` (T,), sample k is weighted by t_{k+1} − t_k (the last
    sample carries no duration); without it, every sample weighs the same.
    """
    d = np.asarray(dist, dtype=float)
    if d.ndim == 2:
        d = np.where(np.isfinite(d), d, np.inf).min(axis=1, initial=np.inf)
    within = np.isfinite(d) & (d < threshold)
    if within.size == 0:
        return float("nan")
    if t is None:
        return float(within.mean())
    dt = np.diff(np.asarray(t, dtype=float))
    total = dt.sum()
    if total <= 0:
        return float("nan")
    return float((within[:-1] * dt).sum() / total)


# ------------------------------------------------------------------------------------------ effort, timing


def energy_proxy(torques, wheel_speeds, dt) -> float:
    """Σ_k Σ_i |τ_{k,i} θ̇_{k,i}| Δt_k in J (no regeneration credit); torques, wheel_speeds (T, 4) in
    N·m and rad/s; dt a scalar step (s) or (T,) per-sample durations."""
    p = np.abs(np.asarray(torques, float) * np.asarray(wheel_speeds, float)).sum(axis=1)
    return float((p * np.broadcast_to(np.asarray(dt, float), p.shape)).sum())


def decision_time_stats(times_s) -> dict[str, float]:
    """Per-decision wall-clock times (s) → {decision_ms mean, decision_ms_std (ddof 1), decision_ms_p95,
    n_decisions}, in ms (Table 1's computation time, MODEL.md §11.1)."""
    x = np.asarray(times_s, dtype=float).ravel() * 1e3
    n = x.size
    return {
        "decision_ms": _stat(x, np.mean),
        "decision_ms_std": float(np.std(x, ddof=1)) if n > 1 else (0.0 if n == 1 else float("nan")),
        "decision_ms_p95": _stat(x, lambda v: np.percentile(v, 95)),
        "n_decisions": float(n),
    }


# ------------------------------------------------------------------------------------------ one episode


def episode_metrics(
    *,
    t,
    pos,
    vel,
    outcome: str,
    goal=None,
    torques=None,
    wheel_speeds=None,
    ped_dist=None,
    decision_times=None,
    dt_log: float = 0.4,
    r_robot: float = 0.36,
    r_ped: float = 0.25,
    goal_eps: float = 0.3,
    thresholds: Sequence[float] = (0.5, 1.2),
) -> dict[str, float | str]:
    """One flat row of metrics for one episode.

    Args:
        t: (T,) sample times (s), uniformly spaced (the native step is taken as their median spacing).
        pos, vel: (T, 2) robot position (m) and velocity (m/s), world frame.
        outcome: "goal" | "collision" | "timeout".
        goal: (2,) goal position, to time the first arrival within ``goal_eps``.
        torques, wheel_speeds: (T, 4) wheel torques (N·m) and spin rates (rad/s), IDC-SRAN only.
        ped_dist: (T, K) centre distances to the K nearest pedestrians (m); non-finite = absent.
        decision_times: (N,) wall-clock seconds per decision (state assembly + policy forward).

    Returns keys: outcome, duration, path_length, time_to_goal, acc_{mean,max}_{log,native},
    jerk_{mean,max}_{log,native}, min_distance, min_clearance, frac_center_below_<th>,
    frac_clear_below_<th>, energy, decision_ms, decision_ms_std, decision_ms_p95, n_decisions.
    """
    if outcome not in OUTCOMES:
        raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else float("nan")
    row: dict[str, float | str] = {
        "outcome": outcome,
        "duration": float(t[-1] - t[0]) if t.size else float("nan"),
        "path_length": path_length(pos),
        "time_to_goal": time_to_goal(t, outcome, pos, goal, goal_eps),
    }
    for tag, dl in (("log", dt_log), ("native", None)):
        ok = t.size > 1
        acc = accelerations(vel, dt, dl) if ok else np.empty(0)
        jk = jerk(vel, dt, dl) if ok else np.empty(0)
        row[f"acc_mean_{tag}"] = _stat(acc, np.mean)
        row[f"acc_max_{tag}"] = _stat(acc, np.max)
        row[f"jerk_mean_{tag}"] = _stat(jk, np.mean)
        row[f"jerk_max_{tag}"] = _stat(jk, np.max)
    nan = float("nan")
    d = None if ped_dist is None else np.asarray(ped_dist, dtype=float)
    row["min_distance"] = nan if d is None else min_distance(d)
    row["min_clearance"] = nan if d is None else min_clearance(d, r_robot, r_ped)
    for th in thresholds:
        row[f"frac_center_below_{th:g}"] = nan if d is None else time_fraction_within(d, th, t)
    for th in thresholds:
        c = None if d is None else d - r_robot - r_ped
        row[f"frac_clear_below_{th:g}"] = nan if c is None else time_fraction_within(c, th, t)
    have_energy = torques is not None and wheel_speeds is not None
    row["energy"] = energy_proxy(torques, wheel_speeds, dt) if have_energy else nan
    row.update(decision_time_stats([] if decision_times is None else decision_times))
    return row


# ------------------------------------------------------------------------------------------ summaries


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k/n; (nan, nan) when n = 0.

    ``scipy.stats.binomtest(k, n).proportion_ci(confidence, method="wilson")`` at the confidence level of
    ``z`` (two-sided, 0.95 for z = 1.96)."""
    if n <= 0:
        return float("nan"), float("nan")
    from scipy import stats

    conf = 2.0 * NormalDist().cdf(z) - 1.0
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=conf, method="wilson")
    return float(max(0.0, ci.low)), float(min(1.0, ci.high))


def bootstrap_mean_ci(
    x, rng: np.random.Generator, n_boot: int = 2000, alpha: float = 0.05
) -> tuple[float, float, float]:
    """(mean, lo, hi): the sample mean and its percentile-bootstrap (1 − alpha) CI; NaNs are dropped.

    ``scipy.stats.bootstrap(..., method="percentile")`` drawing from ``rng``, so deterministic for a given
    Generator state. Empty input gives NaNs; one value (or all equal) gives a zero-width CI.
    """
    x = np.asarray(x, dtype=float).ravel()
    x = x[~np.isnan(x)]
    n = x.size
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(x.mean())
    if n == 1 or np.all(x == x[0]):
        return mean, mean, mean
    from scipy import stats

    res = stats.bootstrap((x,), np.mean, n_resamples=int(n_boot), confidence_level=1.0 - alpha,
                          method="percentile", vectorized=True, random_state=rng)
    return mean, float(res.confidence_interval.low), float(res.confidence_interval.high)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for b and c discordant pairs: the exact binomial test of
    min(b, c) successes in b + c trials at p = ½ (``scipy.stats.binomtest``); 1 without discordant pairs."""
    n = int(b) + int(c)
    if n == 0:
        return 1.0
    from scipy import stats

    return float(stats.binomtest(min(int(b), int(c)), n, 0.5).pvalue)


def outcome_rates(outcomes: Iterable[str], z: float = 1.96) -> dict[str, float]:
    """Completion, collision and time-out rates (summing to 1, A41) with Wilson CIs.

    Returns {n, completion_rate, completion_rate_lo, completion_rate_hi, collision_rate, …, timeout_rate…}.
    """
    o = list(outcomes)
    bad = sorted({x for x in o if x not in OUTCOMES})
    if bad:
        raise ValueError(f"unknown outcome(s) {bad}; expected {OUTCOMES}")
    n = len(o)
    out: dict[str, float] = {"n": float(n)}
    for key, name in _RATE_NAMES.items():
        k = sum(1 for x in o if x == key)
        lo, hi = wilson_interval(k, n, z)
        out[name] = k / n if n else float("nan")
        out[f"{name}_lo"], out[f"{name}_hi"] = lo, hi
    return out


def _pooled_time(g: pd.DataFrame) -> tuple[float, float]:
    """Mean and std (ms) over all decisions of a group, pooled from per-episode mean/std/count."""
    cols = {"decision_ms", "decision_ms_std", "n_decisions"}
    if not cols <= set(g.columns):
        return float("nan"), float("nan")
    h = g[list(cols)].dropna()
    h = h[h["n_decisions"] > 0]
    n, m, s = h["n_decisions"].to_numpy(), h["decision_ms"].to_numpy(), h["decision_ms_std"].to_numpy()
    N = n.sum()
    if N == 0:
        return float("nan"), float("nan")
    M = float((n * m).sum() / N)
    if N < 2:
        return M, float("nan")
    var = (((n - 1) * s**2).sum() + (n * (m - M) ** 2).sum()) / (N - 1)
    return M, float(np.sqrt(var))


def summarise(
    df: pd.DataFrame,
    by: Sequence[str] = ("policy", "scene"),
    seed: int = 0,
    n_boot: int = 2000,
    alpha: float = 0.05,
    exclude: Sequence[str] = ("seed", "episode", "n_decisions"),
) -> pd.DataFrame:
    """Table 1 plus every other metric, one row per group of ``by`` (MODEL.md §11.1).

    Columns: the ``by`` keys; n; completion/collision/timeout_rate with ``_lo``/``_hi`` Wilson CIs at
    z = Φ⁻¹(1 − alpha/2) (1.95996 for alpha = 0.05);
    comp_time_ms_mean and comp_time_ms_std pooled over all decisions (Table 1's "mean ± std"); then for
    every other numeric column c: ``c_mean``, ``c_lo``, ``c_hi`` (mean over episodes with a percentile
    bootstrap CI, NaN episodes ignored: e.g. time_to_goal averages successful runs only).

    The bootstrap for (group, column) uses its own Generator seeded from (seed, crc32 of the names), so
    the result is deterministic and does not change when other columns or groups are added.
    """
    by = list(by)
    if "outcome" not in df.columns:
        raise KeyError("summarise needs an 'outcome' column")
    skip = set(by) | set(exclude) | {"outcome"}
    metrics = [
        c for c in df.columns
        if c not in skip and pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])
    ]  # fmt: skip
    z = NormalDist().inv_cdf(1 - alpha / 2)  # 1.96 for alpha = 0.05
    groups = df.groupby(by, sort=True, dropna=False) if by else [((), df)]
    rows = []
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        row: dict[str, object] = dict(zip(by, key))
        row.update(outcome_rates(g["outcome"], z=z))
        row["comp_time_ms_mean"], row["comp_time_ms_std"] = _pooled_time(g)
        gname = "|".join(map(str, key))
        for c in metrics:
            rng = np.random.default_rng([seed, zlib.crc32(f"{gname}|{c}".encode())])
            row[f"{c}_mean"], row[f"{c}_lo"], row[f"{c}_hi"] = bootstrap_mean_ci(g[c], rng, n_boot, alpha)
        rows.append(row)
    return pd.DataFrame(rows)


def peak_acceleration_ratio(
    summary: pd.DataFrame,
    num: str = "idc_sran",
    den: str = "adm_rl",
    column: str = "acc_max_log_mean",
    policy_col: str = "policy",
    keys: Sequence[str] = ("scene",),
) -> pd.Series:
    """Ratio of the run-averaged peak |a| of policy ``num`` to that of ``den`` (paper: ≈ 0.083, A38).

    ``summary`` is the output of :func:`summarise`. Returns a Series named ``peak_acceleration_ratio``
    indexed by those of ``keys`` present in ``summary`` (e.g. scene), or by the single label "all".
    """
    keys = [k for k in keys if k in summary.columns]
    a = summary[summary[policy_col] == num]
    b = summary[summary[policy_col] == den]
    if a.empty or b.empty:
        raise KeyError(f"summary lacks policy {num!r} or {den!r}; has {sorted(summary[policy_col].unique())}")
    if not keys:
        if len(a) != 1 or len(b) != 1:
            raise ValueError("several rows per policy but no group key to pair them on")
        ratio = a[column].iloc[0] / b[column].iloc[0]
        return pd.Series([ratio], index=["all"], name="peak_acceleration_ratio")
    m = a[keys + [column]].merge(b[keys + [column]], on=keys, suffixes=("_num", "_den"))
    r = (m[f"{column}_num"] / m[f"{column}_den"]).to_numpy()
    index = pd.MultiIndex.from_frame(m[keys]) if len(keys) > 1 else pd.Index(m[keys[0]])
    return pd.Series(r, index=index, name="peak_acceleration_ratio")
