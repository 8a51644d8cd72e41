"""Shared fixtures: where the real ETH/UCY data is, and how to run the real CLI in a temp project."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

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


#: environment variables of a caller's MLflow or DVC context that a test project must not inherit
_CONTEXT_VARS = {"MLFLOW_TRACKING_URI", "IDC_PARENT_RUN_ID", "DVC_STAGE", "DVC_ROOT", "IDC_PIPELINE_STAGE",
                 "IDC_PIPELINE_PROFILE", "PYTHONPATH"}


@dataclass
class PipelineRun:
    """A copy of the repository in which ``idc pipeline profile=quick`` (TINY budgets) ran once."""

    root: Path  # the copy: a git repository with one commit, its own mlflow.db and outputs
    env: dict  # the environment the pipeline ran with (the venv first on PATH)
    proc: subprocess.CompletedProcess
    seconds: float  # wall time of the whole `idc pipeline` call


def copy_project(dest: Path) -> Path:
    """The repo's files as a clean clone of this tree would have them (tracked and new, not ignored), with
    the quick profile of conf/profile/quick.yaml cut to :data:`TINY` and params.yaml selecting it."""
    repo = Path(__file__).resolve().parent.parent
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=repo, capture_output=True,
                            check=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        src = repo / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    params = dest / "params.yaml"
    params.write_text(re.sub(r"(?m)^profile: \w+", "profile: quick", params.read_text()))
    quick = dest / "conf/profile/quick.yaml"
    profile = yaml.safe_load(quick.read_text())
    for item in TINY:
        key, _, value = item.partition("=")
        if key != "profile":
            group, _, name = key.partition(".")
            profile.setdefault(group, {})[name] = yaml.safe_load(value)
    quick.write_text("# @package _global_\n" + yaml.safe_dump(profile, sort_keys=False))
    return dest


def project_env(data_source: Path) -> dict:
    bin_dir = Path(sys.executable).parent
    env = {k: v for k, v in os.environ.items() if k not in _CONTEXT_VARS}
    env.update({"PATH": f"{bin_dir}{os.pathsep}{env.get('PATH', '')}", "IDC_DATA_SOURCE": str(data_source),
                "MPLBACKEND": "Agg", "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_NAME": "idc",
                "GIT_AUTHOR_EMAIL": "idc@test", "GIT_COMMITTER_NAME": "idc", "GIT_COMMITTER_EMAIL": "idc@test"})
    return env


def _run_pipeline(root: Path, data_source: Path) -> dict:
    env = project_env(data_source)
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "copy"]):
        subprocess.run(["git", *cmd], cwd=root, env=env, check=True, capture_output=True)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "idc", "pipeline", "profile=quick"], cwd=root, env=env,
                          capture_output=True, text=True, timeout=1800, check=False)
    return {"root": str(root), "seconds": time.perf_counter() - t0, "returncode": proc.returncode,
            "stdout": proc.stdout, "stderr": proc.stderr}


@pytest.fixture(scope="session")
def pipeline_run(tmp_path_factory, data_source, worker_id) -> PipelineRun:
    """One end-to-end ``idc pipeline profile=quick`` (what ``make demo`` runs) on the smallest budgets, in a
    committed copy of the repo, with MLflow on (the copy's mlflow.db). tests/test_tracking_pipeline.py reads
    its MLflow store, tests/test_dvc_pipeline.py runs DVC on a copy of it: one pipeline run for both, also
    when pytest-xdist puts them on two workers (the first to ask runs it, under a file lock; the other waits
    and reads its record). Read only: a test that changes the project works on a copy."""
    import json

    from filelock import FileLock

    shared = tmp_path_factory.getbasetemp()
    if worker_id != "master":
        shared = shared.parent  # the session's folder, shared by its workers
    record = shared / "pipeline_run.json"
    with FileLock(str(shared / "pipeline_run.lock")):
        if record.is_file():
            info = json.loads(record.read_text())
        else:
            root = shared / "pipeline_project"
            root.mkdir()
            info = _run_pipeline(copy_project(root), data_source)
            record.write_text(json.dumps(info))
    assert info["returncode"] == 0, f"idc pipeline failed:\n{info['stdout'][-3000:]}\n{info['stderr'][-3000:]}"
    proc = subprocess.CompletedProcess(["idc", "pipeline"], info["returncode"], info["stdout"], info["stderr"])
    return PipelineRun(Path(info["root"]), project_env(data_source), proc, info["seconds"])


@pytest.fixture(autouse=True)
def _restore_torch_runtime():
    """Training stages set process-wide torch state (flush-denormal, one thread); undo it after each test so
    that hypothesis, which checks that subnormal floats work, and timing-sensitive code see the defaults."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_flush_denormal(False)
    torch.set_num_threads(threads)
