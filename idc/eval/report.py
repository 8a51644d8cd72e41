"""Tables from evaluation rows: ``episodes.csv``, ``summary.csv``, ``table.md`` and ``metrics.json``.

The statistics are :mod:`idc.metrics`: :func:`~idc.metrics.summarise` (Wilson 95% intervals for the outcome
rates, which add up to 1, A41; percentile-bootstrap 95% intervals for the mean of every other metric; the
computation time pooled over all timed decisions) and :func:`~idc.metrics.peak_acceleration_ratio`
(IDC-SRAN over ADM-RL, the paper's 8.3 %, at the common 0.4 s rate, A38). This module only lays them out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from idc import metrics

SCENE_LABELS = {"eth": "scene 1 (eth, L-shaped plaza)", "corridor": "scene 2 (corridor)"}
NOT_SUMMARISED = ("seed", "episode", "n_decisions", "start_x", "start_y", "goal_x", "goal_y")

#: (column, label, unit) of the "every metric" table, in order
METRIC_ROWS: tuple[tuple[str, str, str], ...] = (
    ("time_to_goal", "time to goal (successful runs)", "s"),
    ("duration", "episode duration", "s"),
    ("path_length", "path length", "m"),
    ("acc_mean_log", "mean ‖a‖ at 0.4 s", "m/s²"),
    ("acc_max_log", "max ‖a‖ at 0.4 s", "m/s²"),
    ("acc_mean_native", "mean ‖a‖ at the native step", "m/s²"),
    ("acc_max_native", "max ‖a‖ at the native step", "m/s²"),
    ("jerk_mean_log", "mean jerk at 0.4 s", "m/s³"),
    ("jerk_max_log", "max jerk at 0.4 s", "m/s³"),
    ("jerk_mean_native", "mean jerk at the native step", "m/s³"),
    ("jerk_max_native", "max jerk at the native step", "m/s³"),
    ("min_distance", "min centre distance to a pedestrian", "m"),
    ("min_clearance", "min clearance d − r_R − r_P", "m"),
    ("frac_center_below_0.5", "time fraction, centre distance < 0.5 m", "—"),
    ("frac_center_below_1.2", "time fraction, centre distance < 1.2 m", "—"),
    ("frac_clear_below_0.5", "time fraction, clearance < 0.5 m", "—"),
    ("frac_clear_below_1.2", "time fraction, clearance < 1.2 m", "—"),
    ("energy", "energy proxy Σ abs(τ·θ̇)·Δt (torque-driven only)", "J"),
    ("decision_ms", "computation time per decision, mean", "ms"),
    ("decision_ms_p95", "computation time per decision, p95", "ms"),
    ("decision_cpu_ms", "CPU time per decision, mean", "ms"),
    ("decision_cpu_ms_p95", "CPU time per decision, p95", "ms"),
)
HEADLINE = ("completion_rate", "collision_rate", "timeout_rate", "comp_time_ms_mean", "comp_time_ms_std",
            "time_to_goal_mean", "path_length_mean", "acc_mean_log_mean", "acc_max_log_mean",
            "acc_max_native_mean", "jerk_max_log_mean", "min_distance_mean", "min_clearance_mean",
            "frac_center_below_0.5_mean", "frac_center_below_1.2_mean", "frac_clear_below_0.5_mean",
            "frac_clear_below_1.2_mean", "energy_mean", "decision_ms_p95_mean", "decision_cpu_ms_mean")


def episodes_frame(rows: Sequence[dict], scenes: Sequence[str], policies: Sequence[str]) -> pd.DataFrame:
    """One row per episode, ordered by scene (config order), policy (config order), episode."""
    df = pd.DataFrame(list(rows))
    df["_s"] = df["scene"].map({s: i for i, s in enumerate(scenes)})
    df["_p"] = df["policy"].map({p: i for i, p in enumerate(policies)})
    return df.sort_values(["_s", "_p", "episode"]).drop(columns=["_s", "_p"]).reset_index(drop=True)


def summary_frame(df: pd.DataFrame, scenes: Sequence[str], policies: Sequence[str], seed: int = 0,
                  n_boot: int = 2000) -> pd.DataFrame:
    s = metrics.summarise(df, by=("scene", "policy"), seed=seed, n_boot=n_boot, exclude=NOT_SUMMARISED)
    s["_s"] = s["scene"].map({x: i for i, x in enumerate(scenes)})
    s["_p"] = s["policy"].map({x: i for i, x in enumerate(policies)})
    return s.sort_values(["_s", "_p"]).drop(columns=["_s", "_p"]).reset_index(drop=True)


def peak_ratio(summary: pd.DataFrame, num: str = "idc_sran", den: str = "adm_rl") -> dict[str, float] | None:
    """{scene: ratio of IDC-SRAN's to ADM-RL's run-averaged peak |a| at 0.4 s}, or None without both."""
    if not {num, den} <= set(summary["policy"]):
        return None
    r = metrics.peak_acceleration_ratio(summary, num, den)
    return {str(k): float(v) for k, v in r.items()}


mcnemar_exact = metrics.mcnemar_exact  # the exact binomial test of scipy.stats


def paired_outcomes(df: pd.DataFrame, scenes: Sequence[str], policies: Sequence[str],
                    reference: str | None = None) -> pd.DataFrame:
    """Completion compared episode by episode (same seeds) between ``reference`` (default idc_sran, else
    the first policy) and every other policy: counts of both/only-one/neither reaching the goal and the exact
    McNemar p-value of the difference. This is what the pairing buys: the crowds are identical."""
    ref = reference or ("idc_sran" if "idc_sran" in policies else policies[0])
    rows = []
    for scene in scenes:
        g = df[df["scene"] == scene]
        a = g[g["policy"] == ref].set_index("seed")["outcome"].eq("goal")
        for pol in policies:
            if pol == ref:
                continue
            b = g[g["policy"] == pol].set_index("seed")["outcome"].eq("goal")
            j = pd.concat([a.rename("ref"), b.rename("other")], axis=1, join="inner")
            only_ref = int((j["ref"] & ~j["other"]).sum())
            only_other = int((~j["ref"] & j["other"]).sum())
            rows.append({"scene": scene, "reference": ref, "policy": pol, "pairs": len(j),
                         "both": int((j["ref"] & j["other"]).sum()), "only_reference": only_ref,
                         "only_policy": only_other, "neither": int((~j["ref"] & ~j["other"]).sum()),
                         "mcnemar_p": mcnemar_exact(only_ref, only_other)})
    return pd.DataFrame(rows)


def paired_markdown(paired: pd.DataFrame) -> str:
    if paired.empty:
        return ""
    ref = paired["reference"].iloc[0]
    lines = [f"## Paired completion, {ref} against each policy (same seeds)", "",
             "| scene | policy | pairs | both reach the goal | only " + ref + " | only the policy | neither "
             "| exact McNemar p |", "|---|---|---|---|---|---|---|---|"]
    for _, r in paired.iterrows():
        lines.append(f"| {r['scene']} | {r['policy']} | {r['pairs']} | {r['both']} | {r['only_reference']} | "
                     f"{r['only_policy']} | {r['neither']} | {r['mcnemar_p']:.3g} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------ formatting
def _f(x: float, nd: int = 2) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def _pct(row, name: str) -> str:
    return f"{100 * row[name]:.0f}% [{100 * row[name + '_lo']:.0f}, {100 * row[name + '_hi']:.0f}]"


def _ci(row, col: str, nd: int = 2) -> str:
    m, lo, hi = row.get(f"{col}_mean"), row.get(f"{col}_lo"), row.get(f"{col}_hi")
    if m is None or (isinstance(m, float) and math.isnan(m)):
        return "—"
    return f"{_f(m, nd)} [{_f(lo, nd)}, {_f(hi, nd)}]"


def _reacts(info: dict) -> str:
    if info.get("robot_visible"):
        return ("pedestrians react to the robot, so only the initial crowd is shared between policies and "
                "the comparison is paired on tasks and initial states")
    return "pedestrians do not react to the robot, so the same seed gives the same crowd for every policy"


def table_markdown(summary: pd.DataFrame, info: dict, ratio: dict | None, paired: pd.DataFrame | None = None) -> str:
    """Table 1 per scene, the peak-acceleration ratio, then every metric with its 95% CI."""
    lines = ["# Evaluation", "",
             (f"{info['repeats']} seeded episodes per policy and scene, paired: every policy faces the same "
             f"seeds (same task, same crowd). Crowd: {info['crowd']} ({_reacts(info)}); "
             f"robot task: {info['task']}. Rates with Wilson 95% intervals (they add up to 1); means with "
             f"percentile-bootstrap 95% intervals. Computation time: state assembly plus policy forward pass "
             f"of one robot, one CPU thread, pooled over all timed decisions (mean ± std; p95 is the mean of "
             f"per-episode 95th percentiles; CPU is the thread CPU time of the same calls, which excludes preemption "
             f"on a shared machine)."), ""]
    for scene, g in summary.groupby("scene", sort=False):
        lines += [f"## Table 1 — {SCENE_LABELS.get(scene, scene)}", "",
                  ("| policy | robot | completion | collision | time-out | computation time [ms] | p95 [ms] "
                   "| CPU [ms] |"), "|---|---|---|---|---|---|---|---|"]
        for _, r in g.iterrows():
            robot = info["robots"].get(r["policy"], "")
            lines.append(f"| {r['policy']} | {robot} | {_pct(r, 'completion_rate')} | "
                         f"{_pct(r, 'collision_rate')} | {_pct(r, 'timeout_rate')} | "
                         f"{_f(r['comp_time_ms_mean'], 3)} ± {_f(r['comp_time_ms_std'], 3)} | "
                         f"{_f(r.get('decision_ms_p95_mean', float('nan')), 3)} | "
                         f"{_f(r.get('decision_cpu_ms_mean', float('nan')), 3)} |")
        lines.append("")
    if ratio:
        lines += ["## Peak acceleration, IDC-SRAN / ADM-RL", "",
                  "Run-averaged max |a| at the common 0.4 s rate (paper: 8.3 %).", "",
                  "| scene | ratio |", "|---|---|"]
        lines += [f"| {s} | {100 * v:.1f}% |" for s, v in ratio.items()]
        lines.append("")
    else:
        lines += ["Peak-acceleration ratio IDC-SRAN / ADM-RL: not computed (needs both idc_sran and adm_rl).", ""]
    if paired is not None and not paired.empty:
        lines.append(paired_markdown(paired))
    for scene, g in summary.groupby("scene", sort=False):
        pols = list(g["policy"])
        lines += [f"## Every metric — {SCENE_LABELS.get(scene, scene)}", "",
                  "| metric | unit | " + " | ".join(pols) + " |", "|---|---|" + "---|" * len(pols)]
        for col, label, unit in METRIC_ROWS:
            if f"{col}_mean" not in g.columns:
                continue
            nd = 3 if col.startswith(("frac", "decision")) else 2
            lines.append(f"| {label} | {unit} | " + " | ".join(_ci(r, col, nd) for _, r in g.iterrows()) + " |")
        lines.append("")
    return "\n".join(lines)


def _clean(x):
    if isinstance(x, (float, np.floating)):
        return None if not np.isfinite(x) else float(x)
    return x


def metrics_json(summary: pd.DataFrame, ratio: dict | None) -> dict:
    """``{scene: {policy: {metric: value}}, "peak_acceleration_ratio": {scene: r}}`` for ``dvc metrics``."""
    out: dict = {}
    for _, r in summary.iterrows():
        out.setdefault(r["scene"], {})[r["policy"]] = {
            k: _clean(r[k]) for k in ("n", *HEADLINE) if k in r.index}
    if ratio:
        out["peak_acceleration_ratio"] = {k: _clean(v) for k, v in ratio.items()}
    return out


def mlflow_metrics(summary: pd.DataFrame, ratio: dict | None) -> dict[str, float]:
    """Flat ``eval/<scene>/<policy>/<metric>`` keys (finite values only)."""
    flat = {}
    for _, r in summary.iterrows():
        for k in HEADLINE:
            v = r.get(k)
            if v is not None and np.isfinite(v):
                flat[f"eval/{r['scene']}/{r['policy']}/{k}"] = float(v)
    for s, v in (ratio or {}).items():
        if np.isfinite(v):
            flat[f"eval/{s}/peak_acceleration_ratio"] = float(v)
    return flat
