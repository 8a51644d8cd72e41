"""Tables from evaluation rows: ``episodes.csv``, ``summary.csv``, ``table.md`` and ``metrics.json``.

The statistics are :mod:`idc.report.metrics`: :func:`~idc.report.metrics.summarise` (Wilson 95% intervals for the outcome
rates, which add up to 1, A41; percentile-bootstrap 95% intervals for the mean of every other metric; the
computation time pooled over all timed decisions) and :func:`~idc.report.metrics.peak_acceleration_ratio`
(IDC-SRAN over ADM-RL, the paper's 8.3 %, at the common 0.4 s rate, A38). This module only lays them out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from idc.report import metrics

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


KEYS = ("condition", "scene")  # a cell of the evaluation (idc.eval.conditions)


def _cell_order(df: pd.DataFrame, cells: Sequence[str]) -> pd.Series:
    return (df["condition"] + "/" + df["scene"]).map({c: i for i, c in enumerate(cells)})


def episodes_frame(rows: Sequence[dict], cells: Sequence[str], policies: Sequence[str]) -> pd.DataFrame:
    """One row per episode, ordered by cell ("condition/scene", config order), policy (config order), episode."""
    df = pd.DataFrame(list(rows))
    df["_s"] = _cell_order(df, cells)
    df["_p"] = df["policy"].map({p: i for i, p in enumerate(policies)})
    return df.sort_values(["_s", "_p", "episode"]).drop(columns=["_s", "_p"]).reset_index(drop=True)


def summary_frame(df: pd.DataFrame, cells: Sequence[str], policies: Sequence[str], seed: int = 0,
                  n_boot: int = 2000) -> pd.DataFrame:
    s = metrics.summarise(df, by=(*KEYS, "policy"), seed=seed, n_boot=n_boot, exclude=NOT_SUMMARISED)
    s["_s"] = _cell_order(s, cells)
    s["_p"] = s["policy"].map({x: i for i, x in enumerate(policies)})
    return s.sort_values(["_s", "_p"]).drop(columns=["_s", "_p"]).reset_index(drop=True)


def peak_ratio(summary: pd.DataFrame, num: str = "idc_sran", den: str = "adm_rl") -> dict[str, float] | None:
    """{"condition/scene": ratio of IDC-SRAN's to ADM-RL's run-averaged peak |a| at 0.4 s}, or None."""
    if not {num, den} <= set(summary["policy"]):
        return None
    r = metrics.peak_acceleration_ratio(summary, num, den, keys=KEYS)
    return {f"{k[0]}/{k[1]}": float(v) for k, v in r.items()}


mcnemar_exact = metrics.mcnemar_exact  # the exact binomial test of scipy.stats


def reference_policy(policies: Sequence[str]) -> str:
    """The paired tests' reference: the SF robot when evaluated, else the first policy."""
    return "social_force" if "social_force" in policies else policies[0]


def paired_outcomes(df: pd.DataFrame, cells: Sequence[str], policies: Sequence[str],
                    reference: str | None = None) -> pd.DataFrame:
    """Completion compared episode by episode (same seeds) between ``reference`` (default the SF robot) and
    every other policy in every cell: counts of both/only-one/neither reaching the goal and the exact McNemar
    p-value of the difference."""
    ref = reference or reference_policy(policies)
    rows = []
    for cell in cells:
        cond, scene = cell.split("/", 1)
        g = df[(df["condition"] == cond) & (df["scene"] == scene)]
        a = g[g["policy"] == ref].set_index("episode")["outcome"].eq("goal")
        for pol in policies:
            if pol == ref:
                continue
            b = g[g["policy"] == pol].set_index("episode")["outcome"].eq("goal")
            j = pd.concat([a.rename("ref"), b.rename("other")], axis=1, join="inner")
            only_ref = int((j["ref"] & ~j["other"]).sum())
            only_other = int((~j["ref"] & j["other"]).sum())
            rows.append({"condition": cond, "scene": scene, "reference": ref, "policy": pol, "pairs": len(j),
                         "both": int((j["ref"] & j["other"]).sum()), "only_reference": only_ref,
                         "only_policy": only_other, "neither": int((~j["ref"] & ~j["other"]).sum()),
                         "mcnemar_p": mcnemar_exact(only_ref, only_other)})
    return pd.DataFrame(rows)


def paired_markdown(paired: pd.DataFrame) -> str:
    if paired.empty:
        return ""
    ref = paired["reference"].iloc[0]
    lines = [f"## Paired completion against {ref} (same episodes)", "",
             "| condition | scene | policy | pairs | both reach the goal | only " + ref + " | only the policy | "
             "neither | exact McNemar p |", "|---|---|---|---|---|---|---|---|---|"]
    for _, r in paired.iterrows():
        lines.append(f"| {r['condition']} | {r['scene']} | {r['policy']} | {r['pairs']} | {r['both']} | "
                     f"{r['only_reference']} | {r['only_policy']} | {r['neither']} | {r['mcnemar_p']:.3g} |")
    return "\n".join(lines) + "\n"


