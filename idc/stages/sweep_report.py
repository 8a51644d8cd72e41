"""The aggregates, curves and paired table of ``idc rl sweep`` (:mod:`idc.stages.sweep`) over its arms and seeds.

Every interval is rliable's 95 % stratified-bootstrap percentile interval of the interquartile mean (IQM) over
the seeds of an arm (:mod:`idc.report.aggregate`), with ``sweep.bootstrap_reps`` resamples seeded with
``sweep.bootstrap_seed``. Each call reseeds, so an arm's numbers do not depend on the other arms or the order
they are computed in.

* :func:`arm_aggregates` — per arm: mean and standard deviation over the seeds (as before arms existed), and
  the IQM with its CI of the final completion, the best completion and the final TAR (metrics.json);
* :func:`align` and :func:`curves_iqm` — the evaluated rows (finite ``tar``) of the seeds' ``curves.csv``,
  aligned on their iterations (the common prefix when seeds stopped at different iterations), and the IQM
  and CI at every evaluated frame count (``curves_iqm.csv``: arm, frames, metric, iqm, lo, hi); the x axis
  is the frames of the arm's first seed (every seed of an arm collects ``algo.frames_per_batch`` per
  iteration);
* :func:`figures` — Figs. 8-9 for the sweep: TAR and evaluation completion against frames, one line per arm
  (the IQM) with its CI band;
* :func:`paired_table` / :func:`paired_markdown` — from the episodes of the sweep's one ``idc eval``: per cell
  (condition, scene) and arm, the IQM of the seeds' completion rates with its CI; with exactly two arms, the
  paired comparison of their episodes, paired by (seed index, episode) and pooled over the seeds, with the
  exact McNemar p (:func:`idc.report.metrics.mcnemar_exact`) on completion. The seeds' policies face the same
  episodes, so the pooled pairs of one episode index are not independent draws of the episode; they are
  of the training seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from idc.errors import IdcError
from idc.report import aggregate
from idc.report.metrics import mcnemar_exact

#: summary.csv columns aggregated by IQM and CI over an arm's seeds
IQM_COLUMNS = ("final_completion", "best_completion", "final_tar")
#: ... and by mean and standard deviation
MEAN_COLUMNS = (*IQM_COLUMNS, "final_collision", "final_timeout", "wall_time_s", "task_wall_s")
#: (curves.csv column, figure file, y label) of Figs. 8-9
CURVES = (("tar", "fig8_reward.png", "evaluation return (TAR)"),
          ("eval_completion", "fig9_completion.png", "evaluation completion rate"))


def policy_name(arm: str, seed: int) -> str:
    """The name of the policy of (arm, seed) in the sweep's evaluation, e.g. ``force_on-s2``."""
    return f"{arm}-s{seed}"


def _finite(values) -> np.ndarray:
    v = pd.to_numeric(pd.Series(values), errors="coerce").to_numpy(float)
    return v[np.isfinite(v)]


def arm_aggregates(df: pd.DataFrame, reps: int, seed: int) -> dict[str, dict]:
    """{arm: aggregates} of summary.csv's rows (columns ``arm``, ``seed``, ``run`` and :data:`MEAN_COLUMNS`).
    Seeds without a value (no evaluation) are left out of that column's aggregate; ``<col>_n`` counts the
    rest. Keys: ``<col>_mean``, ``<col>_std`` (null below 2 values), ``<col>_iqm``, ``<col>_ci_lo``,
    ``<col>_ci_hi`` (null without values)."""
    out: dict[str, dict] = {}
    for arm, g in df.groupby("arm", sort=False):
        a: dict = {"seeds": [int(s) for s in g["seed"]], "runs": list(g["run"])}
        for col in MEAN_COLUMNS:
            v = _finite(g[col])
            a[f"{col}_mean"] = float(v.mean()) if len(v) else None
            a[f"{col}_std"] = float(v.std(ddof=1)) if len(v) > 1 else None
        for col in IQM_COLUMNS:
            v = _finite(g[col])
            a[f"{col}_n"] = len(v)
            iqm, lo, hi = aggregate.iqm_ci(v, reps, seed) if len(v) else (None, None, None)
            a.update({f"{col}_iqm": iqm, f"{col}_ci_lo": lo, f"{col}_ci_hi": hi})
        out[str(arm)] = a
    return out


