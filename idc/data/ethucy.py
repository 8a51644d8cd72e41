"""Strict reader for the ETH/UCY trajectory files: 4 columns (Social GAN / Trajectron++) or obsmat's 8.

Format (``shared/data/eth_ucy/README.md``): plain ASCII, no header, one observation per line,
``frame_id  pedestrian_id  x  y`` separated by tabs or spaces; ids are integral (written as ``780`` or
``780.0``), x, y in metres. The reader checks everything the README promises and raises
:class:`DataFormatError` with a one-line ``file:line: what is wrong`` message on the first violation.
A file whose first line has 8 fields is read as the original ETH/UCY ``obsmat.txt``
(``frame ped pos_x pos_z pos_y v_x v_z v_y``, rows grouped by pedestrian): x = pos_x, y = pos_y, the rows
ordered by frame; the same checks apply (line numbers are the file's).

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
            non-integral id, frames not sorted, duplicate (frame, ped), a frame off the regular grid, a track
            with a gap or an irregular step, or an empty file. ``FileNotFoundError`` if missing.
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
    width = 8 if counts[0] == 8 else 4  # the 8-column obsmat.txt: frame ped x z y vx vz vy
    bad = np.flatnonzero(counts != width)
    if bad.size:
        i = int(bad[0])
        what = "8 fields (frame, pedestrian, x, z, y, vx, vz, vy) like line 1" if width == 8 else \
            "4 fields (frame, pedestrian, x, y)"
        raise DataFormatError(path, i + 1, f"expected {what}, found {counts[i]}"
                              + (" (blank line)" if counts[i] == 0 else ""))
    field = (1, 2, 3, 4)  # the file's field number of each kept column
    if width == 8:  # keep frame, ped, x, y (obsmat's pos_z, the height, and the velocities are not read)
        tokens = [[t[0], t[1], t[2], t[4]] for t in tokens]
        field = (1, 2, 3, 5)

    flat = [tok for row in tokens for tok in row]
    try:
        values = np.array(flat, dtype=np.float64).reshape(-1, 4)
    except ValueError:
        for k, tok in enumerate(flat):
            try:
                float(tok)
            except ValueError:
                raise DataFormatError(path, k // 4 + 1,
                                      f"field {field[k % 4]} {tok!r} is not a number") from None
        raise  # pragma: no cover - numpy and float() disagree
    nonfinite = ~np.isfinite(values)
    if nonfinite.any():
        i, j = np.argwhere(nonfinite)[0]
        raise DataFormatError(path, i + 1, f"field {field[j]} {tokens[i][j]!r} is not finite")

    ids = values[:, :2]
    nonint = (ids != np.round(ids)) | (np.abs(ids) > _MAX_ID)
    if nonint.any():
        i, j = np.argwhere(nonint)[0]
        what = "frame id" if j == 0 else "pedestrian id"
        raise DataFormatError(path, i + 1, f"{what} {tokens[i][j]!r} is not an integer")
    frame = ids[:, 0].astype(np.int64)
    ped = ids[:, 1].astype(np.int64)

    line = np.arange(1, len(frame) + 1)  # file line of each row
    if width == 8:  # obsmat.txt lists each pedestrian's rows together: order the rows by frame
        perm = np.argsort(frame, kind="stable")
        frame, ped, values, line = frame[perm], ped[perm], values[perm], line[perm]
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
        first, second = sorted((int(order[dup[0]]), int(order[dup[0] + 1])), key=lambda r: line[r])
        raise DataFormatError(path, int(line[second]), f"duplicate (frame {frame[second]}, pedestrian "
                              f"{ped[second]}), first seen on line {line[first]}")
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
        raise DataFormatError(path, int(line[i]), f"irregular frame step: frame {frame[i]} is off the {step}-frame "
                              f"grid starting at frame {frame[0]}")
    wrong = np.flatnonzero(same & (df_s != step))
    if wrong.size:
        a, b = int(order[wrong[0]]), int(order[wrong[0] + 1])
        raise DataFormatError(path, int(max(line[a], line[b])), f"gap in track of pedestrian {ped[b]}: frame "
                              f"{frame[a]} (line {line[a]}) to {frame[b]}, expected a step of {step} frames")

    out = pd.DataFrame({"frame": frame, "ped": ped, "x": values[:, 2], "y": values[:, 3],
                        "t": frame / step * float(dt)})
    out.attrs.update(source=str(path), dt=float(dt), frame_step=step)
    return out


def read_scene(root: str | Path, scene: str, dt: float | None = None) -> pd.DataFrame:
    """Read ``SCENE_FILES[scene]`` under the data folder ``root``; ``dt`` defaults to ``DEFAULT_DT``."""
    if scene not in SCENE_FILES:
        raise ValueError(f"unknown scene {scene!r}; choose one of {', '.join(SCENE_FILES)}")
    return read_trajectories(Path(root) / SCENE_FILES[scene], DEFAULT_DT[scene] if dt is None else dt)