def oracle_summary(oracle: pd.DataFrame) -> pd.DataFrame:
    """Per cell: episodes, solved, completion with its Wilson 95% interval, and the unsolved episodes."""
    rows = []
    for (cond, scene), g in oracle.groupby(list(KEYS), sort=False):
        k, n = int(g["oracle_solved"].sum()), len(g)
        lo, hi = metrics.wilson_interval(k, n)
        rows.append({"condition": cond, "scene": scene, "n": n, "solved": k, "completion_rate": k / n,
                     "completion_rate_lo": lo, "completion_rate_hi": hi,
                     "unsolved": " ".join(str(int(e)) for e in g.loc[~g["oracle_solved"], "episode"])})
    return pd.DataFrame(rows)


def relative_to_oracle(df: pd.DataFrame, oracle: pd.DataFrame) -> pd.DataFrame:
    """Per (cell, policy): completion / oracle completion, and the share of the oracle-solved episodes the
    policy completed."""
    if oracle is None or oracle.empty:
        return pd.DataFrame()
    m = df.merge(oracle[[*KEYS, "episode", "oracle_solved"]], on=[*KEYS, "episode"])
    rows = []
    for (cond, scene, pol), g in m.groupby([*KEYS, "policy"], sort=False):
        goal = g["outcome"].eq("goal")
        solved = g["oracle_solved"]
        rows.append({"condition": cond, "scene": scene, "policy": pol,
                     "fraction_of_oracle": goal.mean() / solved.mean() if solved.any() else float("nan"),
                     "on_solved": goal[solved].mean() if solved.any() else float("nan"),
                     "beyond_oracle": int((goal & ~solved).sum())})
    return pd.DataFrame(rows)


def results_markdown(summary: pd.DataFrame, cells: Sequence[str], policies: Sequence[str],
                     oracle_sum: pd.DataFrame | None, rel: pd.DataFrame | None, fair: pd.DataFrame) -> str:
    """The one table: completion (Wilson 95% CI) per policy × (condition, scene), the oracle row, every
    policy's completion as a fraction of the oracle's, and the fair-episode filter counts."""
    head = "| policy | " + " | ".join(c.replace("/", " · ") for c in cells) + " |"
    lines = [head, "|---|" + "---|" * len(cells)]
    idx = summary.set_index([*KEYS, "policy"])
    for pol in policies:
        cols = []
        for c in cells:
            key = (*c.split("/", 1), pol)
            cols.append(_pct(idx.loc[key], "completion_rate") if key in idx.index else "—")
        lines.append(f"| {pol} | " + " | ".join(cols) + " |")
    if oracle_sum is not None and not oracle_sum.empty:
        o = oracle_sum.set_index(list(KEYS))
        cols = [_pct(o.loc[tuple(c.split("/", 1))], "completion_rate") if tuple(c.split("/", 1)) in o.index
                else "n/a (crowd reacts)" for c in cells]
        lines.append("| **oracle** (knows the crowd's future) | " + " | ".join(cols) + " |")
    f = fair.set_index(list(KEYS))
    cols = []
    for c in cells:
        r = f.loc[tuple(c.split("/", 1))]
        cols.append(f"{int(r['candidates']) - int(r['accepted'])} of {int(r['candidates'])} "
                    f"(start {int(r['filtered_start'])}, goal {int(r['filtered_goal'])})")
    lines.append("| candidates filtered as unfair | " + " | ".join(cols) + " |")
    out = "\n".join(lines) + "\n"
    if rel is not None and not rel.empty:
        r = rel.set_index([*KEYS, "policy"])
        ocells = [c for c in cells if tuple(c.split("/", 1)) in set(zip(rel["condition"], rel["scene"]))]
        lines = ["", ("Completion as a fraction of the oracle's (completion / oracle completion; in brackets: the "
                 "share of the oracle-solved episodes the policy completed):"), "",
                 "| policy | " + " | ".join(c.replace("/", " · ") for c in ocells) + " |",
                 "|---|" + "---|" * len(ocells)]
        for pol in policies:
            cols = []
            for c in ocells:
                key = (*c.split("/", 1), pol)
                if key in r.index:
                    x = r.loc[key]
                    cols.append(f"{_f(100 * x['fraction_of_oracle'], 0)}% ({_f(100 * x['on_solved'], 0)}%)")
                else:
                    cols.append("—")
            lines.append(f"| {pol} | " + " | ".join(cols) + " |")
        out += "\n".join(lines) + "\n"
    return out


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


