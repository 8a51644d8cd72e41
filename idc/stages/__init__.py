"""Pipeline stages. Each module has one public ``run(cfg) -> StageResult``: orchestration, no algorithms.

A stage reads only its declared inputs and writes only its declared outputs, at paths that depend on the
config alone, so ``dvc.yaml`` can declare them. Each stage writes its resolved config beside its outputs.

Before any work a stage checks that its output folder can be written and that the disk can hold what it will
write (:func:`preflight`, :func:`idc.stages.budget.output_bytes`); it then writes its files as one unit
(:func:`idc.io.stage_output`: a temp sibling folder with a ``manifest.json``, swapped into place at the end),
so a killed run leaves the previous outputs as they were.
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


def preflight(dest: Path, stage: str, cfg=None) -> None:
    """:func:`idc.io.preflight` (writable output folder with room for :func:`idc.stages.budget.output_bytes` of ``cfg``, else one
    line naming it), print its line (the folder, the free space and the estimate) to stderr, and remove what
    killed runs left there (:func:`idc.io.clean_leftovers`)."""
    from rich.console import Console

    from idc import io
    from idc.stages.budget import output_bytes

    need = output_bytes(stage, cfg) if cfg is not None else 0
    line = io.preflight(dest, stage, need=need)
    io.clean_leftovers(dest)
    Console(stderr=True, emoji=False, highlight=False, soft_wrap=True).print(line, markup=False)
