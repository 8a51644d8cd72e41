"""Shared fixtures: where the real ETH/UCY data is, and how to run the real CLI in a temp project."""

from __future__ import annotations

import contextlib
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


def one_error_line(err: str) -> str:
    """The one ``error:`` line a failed command printed last on stderr (no traceback, nothing after it)."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], err
    return errors[0]


def invoke_main(*args: str) -> tuple[int, str, str]:
    """Run ``idc <args>`` through :func:`idc.cli.main` in this process: (exit code, stdout, stderr)."""
    from typer.testing import CliRunner

    from idc import cli as idc_cli

    argv = sys.argv
    code = 0
    with CliRunner().isolation() as streams:
        sys.argv = ["idc", *args]
        try:
            idc_cli.main()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        finally:
            sys.argv = argv
        out, err = streams[0].getvalue().decode(), streams[1].getvalue().decode()
    return code, out, err


@pytest.fixture
def idc(tmp_path, monkeypatch):
    """The ``cli`` fixture's twin in this process: ``idc(*args, tracking=False, env=None)`` runs
    :func:`idc.cli.main` (:func:`invoke_main`) with outputs under ``tmp_path`` and returns a CompletedProcess
    (exit code, stdout, stderr); ``env`` is set for the calling test only. It saves an interpreter's start-up
    and its imports per call where a real process is not the point."""

    def _run(*args: str, tracking: bool = False, env: dict | None = None):
        extra = [f"paths.root={tmp_path}"] + ([] if tracking else ["tracking.enabled=false"])
        for key, value in (env or {}).items():
            monkeypatch.setenv(key, value)
        code, out, err = invoke_main(*args, *extra)
        return subprocess.CompletedProcess(["idc", *args, *extra], code, out, err)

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


# The pipeline run starts in the background as soon as the session has collected a test that needs it (the
# first xdist worker to finish collecting starts it, under the file lock), so that the workers run other
# tests meanwhile instead of one of them running it and the other waiting idle when both reach the two files
# that use it. It is the same run as before: the same copy, the same `idc pipeline` command, one process.
_PIPELINE_TIMEOUT = 1800.0  # s; the run itself takes ~2 min idle


def _shared_dir(config) -> Path:
    """The session's folder, shared by its xdist workers (a worker's basetemp is a folder in it)."""
    base = config._tmp_path_factory.getbasetemp()
    return base.parent if hasattr(config, "workerinput") else base


def _pipeline_files(shared: Path) -> dict[str, Path]:
    return {name: shared / f"pipeline_run.{name}" for name in ("lock", "running", "started", "json", "log")}


def pipeline_main(shared: str, data_source: str) -> None:
    """The background run (``python -c``): holds the ``running`` lock for its whole life, so that a waiter
    learns it ended (its lock is released when the process exits, however it ends), then runs the pipeline in
    a fresh copy and writes the record."""
    import json

    from filelock import FileLock

    files = _pipeline_files(Path(shared))
    with FileLock(str(files["running"])):
        files["started"].write_text(str(os.getpid()))
        root = Path(shared) / "pipeline_project"
        root.mkdir()
        info = _run_pipeline(copy_project(root), Path(data_source))
        tmp = files["json"].with_suffix(".tmp")
        tmp.write_text(json.dumps(info))
        tmp.replace(files["json"])


def _start_pipeline(shared: Path) -> subprocess.Popen | None:
    """Start :func:`pipeline_main` unless a run was started in this session already (the caller holds the
    ``lock``); returns once the run holds its ``running`` lock."""
    files = _pipeline_files(shared)
    if files["started"].exists() or files["json"].exists():
        return None
    proc = _start_background("pipeline_main", shared, files["log"], files["started"])
    if not files["started"].exists():
        raise RuntimeError(f"the pipeline run did not start:\n{files['log'].read_text()[-3000:]}")
    return proc


def _start_background(main: str, shared: Path, log_path: Path, started: Path) -> subprocess.Popen:
    """Run ``tests.conftest.<main>(shared, DATA_SOURCE)`` in a background interpreter, its output in
    ``log_path``; returns once it has written ``started`` (it then holds its lock) or has exited."""
    log = open(log_path, "w")  # noqa: SIM115 - the child holds it; closed here once it is started
    code = f"import sys; from tests.conftest import {main}; {main}(*sys.argv[1:])"
    proc = subprocess.Popen([sys.executable, "-c", code, str(shared), str(DATA_SOURCE)], cwd=REPO, stdout=log,
                            stderr=subprocess.STDOUT)
    log.close()
    while not started.exists() and proc.poll() is None:
        time.sleep(0.1)
    return proc


#: kernels whose numba cache entries say the cache is warm (the cache directory of idc/sim/__init__.py)
_WARM_MARKERS = ("motion.control_steps", "social_force.sf_env", "observation._nearest_rows", "rewards._force_rows",
                 "orca._solve", "oracle._expand")


def _kernels_warm() -> bool:
    import numba

    import idc.sim  # noqa: F401 - sets numba.config.CACHE_DIR

    names = {f.name.split("-")[0] for f in Path(numba.config.CACHE_DIR).rglob("*.nbi")}
    return all(m in names for m in _WARM_MARKERS)


def warm_kernels_main(shared: str, data_source: str) -> None:
    """The background compile of the numba kernels on a cold cache (``python -c``): one short evaluation of
    every crowd condition and scripted policy, holding the ``kernels.running`` lock while it runs. Without
    it every xdist worker and the pipeline run compile the same kernels at once (~30 s each, a fresh
    clone's first run)."""
    from filelock import FileLock

    with FileLock(str(Path(shared) / "kernels.running")):
        (Path(shared) / "kernels.started").write_text(str(os.getpid()))
        os.environ["IDC_DATA_SOURCE"] = data_source
        from idc.config import load_config
        from idc.stages import evaluate, fetch

        base = [f"paths.root={Path(shared) / 'kernels_project'}", "tracking.enabled=false"]
        fetch.run(load_config(base))
        evaluate.run(load_config([*base, "profile=quick", "eval.repeats=1", "eval.batch_size=1",
                                  "eval.figures=false", "eval.gif=false", "env.t_max=2",
                                  "eval.conditions=[reactive,blind,replay]",
                                  "eval.policies=[goal_pd,social_force,orca,orca_pm]"]))


@pytest.hookimpl(trylast=True)
def pytest_configure(config):
    """On a cold numba cache, the process that starts the session compiles the kernels in the background
    (:func:`warm_kernels_main`) while the workers collect; :func:`pytest_collection_finish` waits for it."""
    if hasattr(config, "workerinput") or config.option.collectonly or not (DATA_SOURCE / "README.md").exists():
        return
    if _kernels_warm():
        return
    shared = _shared_dir(config)
    config._idc_kernels = _start_background("warm_kernels_main", shared, shared / "kernels.log",
                                            shared / "kernels.started")


def _wait_for_kernels(config) -> None:
    from filelock import FileLock, Timeout

    shared = _shared_dir(config)
    if (shared / "kernels.started").exists():
        with contextlib.suppress(Timeout), FileLock(str(shared / "kernels.running"), timeout=600):
            pass  # compiled (or failed: the tests compile what they need themselves)


def pytest_collection_finish(session):
    """Wait for the kernels' compile if one runs (:func:`pytest_configure`), then start the pipeline run in the
    background if a collected test uses :func:`pipeline_run`."""
    _wait_for_kernels(session.config)
    if session.config.option.collectonly or not any(
            "pipeline_run" in getattr(item, "fixturenames", ()) for item in session.items):
        return
    if not (DATA_SOURCE / "README.md").exists():
        return  # the data_source fixture fails those tests with its message
    from filelock import FileLock

    shared = _shared_dir(session.config)
    with FileLock(str(_pipeline_files(shared)["lock"])):
        session.config._idc_pipeline = _start_pipeline(shared)


def pytest_sessionfinish(session, exitstatus):
    """The process that started the run waits for it (a test of another worker may still need it), unless
    the session was interrupted."""
    kernels = getattr(session.config, "_idc_kernels", None)
    if kernels is not None and kernels.poll() is None:
        if exitstatus == pytest.ExitCode.INTERRUPTED:
            kernels.kill()
        kernels.wait()
    proc = getattr(session.config, "_idc_pipeline", None)
    if proc is None or proc.poll() is not None:
        return
    if exitstatus == pytest.ExitCode.INTERRUPTED:
        proc.kill()
    try:
        proc.wait(timeout=_PIPELINE_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="session")
def pipeline_run(pytestconfig, data_source) -> PipelineRun:
    """One end-to-end ``idc pipeline profile=quick`` (what ``make demo`` runs) on the smallest budgets, in a
    committed copy of the repo, with MLflow on (the copy's mlflow.db). tests/test_tracking_pipeline.py reads
    its MLflow store, tests/test_dvc_pipeline.py runs DVC on a copy of it: one pipeline run for both, also
    when pytest-xdist puts them on two workers. It runs in the background from the end of collection
    (:func:`pytest_collection_finish`); this fixture waits for it and reads its record. Read only: a test
    that changes the project works on a copy."""
    import json

    from filelock import FileLock, Timeout

    shared = _shared_dir(pytestconfig)
    files = _pipeline_files(shared)
    with FileLock(str(files["lock"])):
        proc = _start_pipeline(shared)  # not started at collection (e.g. the data was missing then)
        if proc is not None:
            pytestconfig._idc_pipeline = proc
    running = FileLock(str(files["running"]))  # free once the run's process has exited
    try:
        running.acquire(timeout=_PIPELINE_TIMEOUT)
    except Timeout:
        pytest.fail(f"idc pipeline did not finish in {_PIPELINE_TIMEOUT:.0f} s (log: {files['log']})")
    running.release()
    if not files["json"].is_file():
        pytest.fail(f"the pipeline run ended without a record:\n{files['log'].read_text()[-3000:]}")
    info = json.loads(files["json"].read_text())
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


#: the slowest test files (by their junit times on the 2-core machine), in the order they start. `make test` runs
#: pytest-xdist with --dist loadfile, which hands out whole files in collection order, so a long file collected
#: last (the top-level tests/test_*.py are) leaves one worker running it while the other has nothing left. The
#: pipeline_run users come after a few minutes of other work: the shared pipeline run starts in the background
#: at collection and is usually done by then.
SLOW_FIRST = ("tests/test_ray.py", "tests/stages/test_irl_stage.py", "tests/test_reliability.py",
              "tests/stages/test_rl_stage.py", "tests/faults/test_tracking_outage.py", "tests/test_cli.py",
              "tests/test_dvc_pipeline.py", "tests/test_dvc_params.py", "tests/faults/test_disk_and_resume.py",
              "tests/faults/test_signals.py", "tests/faults/test_values.py",
              "tests/test_tracking_pipeline.py", "tests/eval/test_conditions.py", "tests/envs/test_replay.py",
              "tests/eval/test_runner.py", "tests/test_docs.py", "tests/test_config.py", "tests/algos/irl/test_maxent.py",
              "tests/algos/rl/test_reproducible.py", "tests/test_mlflow_server.py", "tests/test_tracking.py",
              "tests/eval/test_stage.py", "tests/envs/test_nav_env.py")


def pytest_collection_modifyitems(session, config, items):
    """Start the slow files first (:data:`SLOW_FIRST`); every other file keeps its place, and a file's tests
    stay together and in their order (the sort is stable)."""
    rank = {name: k for k, name in enumerate(SLOW_FIRST)}

    def key(item):
        return rank.get(Path(str(item.path)).relative_to(REPO).as_posix(), len(rank))

    items.sort(key=key)
