"""The project's own trained models, shipped in ``models/`` (``paths.models``), so that ``idc eval`` and
``idc rl train`` give real results on a fresh clone before any training.

``models/`` mirrors ``outputs/``: ``models/irl/eth/reward.pt`` stands in for ``outputs/irl/eth/reward.pt`` and
``models/rl/<run>/policy.pt`` for ``outputs/rl/<run>/policy.pt``. A file the user has produced always wins; the
shipped copy is used only when the ``outputs/`` file does not exist, and a one-line notice says so.
``models/MANIFEST.json`` records where each file came from (command, profile, git commit, metrics, sha256).
"""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from idc.io import sha256  # noqa: F401 - models/MANIFEST.json's hashes (tools/ship_models.py, tests)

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
        from rich.markup import escape

        _err.print(f"[dim]{escape(f'{what}: {p} not found; using the shipped {shipped}')} (models/MANIFEST.json "
                   f"says where it came from)[/dim]", highlight=False)
        return shipped
    return p


