"""Paired ablation table: two policies of one ``idc eval`` run (the same seeded episodes), compared episode by
episode in every cell (condition x scene), with the proxemics metrics of the evaluation.

    .venv/bin/python tools/paired_ablation.py outputs/ablation_rs/eval/episodes.csv --on idc_sran \
        --off idc_sran_nosocial [--resamples 10000] [--seed 0]

Per cell it prints a markdown table:

* completion of each arm and the exact McNemar p of the paired difference;
* the mean of each proxemics metric for each arm and the mean paired difference (on - off) with a 95 %
  bootstrap interval over episodes (scipy.stats.bootstrap, BCa, or percentile where BCa is undefined; seeded): the minimum centre distance to a
  pedestrian and the minimum clearance (centre distance - r_R - r_P) [m], the fraction of the episode spent
  with a pedestrian inside the intimate zone (clearance < 0.5 m) and inside the personal zone (clearance
  < 1.2 m; Hall's boundaries, Fig. 15). The zones are taken on the clearance, not the centre distance:
  a centre distance below r_R + r_P = 0.61 m is a collision, so a centre-distance intimate zone (< 0.5 m)
  could never be entered;
* how many episodes had any intrusion into each zone (min clearance below the boundary), per arm, with the
  exact McNemar p of the paired difference.

Episodes end at a collision, a time-out or the goal, so an arm that collides earlier has shorter episodes; the
time fractions are per episode, whatever its length. Bad input (a missing file or column, a policy not in the
file, no common episodes) is a one-line error and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from idc.report.metrics import mcnemar_exact

#: (column, label) of the compared metrics
METRICS = (("min_distance", "min centre distance [m]"),
           ("min_clearance", "min clearance d - r_R - r_P [m]"),
           ("frac_clear_below_0.5", "time in the intimate zone (clearance < 0.5 m)"),
           ("frac_clear_below_1.2", "time in the personal zone (clearance < 1.2 m)"))
ZONES = ((0.5, "intimate"), (1.2, "personal"))
NEED = {"policy", "condition", "scene", "episode", "outcome", *(m for m, _ in METRICS)}


class InputError(Exception):
    pass


def _pairs(df: pd.DataFrame, on: str, off: str) -> dict[tuple[str, str], pd.DataFrame]:
    cells = {}
    for (cond, scene), g in df.groupby(["condition", "scene"], sort=False):
        a = g[g["policy"] == on].set_index("episode").add_suffix("_on")
        b = g[g["policy"] == off].set_index("episode").add_suffix("_off")
        j = a.join(b, how="inner")
        if len(j):
            cells[(cond, scene)] = j
    if not cells:
        raise InputError(f"no episode was run by both {on} and {off}")
    return cells


def _ci(on: np.ndarray, off: np.ndarray, resamples: int, seed: int) -> tuple[float, float, float]:
    """Mean paired difference and its 95 % bootstrap interval."""
    from scipy import stats

    d = on - off
    if len(d) < 2 or np.ptp(d) <= 1e-12 * max(1.0, float(np.abs(d).max())):  # no spread: no interval
        return float(d.mean()), float(d.mean()), float(d.mean())
    for method in ("BCa", "percentile"):  # BCa is undefined when almost all differences are equal
        ci = stats.bootstrap((d,), np.mean, n_resamples=resamples, confidence_level=0.95, method=method,
                             random_state=np.random.default_rng(seed)).confidence_interval
        if np.isfinite(ci.low) and np.isfinite(ci.high):
            break
    return float(d.mean()), float(ci.low), float(ci.high)


def table(df: pd.DataFrame, on: str, off: str, resamples: int = 10_000, seed: int = 0) -> str:
    lines = [(f"Paired ablation: `{on}` (on) against `{off}` (off), the same episodes in every cell; differences "
             f"are on - off with 95 % bootstrap intervals ({resamples} paired resamples, seed {seed})."), ""]
    for (cond, scene), j in _pairs(df, on, off).items():
        goal_on, goal_off = j["outcome_on"].eq("goal"), j["outcome_off"].eq("goal")
        p = mcnemar_exact(int((goal_on & ~goal_off).sum()), int((~goal_on & goal_off).sum()))
        lines += [f"### {cond} · {scene} ({len(j)} paired episodes)", "",
                  f"| metric | {on} | {off} | difference [95 % CI] or McNemar p |", "|---|---|---|---|",
                  f"| completion | {goal_on.mean():.0%} | {goal_off.mean():.0%} | p = {p:.3g} |"]
        for col, label in METRICS:
            a, b = j[f"{col}_on"].to_numpy(float), j[f"{col}_off"].to_numpy(float)
            ok = np.isfinite(a) & np.isfinite(b)
            mean, lo, hi = _ci(a[ok], b[ok], resamples, seed)
            nd = 2 if col.startswith("min_") else 3
            lines.append(f"| {label} | {a[ok].mean():.{nd}f} | {b[ok].mean():.{nd}f} | "
                         f"{mean:+.{nd}f} [{lo:+.{nd}f}, {hi:+.{nd}f}] |")
        for r, name in ZONES:
            ia, ib = j["min_clearance_on"] < r, j["min_clearance_off"] < r
            p = mcnemar_exact(int((ia & ~ib).sum()), int((~ia & ib).sum()))
            lines.append(f"| episodes with {name}-zone intrusions (clearance < {r} m) | {int(ia.sum())} | {int(ib.sum())} | "
                         f"p = {p:.3g} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episodes", type=Path, help="episodes.csv of an idc eval run with both policies")
    ap.add_argument("--on", required=True, help="the policy with the ablated term")
    ap.add_argument("--off", required=True, help="the policy without it")
    ap.add_argument("--resamples", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        if not args.episodes.is_file():
            raise InputError(f"{args.episodes}: no such file")
        try:
            df = pd.read_csv(args.episodes)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise InputError(f"{args.episodes}: not an episodes table ({str(exc).splitlines()[0]})") from None
        missing = sorted(NEED - set(df.columns))
        if missing:
            raise InputError(f"{args.episodes}: no column {', '.join(missing)}")
        for name in (args.on, args.off):
            if name not in set(df["policy"]):
                raise InputError(f"{args.episodes}: no episodes of policy {name!r} "
                                 f"(it has {', '.join(sorted(set(df['policy'])))})")
        print(table(df, args.on, args.off, args.resamples, args.seed))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
