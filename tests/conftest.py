"""Shared fixtures: where the real ETH/UCY data is, and how to run the real CLI in a temp project."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: the smallest budgets every stage allows: for tests of the orchestration (``idc pipeline``, ``dvc repro``), not
#: of the numbers. ``env.t_max=8``: episodes time out after 8 s instead of the scene's 45-90 s (an untrained
#: policy runs into the time-out), which halves the evaluation stage and the RL stages' final evaluations
TINY = ["profile=quick", "irl.rounds=1", "algo.max_iterations=1", "rl.bc_frames=0", "rl.critic_warmup=0",
        "eval.repeats=1", "eval.batch_size=1", "eval.closeups=1", "eval.figures=false", "eval.gif=false",
        "env.t_max=8"]
DATA_SOURCE = Path(os.environ.get("IDC_DATA_SOURCE", REPO.parent / "shared" / "data" / "eth_ucy")).resolve()


@pytest.fixture(scope="session")
def data_source() -> Path:
    if not (DATA_SOURCE / "README.md").exists():
        pytest.fail(f"ETH/UCY data not found at {DATA_SOURCE}; set IDC_DATA_SOURCE")
    return DATA_SOURCE


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 600):
    """Run ``python -m idc <args>`` as a user would; returns the CompletedProcess."""
    full_env = {**os.environ, "MPLBACKEND": "Agg", **(env or {})}
    full_env.setdefault("IDC_DATA_SOURCE", str(DATA_SOURCE))
    return subprocess.run(
        [sys.executable, "-m", "idc", *args],
        cwd=cwd or REPO,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.fixture
def cli(tmp_path):
    """Run the CLI with outputs in a temp dir and tracking off unless asked."""

    def _run(*args: str, tracking: bool = False, **kw):
        extra = [f"paths.root={tmp_path}"]
        if not tracking:
            extra.append("tracking.enabled=false")
        return run_cli(*args, *extra, **kw)

    _run.root = tmp_path
    return _run


@pytest.fixture(autouse=True)
def _restore_torch_runtime():
    """Training stages set process-wide torch state (flush-denormal, one thread); undo it after each test so
    that hypothesis, which checks that subnormal floats work, and timing-sensitive code see the defaults."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_flush_denormal(False)
    torch.set_num_threads(threads)
