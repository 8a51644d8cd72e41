"""Pipeline stages. Each module has one public ``run(cfg) -> StageResult``: orchestration, no algorithms.

A stage reads only its declared inputs and writes only its declared outputs, at paths that depend on the
config alone, so ``dvc.yaml`` can declare them. Each stage writes its resolved config beside its outputs.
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
