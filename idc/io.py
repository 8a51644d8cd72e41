"""Atomic file writes: write to a temporary file in the same directory, then ``os.replace``.

A crash or a bad input never leaves a half-written table, figure or checkpoint behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; outputs are ordinary files
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_csv(path: str | Path, df) -> Path:
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)
    return Path(path)


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    return Path(path)


#: what marks a figure as a measurement of time rather than a result: it differs between two runs of the same
#: config, so it stays out of the stage's content files (metrics.json, curves.csv, model files) and goes to the
#: run record / timings sidecar instead (docs/PIPELINE.md, "content-stable outputs")
TIMING_MARKERS = ("seconds", "wall", "fps", "time_rl", "time_sample", "time_reward", "time_bc", "decision_ms",
                  "decision_cpu_ms", "comp_time")


def is_timing(name: str) -> bool:
    return any(m in name for m in TIMING_MARKERS)


def split_timings(d: dict) -> tuple[dict, dict]:
    """``(the entries that are not timings, the timings)`` of a flat dict (:func:`is_timing` on the keys)."""
    return ({k: v for k, v in d.items() if not is_timing(k)}, {k: v for k, v in d.items() if is_timing(k)})
