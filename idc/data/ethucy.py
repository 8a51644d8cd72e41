"""Strict reader for the ETH/UCY trajectory files: the 4-column Social GAN / Trajectron++ format and the
8-column ETH ``obsmat.txt`` format.

Format (``shared/data/eth_ucy/README.md``): plain ASCII, no header, one observation per line,
``frame_id  pedestrian_id  x  y`` separated by tabs or spaces; ids are integral (written as ``780`` or
``780.0``), x, y in metres. The 8-column format (``shared/data/eth_ucy_original/README.md``) is
``frame  pedestrian_id  pos_x  pos_z  pos_y  v_x  v_z  v_y``; x = pos_x, y = pos_y are read, the velocity
columns are not (velocities are differences of positions everywhere in idc). The first line fixes the
width; every line must have it. The reader checks everything the README promises and raises
:class:`DataFormatError` with a one-line ``file:line: what is wrong`` message on the first violation.

Sampling interval: one frame step (10 video frames) is 0.4 s for zara01/zara02 (25 fps UCY video) but
10/6 × 0.4 s ≈ 0.667 s for eth (the file interpolates the 2.5 Hz ETH annotation, sampled every 6 frames,
onto every 10th frame; README "Sampling interval"). The benchmark community reads eth at 0.4 s; idc uses
the physical 0.667 s by default (:data:`DEFAULT_DT`); the stage passes ``dt`` from the config.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from idc.errors import IdcError

ETH_DT = 0.4 * 10 / 6  # s per 10-frame step in eth/biwi_eth*.txt (≈ 0.6667)
ZARA_DT = 0.4  # s per 10-frame step in the zara files

#: scene name → file path relative to the data folder (``shared/data/eth_ucy`` or its fetched copy).
SCENE_FILES: Mapping[str, str] = {
    "eth": "eth/biwi_eth.txt",
    "eth_train": "eth/train/biwi_eth_train.txt",
    "eth_val": "eth/val/biwi_eth_val.txt",
    "zara01": "zara01/crowds_zara01.txt",
    "zara01_train": "zara01/train/crowds_zara01_train.txt",
    "zara01_val": "zara01/val/crowds_zara01_val.txt",
    "zara02": "zara02/crowds_zara02.txt",
    "zara02_train": "zara02/train/crowds_zara02_train.txt",
    "zara02_val": "zara02/val/crowds_zara02_val.txt",
}

#: scene name → default seconds per frame step (see module docstring for eth).
DEFAULT_DT: Mapping[str, float] = {name: (ETH_DT if name.startswith("eth") else ZARA_DT)
                                   for name in SCENE_FILES}

COLUMNS = ("frame", "ped", "x", "y", "t")

#: Physical bounds of a recorded pedestrian (checked by :func:`read_trajectories`, README "Data"): every
#: coordinate within ±COORD_MAX m of the origin and every speed between two consecutive samples of a track at
#: most SPEED_MAX m/s. The shipped files reach 20.7 m and 6.5 m/s (eth read at 0.4 s per step; 3.9 m/s at its
#: physical 0.667 s), so both leave a wide margin; a value past them is a corrupt or mis-scaled file
#: (pixels, millimetres, a wrong ``dt``) that would make every distance, speed and score meaningless.
COORD_MAX = 1.0e4
SPEED_MAX = 15.0
_MAX_ID = 2.0**53  # integral floats beyond this cannot be checked exactly


class DataFormatError(IdcError, ValueError):
    """A trajectory file violates the format; ``str(e)`` is one line ``file:line: reason``."""

    def __init__(self, path: str | Path, line: int, reason: str):
        self.path, self.line, self.reason = Path(path), int(line), reason
        super().__init__(f"{Path(path).name}:{line}: {reason}".replace("\n", " "))


def read_trajectories(path: str | Path, dt: float) -> pd.DataFrame:
    """Read and validate one 4-column trajectory file.

    Args:
        path: the text file.
        dt: seconds per frame step (the common frame difference, 10 frames in these files), > 0.
    Returns:
        DataFrame in file order (sorted by frame, then as written) with columns ``frame`` (int64),
        ``ped`` (int64), ``x``, ``y`` (float64, m) and ``t`` (float64, s) where
        ``t = frame / frame_step * dt`` — time since video frame 0, so a train/val split file and its full
        file agree on t. ``df.attrs`` holds ``source``, ``dt`` and ``frame_step`` (frames per step).
    Raises:
        DataFormatError: on the first problem: wrong column count, non-numeric or non-finite field,
            non-integral id, a coordinate beyond ±:data:`COORD_MAX` m, frames not sorted, duplicate (frame,
            ped), a frame off the regular grid, a track with a gap or an irregular step, a step faster than
            :data:`SPEED_MAX` m/s, or an empty file. ``FileNotFoundError`` if missing.
    """
    path = Path(path)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    raw = path.read_bytes()
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as e:
        raise DataFormatError(path, raw.count(b"\n", 0, e.start) + 1, "non-ASCII byte") from None
    lines = text.splitlines()
    if not lines or not text.strip():
        raise DataFormatError(path, 1, "file is empty (no data rows)")

    tokens = [ln.split() for ln in lines]
    counts = np.fromiter((len(t) for t in tokens), dtype=np.int64, count=len(tokens))
    width = int(counts[0]) if counts[0] in (4, 8) else 4
    bad = np.flatnonzero(counts != width)
    if bad.size:
        i = int(bad[0])
        what = "4 fields (frame, pedestrian, x, y)" if width == 4 else \
            "8 fields (frame, pedestrian, pos_x, pos_z, pos_y, v_x, v_z, v_y) like the first line"
        raise DataFormatError(path, i + 1, f"expected {what}, found {counts[i]}"
                              + (" (blank line)" if counts[i] == 0 else ""))

    flat = [tok for row in tokens for tok in row]
    try:
        values = np.array(flat, dtype=np.float64).reshape(-1, width)
    except ValueError:
        for k, tok in enumerate(flat):
            try:
                float(tok)
            except ValueError:
                raise DataFormatError(path, k // width + 1,
                                      f"field {k % width + 1} {tok!r} is not a number") from None
        raise  # pragma: no cover - numpy and float() disagree
    nonfinite = ~np.isfinite(values)
    if nonfinite.any():
        i, j = np.argwhere(nonfinite)[0]
        raise DataFormatError(path, i + 1, f"field {j + 1} {tokens[i][j]!r} is not finite")
    if width == 8:  # ETH obsmat: frame, ped, pos_x, pos_z, pos_y, v_x, v_z, v_y (z is height, unused)
        values = values[:, [0, 1, 2, 4]]
        tokens = [[t[0], t[1], t[2], t[4]] for t in tokens]
    far = np.abs(values[:, 2:4]) > COORD_MAX
    if far.any():
        i, j = np.argwhere(far)[0]
        raise DataFormatError(path, i + 1, f"{'xy'[j]} = {tokens[i][j + 2]} m is beyond the physical bound "
                              f"|{'xy'[j]}| <= {COORD_MAX:g} m")

    ids = values[:, :2]
    nonint = (ids != np.round(ids)) | (np.abs(ids) > _MAX_ID)
    if nonint.any():
        i, j = np.argwhere(nonint)[0]
        what = "frame id" if j == 0 else "pedestrian id"
        raise DataFormatError(path, i + 1, f"{what} {tokens[i][j]!r} is not an integer")
    frame = ids[:, 0].astype(np.int64)
    ped = ids[:, 1].astype(np.int64)
    if width == 8:
        return _regular_grid(path, frame, ped, values[:, 2], values[:, 3], float(dt))

    back = np.flatnonzero(np.diff(frame) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise DataFormatError(path, i + 1, f"frames not sorted: frame {frame[i]} after frame {frame[i - 1]}")

    # order by (ped, frame); stable, so within a ped the file order (= frame order) is kept
    order = np.lexsort((frame, ped))
    f_s, p_s = frame[order], ped[order]
    same = p_s[1:] == p_s[:-1]
    df_s = np.diff(f_s)
    dup = np.flatnonzero(same & (df_s == 0))
    if dup.size:
        first, second = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
        raise DataFormatError(path, second + 1, f"duplicate (frame {frame[second]}, pedestrian "
                              f"{ped[second]}), first seen on line {first + 1}")
    steps = df_s[same]
    if steps.size:
        vals, cnt = np.unique(steps, return_counts=True)
        step = int(vals[np.argmax(cnt)])  # the most common within-track step (ties: the smaller)
    else:  # no pedestrian has two rows: fall back to the spacing of distinct frames
        distinct = np.diff(np.unique(frame))
        if distinct.size == 0:
            raise DataFormatError(path, 1, "cannot determine the frame step: a single frame and no track "
                                  "with two rows")
        vals, cnt = np.unique(distinct, return_counts=True)
        step = int(vals[np.argmax(cnt)])

    off = np.flatnonzero((frame - frame[0]) % step != 0)
    if off.size:
        i = int(off[0])
        raise DataFormatError(path, i + 1, f"irregular frame step: frame {frame[i]} is off the {step}-frame "
                              f"grid starting at frame {frame[0]}")
    wrong = np.flatnonzero(same & (df_s != step))
    if wrong.size:
        a, b = int(order[wrong[0]]), int(order[wrong[0] + 1])
        b_line = max(a, b)
        raise DataFormatError(path, b_line + 1, f"gap in track of pedestrian {ped[b]}: frame {frame[a]} "
                              f"(line {a + 1}) to {frame[b]}, expected a step of {step} frames")

    _check_speeds(path, order, same, frame, ped, values[:, 2], values[:, 3], step, float(dt))
    out = pd.DataFrame({"frame": frame, "ped": ped, "x": values[:, 2], "y": values[:, 3],
                        "t": frame / step * float(dt)})
    out.attrs.update(source=str(path), dt=float(dt), frame_step=step)
    return out


def _check_speeds(path: Path, order, same, frame, ped, x, y, step: int, dt: float) -> None:
    """DataFormatError at the first sample (in file order) reached faster than :data:`SPEED_MAX` m/s from the
    previous sample of its track; ``order`` sorts the rows by (ped, frame), ``same`` marks the sorted pairs
    of one track, the time between samples is their frame difference / ``step`` x ``dt``."""
    a, b = order[:-1][same], order[1:][same]
    if a.size == 0:
        return
    dist = np.hypot(x[b] - x[a], y[b] - y[a])
    secs = (frame[b] - frame[a]) / step * dt
    with np.errstate(over="ignore"):  # a huge distance over a tiny dt is inf m/s, refused below
        speed = dist / secs
    fast = np.flatnonzero(speed > SPEED_MAX)
    if fast.size:
        k = fast[np.argmin(np.maximum(a[fast], b[fast]))]
        i, j = int(a[k]), int(b[k])
        raise DataFormatError(path, max(i, j) + 1, f"pedestrian {ped[j]} moves {dist[k]:.3g} m in "
                              f"{secs[k]:.3g} s from line {min(i, j) + 1}: "
                              f"{speed[k]:.3g} m/s is beyond the physical bound {SPEED_MAX:g} m/s "
                              f"(check the file's units and dt = {dt:g} s per frame step)")


def read_scene(root: str | Path, scene: str, dt: float | None = None) -> pd.DataFrame:
    """Read ``SCENE_FILES[scene]`` under the data folder ``root``; ``dt`` defaults to ``DEFAULT_DT``."""
    if scene not in SCENE_FILES:
        raise ValueError(f"unknown scene {scene!r}; choose one of {', '.join(SCENE_FILES)}")
    return read_trajectories(Path(root) / SCENE_FILES[scene], DEFAULT_DT[scene] if dt is None else dt)


def _regular_grid(path: Path, frame, ped, x, y, dt: float) -> pd.DataFrame:
    """An 8-column file on the 4-column files' terms: rows in any order (ordered here by frame), every
    track contiguous with one common frame step, but tracks may sit on different phases of that step (ETH
    ``obsmat.txt``: samples every 6 frames, starting at any frame). Each track is linearly interpolated onto
    the common grid ``min frame + k·step`` within its own time span (a track shorter than one step keeps
    its first sample), so the replay and GOED code see one regular recording."""
    order = np.lexsort((frame, ped))
    f_s, p_s = frame[order], ped[order]
    same = p_s[1:] == p_s[:-1]
    df_s = np.diff(f_s)
    dup = np.flatnonzero(same & (df_s == 0))
    if dup.size:
        first, second = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
        raise DataFormatError(path, second + 1, f"duplicate (frame {frame[second]}, pedestrian "
                              f"{ped[second]}), first seen on line {first + 1}")
    steps = df_s[same]
    if steps.size == 0:
        raise DataFormatError(path, 1, "cannot determine the frame step: no track with two rows")
    vals, cnt = np.unique(steps, return_counts=True)
    step = int(vals[np.argmax(cnt)])
    wrong = np.flatnonzero(same & (df_s != step))
    if wrong.size:
        a, b = int(order[wrong[0]]), int(order[wrong[0] + 1])
        raise DataFormatError(path, max(a, b) + 1, f"gap in track of pedestrian {ped[b]}: frame {frame[a]} "
                              f"(line {a + 1}) to {frame[b]}, expected a step of {step} frames")
    _check_speeds(path, order, same, frame, ped, x, y, step, dt)
    f0 = int(frame.min())
    xs, ys = x[order], y[order]
    starts = np.r_[0, np.flatnonzero(~same) + 1]
    ends = np.r_[starts[1:], order.size]
    parts = []
    for a, b in zip(starts, ends):
        fr = f_s[a:b]
        grid = f0 + step * np.arange(-(-(fr[0] - f0) // step), (fr[-1] - f0) // step + 1)
        if grid.size == 0:
            grid = fr[:1]
        parts.append(pd.DataFrame({"frame": grid.astype(np.int64), "ped": p_s[a],
                                   "x": np.interp(grid, fr, xs[a:b]), "y": np.interp(grid, fr, ys[a:b])}))
    out = pd.concat(parts, ignore_index=True)
    out = out[(out["frame"] - f0) % step == 0].sort_values(["frame", "ped"], kind="stable")
    out = out.reset_index(drop=True)
    out["t"] = out["frame"] / step * dt
    out.attrs.update(source=str(path), dt=dt, frame_step=step)
    return out
