"""The project's own trained models, shipped in ``models/`` (``paths.models``), so that ``idc eval`` and
``idc rl train`` give real results on a fresh clone before any training.

``models/`` mirrors ``outputs/``: ``models/irl/eth/reward.pt`` stands in for ``outputs/irl/eth/reward.pt`` and
``models/rl/<run>/policy.pt`` for ``outputs/rl/<run>/policy.pt``. A file the user has produced always wins; the
shipped copy is used only when the ``outputs/`` file does not exist, and a one-line notice says so.
``models/MANIFEST.json`` records where each file came from (command, profile, git commit, metrics, sha256); a
shipped file whose sha256 differs from its manifest entry is refused in one line (exit 2) before it is loaded.
"""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console

from idc.io import sha256  # models/MANIFEST.json's hashes (also for tools/ship_models.py, tests)

_err = Console(stderr=True, emoji=False, soft_wrap=True)  # file names print as written, on one line


def fallback(cfg, path: str | Path, what: str) -> Path:
    """``path`` if it exists; else, if ``path`` lies under ``paths.outputs`` and the same relative file exists
    under ``paths.models``, that shipped file (with a notice on stderr); else ``path`` unchanged (the caller
    reports it missing)."""
    p = Path(path)
    if p.is_file():
        return p
    try:
        rel = p.resolve().relative_to(Path(cfg.paths.outputs).resolve())
    except ValueError:
        return p
    shipped = Path(cfg.paths.models) / rel
    if shipped.is_file():
        verify(Path(cfg.paths.models), rel)
        from rich.markup import escape

        _err.print(f"[dim]{escape(f'{what}: {p} not found; using the shipped {shipped}')} (models/MANIFEST.json "
                   f"says where it came from)[/dim]", highlight=False)
        return shipped
    return p




def verify(models: Path, rel: Path) -> None:
    """Refuse the shipped file ``models/rel`` if ``models/MANIFEST.json`` lists it with another sha256 (a file
    damaged or replaced since it was shipped): an :class:`idc.checkpoint.CorruptCheckpointError` (exit 2). A
    file the manifest does not list, or a folder without a manifest, passes."""
    from idc.checkpoint import CorruptCheckpointError

    manifest = models / "MANIFEST.json"
    if not manifest.is_file():
        return
    try:
        entries = json.loads(manifest.read_text())["entries"]
        want = next((e["sha256"] for e in entries if e.get("path") == rel.as_posix()), None)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CorruptCheckpointError(f"{manifest}: unreadable manifest ({type(exc).__name__})") from None
    if want is None:
        return
    got = sha256(models / rel)
    if got != want:
        raise CorruptCheckpointError(
            f"{models / rel}: shipped file differs from {manifest} (sha256 {got[:12]}..., recorded {want[:12]}...); "
            "restore it (git checkout -- models/) or re-export it (tools/ship_models.py --reexport)")
