"""Recorded tracks from the fetched, checksummed ETH/UCY copy (the data layer's one entry point for them)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from idc.errors import IdcError

__all__ = ["load_tracks", "raw_dir"]


def raw_dir(data: str | Path) -> Path:
    """Where ``idc data fetch`` puts the ETH/UCY copy under the data folder ``data`` (``paths.data``)."""
    return Path(data) / "raw" / "eth_ucy"


def load_tracks(raw: str | Path, scene: str, dt: Mapping[str, float]) -> pd.DataFrame:
    """The tracks of ``scene`` (``frame, ped, x, y, t``) from the fetched data folder ``raw``, sampled at
    ``dt[scene]`` seconds per frame step.

    The file is checked against the manifest first: an unknown scene, or a file missing or altered in
    ``raw``, is an :class:`idc.errors.IdcError` (one line, telling to run ``idc data fetch``).
    """
    from idc.data.ethucy import SCENE_FILES, read_trajectories
    from idc.data.fetch import FetchError, verify

    raw = Path(raw)
    rel = SCENE_FILES.get(scene)
    if rel is None:
        raise IdcError(f"unknown data scene '{scene}' (known: {', '.join(SCENE_FILES)})")
    try:
        verify(raw, only={rel})
    except FetchError as exc:
        raise IdcError(f"{exc} — run `idc data fetch` first") from None
    return read_trajectories(raw / rel, dt[scene])
