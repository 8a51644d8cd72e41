"""Print the learning curve of an ``idc rl train`` run, finished or still running.

    .venv/bin/python tools/rl_curves.py outputs/rl/<run> [--every 10]

It reads ``curves.csv`` of a finished run, or the curves kept in ``checkpoint.pt`` of a run in progress (the
trainer writes one every ``algo.checkpoint_every`` iterations; also when a resumed run's checkpoint is newer
than its curves.csv), and prints every ``--every``-th iteration and
the last: frames, training-episode outcomes, the mean R_f term, the evaluated completion / collision and peak
|a|, and log sigma. Bad input (no run folder, no curves, a file of another kind) is a one-line error, exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

COLUMNS = (("iteration", "it", "d"), ("frames", "frames", "d"), ("episodes", "episodes", "d"),
           ("train_completion", "train goal", ".2f"), ("train_collision", "train coll", ".2f"),
           ("r_force", "R_f/step", ".4f"), ("eval_completion", "eval goal", ".2f"),
           ("eval_collision", "eval coll", ".2f"), ("eval_peak_acc", "peak |a|", ".2f"), ("log_std", "log std", ".2f"))


def read_curves(run: Path) -> tuple[list[dict], str]:
    """The curve rows of ``run`` and where they came from."""
    csv, ckpt = run / "curves.csv", run / "checkpoint.pt"
    resumed = csv.is_file() and ckpt.is_file() and ckpt.stat().st_mtime > csv.stat().st_mtime
    if csv.is_file() and not resumed:  # a resumed run's checkpoint is newer than its last curves.csv
        import pandas as pd

        return pd.read_csv(csv).to_dict("records"), str(csv)
    if not ckpt.is_file():
        raise FileNotFoundError(f"{run}: neither curves.csv nor checkpoint.pt (is it an `idc rl train` run?)")
    from idc.algos.rl.trainer import read_checkpoint

    curves = read_checkpoint(ckpt)["curves"]
    return (json.loads(curves) if isinstance(curves, str) else list(curves)), str(ckpt)


def _cell(row: dict, key: str, fmt: str) -> str:
    v = row.get(key)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(int(v), ",") if fmt == "d" else format(float(v), fmt)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the run folder, outputs/rl/<run name>")
    ap.add_argument("--every", type=int, default=10, help="print every N-th iteration (and the last)")
    a = ap.parse_args(argv)
    try:
        if a.every < 1:
            raise ValueError(f"--every must be >= 1, got {a.every}")
        rows, src = read_curves(a.run)
    except Exception as exc:  # noqa: BLE001 (one line, whatever failed)
        print(f"error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)
        return 2
    if not rows:
        print(f"error: {src}: no iterations recorded yet", file=sys.stderr)
        return 2
    print(f"# {src}: {len(rows)} iterations")
    print(" | ".join(label for _, label, _ in COLUMNS))
    for r in rows:
        if int(r["iteration"]) % a.every == 0 or r is rows[-1]:
            print(" | ".join(_cell(r, k, f) for k, _, f in COLUMNS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
