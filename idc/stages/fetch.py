"""``idc data fetch``: copy or download the ETH/UCY files into ``data/raw/eth_ucy/``, checksummed.

The source is ``data.source``: a local directory or an http(s) URL base (``IDC_DATA_SOURCE`` overrides the
default upstream). Every file is verified against the committed manifest ``idc/data/eth_ucy.sha256``; a
mismatch, a missing file or an unreachable source is a one-line error and leaves nothing half-copied. A second
call with the data already in place does nothing.
"""

from __future__ import annotations

from pathlib import Path

from idc.config import Config
from idc.stages import StageResult, preflight


def raw_dir(cfg: Config) -> Path:
    from idc.data.tracks import raw_dir as under

    return under(cfg.paths.data)


def run(cfg: Config) -> StageResult:
    from rich.console import Console
    from rich.markup import escape

    from idc.data.fetch import fetch

    console = Console(stderr=True, emoji=False)
    dest = raw_dir(cfg)
    preflight(dest, "fetch", cfg)
    events: list[str] = []

    def say(msg: str) -> None:
        events.append(msg)
        console.print(f"[dim]{escape(msg)}[/dim]", highlight=False)

    files = fetch(cfg.data.source, dest, progress=say)
    nothing = any("nothing to do" in e for e in events)
    msg = (f"idc data fetch: {len(files)} files in {dest} "
           f"({'already present and verified' if nothing else f'copied from {cfg.data.source} and verified'})")
    return StageResult("fetch", {"data": dest}, {"fetch/files": len(files)}, msg)
