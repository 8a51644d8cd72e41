"""Fault injection, tracking outages (issue 38): every wait of tracking is bounded at 10 s
(``idc.tracking.WAIT_S``) and ends in one warning, the stage going on and writing its files.

What is checked is that the bound reaches the waits (the store lock's timeout, SQLite's busy timeout in
MLflow's sessions, the HTTP timeout and retries of MLflow's requests); the time of a run is only checked
against a loose upper bound (60 s), a sanity check, not a benchmark.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from idc import io, tracking
from idc.config import load_config
from tests.conftest import DATA_SOURCE, REPO, invoke_main

pytestmark = pytest.mark.faults

SIM = ["sim", "sim.episodes=1", "sim.batch_size=1", "tracking.enabled=true"]


@pytest.fixture
def env(monkeypatch):
    """No tracking URI from the environment, and start_run's MLFLOW_HTTP_* defaults undone afterwards."""
    for var in ("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_TIMEOUT", "MLFLOW_TRACKING_URI"):
        monkeypatch.setenv(var, "x")  # recorded, so that the teardown removes what start_run sets
        monkeypatch.delenv(var)
    monkeypatch.setenv("IDC_DATA_SOURCE", str(DATA_SOURCE))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    return monkeypatch


def _holder(code: str) -> subprocess.Popen:
    """A process that takes a lock (``code``), says ``held`` and keeps it until killed."""
    script = f"{code}\nprint('held', flush=True)\nimport time\ntime.sleep(600)"
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def _sim_while_held(code: str, root: Path) -> tuple[int, str, float]:
    """``idc sim`` under ``root`` while a :func:`_holder` running ``code`` holds a lock: exit code, stderr,
    seconds."""
    holder = _holder(code)
    try:
        t0 = time.monotonic()
        exit_code, _, err = invoke_main(*SIM, f"paths.root={root}")
        return exit_code, err, time.monotonic() - t0
    finally:
        holder.kill()
        holder.wait()


def _one_warning(err: str) -> str:
    flat = " ".join(err.split())  # rich wraps long lines
    assert "Traceback" not in err and flat.count("MLflow tracking failed") == 1, err
    return flat


def _sim_written(root: Path) -> None:
    (unit,) = [p for p in (root / "outputs" / "sim").iterdir()]
    assert io.verify_unit(unit) is not None  # committed with its manifest


def _store(root: Path) -> None:
    """An initialised SQLite store under ``root`` (one tracked run)."""
    cfg = load_config([f"paths.root={root}", "tracking.enabled=true"])
    with tracking.start_run(cfg, "goed") as run:
        run.log_metrics({"goed/rows": 1})
    assert run.failed is None


def test_a_held_store_lock_is_waited_for_10_s_then_one_warning(tmp_path, env):
    import filelock

    timeouts = []

    class Spy(filelock.FileLock):
        def __init__(self, *args, **kwargs):
            timeouts.append(kwargs.get("timeout"))
            super().__init__(*args, **kwargs)

    env.setattr(filelock, "FileLock", Spy)
    lock = tmp_path / "mlflow.db.lock"
    code, err, seconds = _sim_while_held(
        f"from filelock import FileLock\nheld = FileLock({str(lock)!r})\nheld.acquire()", tmp_path)
    assert code == 0, err
    assert f"{lock} is held by another process; gave up after 10 s" in _one_warning(err)
    assert timeouts == [tracking.WAIT_S] == [10]
    assert 10 <= seconds < 60
    _sim_written(tmp_path)


def test_a_database_locked_by_another_writer_is_waited_for_10_s_per_statement(tmp_path, env):
    _store(tmp_path)
    db = tmp_path / "mlflow.db"
    code, err, seconds = _sim_while_held(  # a writer: reads go on, the next write waits
        f"import sqlite3\nc = sqlite3.connect({str(db)!r}, isolation_level=None)\nc.execute('BEGIN IMMEDIATE')",
        tmp_path)
    assert code == 0, err
    assert "database is locked" in _one_warning(err)
    assert 10 <= seconds < 60
    _sim_written(tmp_path)
    # MLflow's sessions wait 10 s, not MLflow's 20 s
    from mlflow.tracking._tracking_service.utils import _get_store
    from sqlalchemy import text

    with _get_store(f"sqlite:///{db}").ManagedSessionMaker() as session:
        assert session.execute(text("PRAGMA busy_timeout")).scalar() == 10_000


def test_an_unreachable_server_is_tried_once_for_10_s_then_one_warning(tmp_path, env):
    from mlflow.utils import rest_utils

    calls = []
    real = rest_utils._get_http_response_with_retries

    def spy(method, url, max_retries, *args, **kwargs):
        calls.append((max_retries, kwargs.get("timeout")))
        return real(method, url, max_retries, *args, **kwargs)

    env.setattr(rest_utils, "_get_http_response_with_retries", spy)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there once closed
    code, _, err = invoke_main(*SIM, f"paths.root={tmp_path}", f"tracking.uri=http://127.0.0.1:{port}")
    assert code == 0, err
    assert f"127.0.0.1:{port}" in _one_warning(err)
    assert calls == [(0, 10)]  # one request, no retry, a 10 s timeout
    assert os.environ["MLFLOW_HTTP_REQUEST_TIMEOUT"] == "10"
    _sim_written(tmp_path)


def test_the_store_lock_is_waited_for_while_its_holder_works_and_given_up_when_it_does_not(tmp_path, env):
    """A stage creating a fresh store holds the lock for longer than 10 s on a loaded machine, touching the lock
    file as it goes: the others wait for it. A holder that shows no sign of work is given up on after
    ``WAIT_S`` (cut to 2 s here)."""
    env.setattr(tracking, "WAIT_S", 2)
    db = tmp_path / "mlflow.db"
    uri = f"sqlite:///{db}"
    working = _holder("from idc import tracking\ntracking.WAIT_S = 2\n"
                      f"lock = tracking._store_lock({uri!r})\nlock.__enter__()\nprint('held', flush=True)\n"
                      "import time\ntime.sleep(5)\nlock.__exit__(None, None, None)")
    try:
        t0 = time.monotonic()
        with tracking._store_lock(uri):
            waited = time.monotonic() - t0
    finally:
        working.kill()
        working.wait()
    assert waited >= 2  # more than one WAIT_S: it waited on while the holder worked
    idle = _holder(f"from filelock import FileLock\nheld = FileLock({str(db) + '.lock'!r})\nheld.acquire()")
    try:
        with pytest.raises(TimeoutError, match="is held by another process; gave up after 2 s"):  # noqa: SIM117
            with tracking._store_lock(uri):
                pass
    finally:
        idle.kill()
        idle.wait()


def test_a_store_lock_whose_holder_works_forever_is_given_up_after_the_cap(tmp_path, env):
    """A holder at work (touching the lock file) is waited for at most ``LOCK_CAP_S`` in all (cut to 3 s here,
    with ``WAIT_S`` 1 s), so no tracking wait is unbounded."""
    env.setattr(tracking, "WAIT_S", 1)
    env.setattr(tracking, "LOCK_CAP_S", 3)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    busy = _holder("from idc import tracking\ntracking.WAIT_S = 1\n"
                   f"lock = tracking._store_lock({uri!r})\nlock.__enter__()\nprint('held', flush=True)\n"
                   "import time\ntime.sleep(120)")
    try:
        t0 = time.monotonic()
        with pytest.raises(TimeoutError, match="held by another process at work; gave up after 3 s"):  # noqa: SIM117
            with tracking._store_lock(uri):
                pass
        assert time.monotonic() - t0 < 30
    finally:
        busy.kill()
        busy.wait()
