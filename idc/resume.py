"""What every stage's ``--resume`` checks, and the one way it refuses (docs/RESUME.md).

A resume checkpoint records the config it was made with and the SHA-256 of every input file the run read
(:func:`input_record` of each stage's ``inputs(cfg)``: the reward of ``idc rl train``, the GOED and
the data files of ``idc irl train``, a warm-start policy). :func:`check` compares both with the resuming run's and raises one
:class:`ResumeRefusedError` line (exit 2, like a bad config value) that names each changed key or file with its
``old -> new`` value (files by a 12-digit hash prefix), whichever stage resumes.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from idc.errors import ConfigError

#: how many changes a refusal lists before ``...``
SHOWN = 6


class ResumeRefusedError(ConfigError):
    """``--resume`` with another config or other input files than the checkpoint's (exit 2)."""


def input_record(files: Mapping[str, str | Path | None]) -> dict[str, dict[str, str]]:
    """``{label: {"path": ..., "sha256": ...}}`` of the input files a run reads (``None`` entries, inputs this
    config does not read, are left out; a file that does not exist is recorded as ``absent``)."""
    from idc.io import sha256

    out: dict[str, dict[str, str]] = {}
    for label, path in files.items():
        if path is None:
            continue
        p = Path(path)
        out[label] = {"path": str(p), "sha256": sha256(p) if p.is_file() else "absent"}
    return out


def changed_inputs(saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """``label path old -> new`` of every input whose file (hash) or path differs between two
    :func:`input_record` dicts; an input only one of them reads counts as changed."""
    out = []
    for label in sorted(set(saved) | set(now)):
        a, b = saved.get(label) or {}, now.get(label) or {}
        old, new = str(a.get("sha256", "absent")), str(b.get("sha256", "absent"))
        if old != new or a.get("path") != b.get("path"):
            where = b.get("path") or a.get("path")
            moved = f" (was {a.get('path')})" if a.get("path") and b.get("path") and a["path"] != b["path"] else ""
            out.append(f"{label} {where}{moved} {old[:12]} -> {new[:12]}")
    return out


def _shown(items: list[str]) -> str:
    return ", ".join(items[:SHOWN]) + (", ..." if len(items) > SHOWN else "")


def check(ckpt: Path, *, config_changes: list[str] = (), input_changes: list[str] = (), may_change: str) -> None:
    """Refuse (one :class:`ResumeRefusedError` line naming ``ckpt``) when anything changed: ``config_changes``
    are ``key old -> new`` strings (:func:`describe_keys`), ``input_changes`` those of :func:`changed_inputs`.
    ``may_change`` says what a resume may change, for the hint."""
    parts = []
    if config_changes:
        parts.append(f"a changed config ({_shown(list(config_changes))})")
    if input_changes:
        parts.append(f"changed input files ({_shown(list(input_changes))})")
    if parts:
        raise ResumeRefusedError(f"{ckpt}: resume refuses {' and '.join(parts)}; resume may change only "
                                 f"{may_change} (docs/RESUME.md lists them); drop --resume to start afresh")


def describe_keys(keys: list[str], saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """``key old -> new`` for each dotted key of two nested config dicts."""
    from idc.config import flatten

    a, b = flatten(dict(saved)), flatten(dict(now))
    return [f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in keys]


def data_files(cfg, scenes) -> dict[str, Path]:
    """``{"data <scene>": file}``: the fetched ETH/UCY file of each scene in ``scenes`` (unknown names skipped)."""
    from idc.data.ethucy import SCENE_FILES
    from idc.data.tracks import raw_dir

    return {f"data {s}": raw_dir(cfg.paths.data) / SCENE_FILES[s] for s in dict.fromkeys(scenes)
            if s in SCENE_FILES}
