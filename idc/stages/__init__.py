"""Pipeline stages. Each module has one public ``run(cfg) -> StageResult``: orchestration, no algorithms.

A stage reads only its declared inputs and writes only its declared outputs, at paths that depend on the
config alone, so ``dvc.yaml`` can declare them. Each stage writes its resolved config beside its outputs.

Before any work a stage checks that its output folder can be written (:func:`preflight`); it then writes its
files as one unit (:func:`idc.io.stage_output`: a temp sibling folder with a ``manifest.json``, swapped into
place at the end), so a killed run leaves the previous outputs as they were.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class StageResult:
    stage: str
    outputs: dict[str, Path] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    message: str = ""


def preflight(dest: Path, stage: str) -> None:
    """:func:`idc.io.preflight` (writable output folder, else one line naming it), print its line (the folder
    and the free space) to stderr, and remove what killed runs left there (:func:`idc.io.clean_leftovers`)."""
    from rich.console import Console

    from idc import io

    line = io.preflight(dest, stage)
    io.clean_leftovers(dest)
    Console(stderr=True, emoji=False, highlight=False, soft_wrap=True).print(line, markup=False)