CONDITION_TEXT = {
    "reactive": "social-force pedestrians who see the robot and step aside (only the task and the initial crowd "
                "are shared between policies)",
    "blind": "the same social-force pedestrians ignoring the robot (the same seed gives the same crowd for every "
             "policy and for the oracle)",
    "replay": "recorded ETH/UCY people replaying their tracks in the box fitted to them, with the robot's own "
              "seeded start-goal pairs along and across their main flow",
}


def _label(cell: str) -> str:
    cond, scene = cell.split("/", 1)
    return f"{cond} · {SCENE_LABELS.get(scene, scene)}"


def table_markdown(summary: pd.DataFrame, info: dict, ratio: dict | None, paired: pd.DataFrame | None = None,
                   results: str = "") -> str:
    """The one results table (policy × condition × scene with the oracle row and the filter counts), the
    paired tests against the SF robot, then Table 1, the peak-acceleration ratio and every metric per cell."""
    conds = list(dict.fromkeys(summary["condition"]))
    lines = ["# Evaluation", "",
             (f"{info['repeats']} fair seeded episodes per policy and cell (condition × scene), paired: every "
              f"policy faces the same episodes. Fair: at t = 0 and for the first {info.get('fair_horizon', 1):g} s "
              f"of the crowd's motion nobody is within {info.get('clearance', float('nan')):.2f} m "
              f"(r_R + r_P + margin) of the robot's start or goal; the filtered candidates are counted below. "
              f"Robot task in the simulated scenes: {info['task']}. Rates with Wilson 95% intervals (they add "
              f"up to 1); means with percentile-bootstrap 95% intervals; paired tests are exact McNemar tests."),
             ""]
    lines += [f"* **{c}**: {CONDITION_TEXT.get(c, c)}" for c in conds]
    lines += ["", "## Completion", ""]
    if results:
        lines += [results]
    if paired is not None and not paired.empty:
        lines.append(paired_markdown(paired))
    for (cond, scene), g in summary.groupby(list(KEYS), sort=False):
        lines += [f"## Table 1 — {_label(f'{cond}/{scene}')}", "",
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
                  "| condition · scene | ratio |", "|---|---|"]
        lines += [f"| {c.replace('/', ' · ')} | {100 * v:.1f}% |" for c, v in ratio.items()]
        lines.append("")
    else:
        lines += ["Peak-acceleration ratio IDC-SRAN / ADM-RL: not computed (needs both idc_sran and adm_rl).", ""]
    for (cond, scene), g in summary.groupby(list(KEYS), sort=False):
        pols = list(g["policy"])
        lines += [f"## Every metric — {_label(f'{cond}/{scene}')}", "",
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


def metrics_json(summary: pd.DataFrame, ratio: dict | None, oracle_sum: pd.DataFrame | None = None) -> dict:
    """``{condition: {scene: {policy: {metric: value}, "oracle": {...}}}, "peak_acceleration_ratio": {...}}``
    for ``dvc metrics``."""
    out: dict = {}
    for _, r in summary.iterrows():
        out.setdefault(r["condition"], {}).setdefault(r["scene"], {})[r["policy"]] = {
            k: _clean(r[k]) for k in ("n", *HEADLINE) if k in r.index}
    if oracle_sum is not None:
        for _, r in oracle_sum.iterrows():
            out.setdefault(r["condition"], {}).setdefault(r["scene"], {})["oracle"] = {
                k: _clean(r[k]) for k in ("n", "solved", "completion_rate", "completion_rate_lo", "completion_rate_hi")}
    if ratio:
        out["peak_acceleration_ratio"] = {k: _clean(v) for k, v in ratio.items()}
    return out


def mlflow_metrics(summary: pd.DataFrame, ratio: dict | None, oracle_sum: pd.DataFrame | None = None) -> dict[str, float]:
    """Flat ``eval/<condition>/<scene>/<policy>/<metric>`` keys (finite values only)."""
    flat = {}
    for _, r in summary.iterrows():
        for k in HEADLINE:
            v = r.get(k)
            if v is not None and np.isfinite(v):
                flat[f"eval/{r['condition']}/{r['scene']}/{r['policy']}/{k}"] = float(v)
    if oracle_sum is not None:
        for _, r in oracle_sum.iterrows():
            flat[f"eval/{r['condition']}/{r['scene']}/oracle/completion_rate"] = float(r["completion_rate"])
    for s_, v in (ratio or {}).items():
        if np.isfinite(v):
            flat[f"eval/{s_}/peak_acceleration_ratio"] = float(v)
    return flat