# --------------------------------------------------------------------------------------------- curves
@dataclass
class ArmCurves:
    """The evaluated points of an arm's seeds, aligned: ``values[metric]`` has shape (seeds, points)."""

    iterations: np.ndarray
    frames: np.ndarray
    values: dict[str, np.ndarray]
    last: list[int]  # each seed's last iteration
    evaluated: list[int]  # each seed's number of evaluated iterations

    @property
    def truncated(self) -> bool:
        """Whether some seed has evaluated points beyond the common prefix."""
        return len(set(self.evaluated)) > 1


def align(arm: str, curves: dict[int, pd.DataFrame]) -> ArmCurves:
    """Align the evaluated rows of ``curves`` ({seed: curves.csv}) on their iterations: the common prefix of
    the seeds' evaluated iterations, which must be the same iterations (one config, one ``algo.eval_every``)."""
    rows = {}
    for s, df in curves.items():
        ok = pd.to_numeric(df["tar"], errors="coerce").notna() & pd.to_numeric(
            df["eval_completion"], errors="coerce").notna()
        rows[s] = df[ok].reset_index(drop=True)
    n = min(len(r) for r in rows.values())
    first = next(iter(rows.values()))
    its = first["iteration"].to_numpy(int)[:n]
    for s, r in rows.items():
        if not np.array_equal(r["iteration"].to_numpy(int)[:n], its):
            raise IdcError(f"sweep arm {arm}: seed {s} was evaluated at other iterations than seed "
                           f"{next(iter(rows))} (curves.csv); their curves cannot be aligned")
    values = {m: np.stack([r[m].to_numpy(float)[:n] for r in rows.values()]) for m, _, _ in CURVES}
    last = [int(df["iteration"].iloc[-1]) if len(df) else 0 for df in curves.values()]
    return ArmCurves(its, first["frames"].to_numpy(float)[:n], values, last, [len(r) for r in rows.values()])


def curves_iqm(aligned: dict[str, ArmCurves], reps: int, seed: int) -> pd.DataFrame:
    """curves_iqm.csv: one row per (arm, metric, evaluated frame count): the IQM over seeds and its CI."""
    parts = []
    for arm, c in aligned.items():
        if not len(c.frames):
            continue
        for metric, _, _ in CURVES:
            iqm, lo, hi = aggregate.curve_iqm_ci(c.values[metric], reps, seed)
            parts.append(pd.DataFrame({"arm": arm, "frames": c.frames.astype(int), "metric": metric,
                                       "iqm": iqm, "lo": lo, "hi": hi}))
    cols = ["arm", "frames", "metric", "iqm", "lo", "hi"]
    return pd.concat(parts, ignore_index=True)[cols] if parts else pd.DataFrame(columns=cols)


def _title(aligned: dict[str, ArmCurves], reps: int) -> str:
    n = sorted({c.values["tar"].shape[0] for c in aligned.values()})
    head = (f"IQM over {'/'.join(map(str, n))} seeds per arm, 95% stratified-bootstrap CI "
            f"(rliable, {reps} resamples)")
    notes = []
    for arm, c in aligned.items():
        if not len(c.frames):
            notes.append(f"{arm}: no evaluated iteration")
        elif c.truncated:
            notes.append(f"{arm}: seeds stopped at iterations {', '.join(map(str, c.last))}; "
                         f"common prefix to iteration {int(c.iterations[-1])}")
    return "\n".join([head, *notes])


def figures(dest: Path, table: pd.DataFrame, aligned: dict[str, ArmCurves], reps: int) -> dict[str, Path]:
    """fig8_reward.png and fig9_completion.png from :func:`curves_iqm`'s table."""
    from idc.report.plots import band_figure

    out = {}
    for metric, fname, ylabel in CURVES:
        series = {}
        for arm in aligned:
            t = table[(table["arm"] == arm) & (table["metric"] == metric)]
            if len(t):
                series[arm] = tuple(t[k].to_numpy(float) for k in ("frames", "iqm", "lo", "hi"))
        ylim = (-0.02, 1.02) if metric == "eval_completion" else None
        out[fname.removesuffix(".png")] = band_figure(dest / fname, series, "frames", ylabel,
                                                      _title(aligned, reps), ylim)
    return out


# --------------------------------------------------------------------------------------------- paired eval
def _goal(g: pd.DataFrame, name: str) -> pd.Series:
    return g[g["policy"] == name].set_index("episode")["outcome"].eq("goal")


def paired_table(episodes: pd.DataFrame, arms: list[str], seeds: list[int], reps: int, seed: int) -> pd.DataFrame:
    """paired.csv: one row per cell (condition, scene) of the sweep's evaluation (its episodes.csv). Per arm:
    ``<arm>_completion_iqm``, ``<arm>_ci_lo``, ``<arm>_ci_hi`` over the seeds' completion rates and
    ``<arm>_episodes``; with two arms a and b: ``pairs`` (episodes of both at the same seed index),
    ``both``, ``only_<a>``, ``only_<b>``, ``neither`` (reaching the goal) and ``mcnemar_p``."""
    rows = []
    for (cond, scene), g in episodes.groupby(["condition", "scene"], sort=False):
        row: dict = {"condition": cond, "scene": scene}
        for arm in arms:
            rates = [_goal(g, policy_name(arm, s)) for s in seeds]
            if any(len(r) == 0 for r in rates):
                raise IdcError(f"sweep evaluation, {cond}/{scene}: no episodes of arm {arm}'s policies "
                               f"{[policy_name(arm, s) for s, r in zip(seeds, rates) if not len(r)]}")
            iqm, lo, hi = aggregate.iqm_ci([float(r.mean()) for r in rates], reps, seed)
            row.update({f"{arm}_completion_iqm": iqm, f"{arm}_ci_lo": lo, f"{arm}_ci_hi": hi,
                        f"{arm}_episodes": int(sum(len(r) for r in rates))})
        if len(arms) == 2:
            a, b = arms
            j = pd.concat([pd.concat([_goal(g, policy_name(a, s)).rename("a"),
                                      _goal(g, policy_name(b, s)).rename("b")], axis=1, join="inner")
                           for s in seeds], ignore_index=True)
            only_a, only_b = int((j["a"] & ~j["b"]).sum()), int((~j["a"] & j["b"]).sum())
            row.update({"pairs": len(j), "both": int((j["a"] & j["b"]).sum()), f"only_{a}": only_a,
                        f"only_{b}": only_b, "neither": int((~j["a"] & ~j["b"]).sum()),
                        "mcnemar_p": mcnemar_exact(only_a, only_b)})
        rows.append(row)
    return pd.DataFrame(rows)


def _pct(x) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.0%}"


def paired_markdown(paired: pd.DataFrame, arms: list[str], seeds: list[int], reps: int) -> str:
    """paired.md: :func:`paired_table` as a markdown table with a header saying how it was computed."""
    two = len(arms) == 2
    lines = ["## Paired evaluation of the sweep's policies", "",
             (f"Every policy `<arm>-s<seed>` (seeds {', '.join(map(str, seeds))}) ran the same seeded episodes "
              f"(`eval/`). Completion per arm: the IQM of the seeds' completion rates with its 95 % "
              f"stratified-bootstrap CI (rliable, {reps} resamples)."
              + (f" Paired: the episodes of {arms[0]} and {arms[1]} at the same seed index, pooled over the "
                 f"seeds; exact McNemar p on reaching the goal." if two else "")), ""]
    head = ["condition", "scene", *arms]
    if two:
        head += ["pairs", "both", f"only {arms[0]}", f"only {arms[1]}", "neither", "exact McNemar p"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in paired.iterrows():
        cells = [str(r["condition"]), str(r["scene"])]
        cells += [f"{_pct(r[f'{a}_completion_iqm'])} [{_pct(r[f'{a}_ci_lo'])}, {_pct(r[f'{a}_ci_hi'])}]"
                  for a in arms]
        if two:
            cells += [str(int(r[k])) for k in ("pairs", "both", f"only_{arms[0]}", f"only_{arms[1]}", "neither")]
            cells.append(f"{r['mcnemar_p']:.3g}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
