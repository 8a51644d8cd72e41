"""The only module that talks to MLflow.

Broad ``except Exception`` here is deliberate: tracking must never break a stage.

One MLflow run per stage call, open for the whole stage: its start time is the stage process's own start
(:func:`process_start_ms`), its end the stage's last write. It is tagged with the git commit and whether the
working tree had uncommitted changes, the idc stage, the pipeline's profile, the DVC stage
(:func:`dvc_stage`) and the runner. ``idc pipeline`` groups its stages' runs under one parent run
(``IDC_PARENT_RUN_ID``); under ``dvc repro`` the stages of one ``dvc repro`` call find or open their parent run
themselves (:func:`_dvc_parent`). Run names are ``<what>-<profile>-<config hash>-<time>``, so two runs of
one stage never share a name.

The store is ``cfg.tracking.uri`` if set, else ``MLFLOW_TRACKING_URI`` if set, else a SQLite file
``mlflow.db`` under ``cfg.paths.root`` (artifacts under ``mlartifacts/`` beside it), which
``mlflow ui --backend-store-uri sqlite:///mlflow.db`` shows. ``tracking.enabled=false`` turns it off.
A SQLite store is opened under a file lock (``mlflow.db.lock``), so that two stages starting at once on a
fresh store do not both create its tables.

Tracking never costs a result: if MLflow fails (server down, store locked, bad URI), the stage goes on, its
files are still written, and one line says that tracking failed. No wait of tracking lasts more than
:data:`WAIT_S` (10 s): a server that does not answer is tried once, for 10 s (``MLFLOW_HTTP_REQUEST_MAX_RETRIES=0``,
``MLFLOW_HTTP_REQUEST_TIMEOUT=10`` unless set); the store lock ``mlflow.db.lock`` is given up on after 10 s in
which its holder showed no sign of work (:func:`_store_lock`); a SQLite store locked by another writer is
waited for 10 s per statement (MLflow's own busy timeout of 20 s is cut to 10 s, :func:`_bound_sqlite_waits`).
The first wait that runs out ends tracking for the stage, with the one line.

Lineage lives in small run records (``run.json``, :func:`write_run_record`) beside a stage's model file: the
MLflow run id, the git commit and the stage's timings. They are sidecars: no later stage depends on them,
so the model files themselves hold only what determines them (docs/PIPELINE.md).
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from idc.config import Config, flatten, to_dict
from idc.tracking_models import (  # noqa: F401 - for the stages
    ML_WORKFLOW,
    RUN_RECORD,
    Run,
    _err,
    file_sha256,
    read_run_record,
    runs_page,
    split_by_policy,
)

#: the longest any one wait of tracking lasts (s): the store lock, SQLite's busy wait, one HTTP request
WAIT_S = 10
#: the longest the store lock is waited for while its holder is visibly at work (creating a fresh store)
LOCK_CAP_S = 60


def tracking_uri(cfg: Config) -> str:
    if cfg.tracking.uri:
        return cfg.tracking.uri
    env = os.environ.get("MLFLOW_TRACKING_URI")
    if env:
        return env
    return f"sqlite:///{(Path(cfg.paths.root) / 'mlflow.db').resolve()}"


def git_commit(root: str | Path = ".") -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5, check=True
        )
        return out.stdout.strip()
    except Exception:  # noqa: BLE001
        return "unknown"


def git_dirty(root: str | Path = ".") -> str:
    """``"true"`` if the working tree has changes not in HEAD (modified, staged or new files that git does not
    ignore), ``"false"`` if it is clean, ``"unknown"`` outside a git checkout."""
    try:
        out = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True)
        return "true" if out.stdout.strip() else "false"
    except Exception:  # noqa: BLE001
        return "unknown"


def dvc_stage(stage: str) -> str:
    """The DVC stage this process runs, for the ``idc.dvc_stage`` tag: ``DVC_STAGE`` (set by ``dvc repro`` /
    ``dvc exp run`` for every command, e.g. ``rl@idc_sran``; dvc/stage/run.py), else ``IDC_PIPELINE_STAGE``
    (set by ``idc pipeline``, the same names), else the idc stage name."""
    return os.environ.get("DVC_STAGE") or os.environ.get("IDC_PIPELINE_STAGE") or stage


def runner() -> str:
    """Who started this stage: ``dvc``, ``pipeline`` (``idc pipeline``) or ``cli``."""
    if os.environ.get("DVC_STAGE"):
        return "dvc"
    return "pipeline" if os.environ.get("IDC_PIPELINE_STAGE") else "cli"


def pipeline_profile(cfg: Config) -> str:
    """The profile of the pipeline this stage belongs to, for the ``idc.profile`` tag: ``IDC_PIPELINE_PROFILE``
    (set by ``idc pipeline``), else under DVC the ``profile`` of ``params.yaml`` (what dvc.yaml substitutes),
    else the stage's own. fetch and goed take no profile, yet their runs carry the pipeline's."""
    env = os.environ.get("IDC_PIPELINE_PROFILE")
    if env:
        return env
    if os.environ.get("DVC_STAGE"):
        import yaml

        params = Path(os.environ.get("DVC_ROOT", ".")) / "params.yaml"
        with contextlib.suppress(Exception):
            value = (yaml.safe_load(params.read_text()) or {}).get("profile")
            if value:
                return str(value)
    return cfg.profile_name


def config_hash(cfg: Config) -> str:
    """sha256 of the resolved config less where things are written and logged (paths, tracking, launcher):
    equal for two runs of the same settings."""
    d = {k: v for k, v in to_dict(cfg).items() if k not in {"paths", "tracking", "launcher"}}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def run_label(cfg: Config, what: str) -> str:
    """A distinct run name: ``<what>-<pipeline profile>-<first 6 hex of the config hash>-<MMDD-HHMMSS>``."""
    return f"{what}-{pipeline_profile(cfg)}-{config_hash(cfg)[:6]}-{time.strftime('%m%d-%H%M%S')}"


def process_start_ms() -> int:
    """When this process started (ms since the epoch)."""
    try:
        import psutil

        return int(psutil.Process().create_time() * 1000)
    except Exception:  # noqa: BLE001
        return int(time.time() * 1000)


def _cli_process() -> bool:
    """Whether this process is an ``idc`` command (``idc ...`` or ``python -m idc ...``), not a notebook or
    a test calling a stage in process."""
    arg0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path()
    return arg0.name == "idc" or (arg0.name == "__main__.py" and arg0.parent.name == "idc")


def run_start_ms() -> int:
    """The start of a stage's run: the process start for the first run of an ``idc`` command (the stage's
    run covers its imports, as the stage's measured time does), else now."""
    if _cli_process() and not _started:
        return process_start_ms()
    return int(time.time() * 1000)


def write_run_record(folder: str | Path, run: Run, stage: str, **fields: Any) -> Path:
    """Write ``<folder>/run.json``: the MLflow run (id, experiment, store; null when tracking was off or
    failed), the git commit and dirty flag, the stage and any ``fields`` (timings). Written with the stage's
    outputs; never read by a later stage's computation, only for lineage tags."""
    from idc import io

    record = {"stage": stage, "mlflow_run_id": run.run_id if run.active else None,
              "mlflow_experiment_id": run.experiment_id if run.active else None,
              "tracking_uri": run.uri if run.active else None,
              "git_commit": git_commit(), "git_dirty": git_dirty(),
              "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **fields}
    return io.write_json(Path(folder) / RUN_RECORD, record)


def lineage_tags(prefix: str, path: str | Path) -> dict[str, str]:
    """``<prefix>.path``, ``<prefix>.sha256`` and ``<prefix>.run_id`` (from the file's run record, ``none``
    without one) of an input model file, for the tags of the run that reads it."""
    path = Path(path)
    tags = {f"{prefix}.path": str(path)}
    try:
        tags[f"{prefix}.sha256"] = file_sha256(path)
    except OSError:
        tags[f"{prefix}.sha256"] = "missing"
    tags[f"{prefix}.run_id"] = read_run_record(path.parent).get("mlflow_run_id") or "none"
    return tags


def _check_sqlite(uri: str) -> None:
    """Open a ``sqlite:///`` store once with the stdlib before MLflow does: MLflow retries a store it cannot
    open ten times with exponential back-off (about 100 s, hard-coded in mlflow/store/db/utils.py), which
    would stall the stage; here a bad path (a directory, no permission, not a database) fails at once."""
    import sqlite3

    path = uri[len("sqlite:///"):]
    if not path or path == ":memory:" or not Path(path).parent.is_dir():
        return  # MLflow creates missing parent directories itself
    con = sqlite3.connect(path, timeout=WAIT_S)
    try:
        con.execute("PRAGMA schema_version").fetchone()
    finally:
        con.close()


@contextlib.contextmanager
def _store_lock(uri: str) -> Iterator[None]:
    """Hold ``<db>.lock`` while a SQLite store is opened: MLflow creates and migrates the tables of a fresh
    store on first use, and two processes doing it at once fail (``duplicate column name: step``). A server
    store (http) serialises this itself.

    The lock is waited for :data:`WAIT_S` at a time, again only while its holder is at work: the holder touches
    the lock file every ``WAIT_S / 5`` (creating a fresh store's tables takes 5-15 s on a loaded machine). A
    lock whose holder shows no sign of work for :data:`WAIT_S` (a hung or stopped process) is given up on, and
    a busy holder after :data:`LOCK_CAP_S` in all."""
    path = uri[len("sqlite:///"):] if uri.startswith("sqlite:///") else ""
    if not path or path == ":memory:" or not Path(path).parent.is_dir():
        yield
        return
    import threading

    from filelock import FileLock, Timeout

    lock_path = f"{path}.lock"
    lock = FileLock(lock_path, timeout=WAIT_S)
    t0 = time.monotonic()
    while True:
        try:
            lock.acquire()
            break
        except Timeout:
            try:
                idle = time.time() - os.stat(lock_path).st_mtime
            except OSError:
                idle = 0.0  # released and removed meanwhile: try again
            if idle >= WAIT_S:
                raise TimeoutError(f"{lock_path} is held by another process; gave up after {WAIT_S} s") from None
            if time.monotonic() - t0 >= LOCK_CAP_S:
                raise TimeoutError(f"{lock_path} is held by another process at work; gave up after {LOCK_CAP_S} s"
                                   ) from None
    stop = threading.Event()

    def beat() -> None:
        while True:
            with contextlib.suppress(OSError):
                os.utime(lock_path)
            if stop.wait(WAIT_S / 5):
                return

    beater = threading.Thread(target=beat, name="idc-store-lock", daemon=True)
    beater.start()
    try:
        yield
    finally:
        stop.set()
        beater.join()
        lock.release()


_bounded: list[bool] = []  # whether _bound_sqlite_waits is registered


def _bound_sqlite_waits() -> None:
    """Cut SQLite's busy wait to :data:`WAIT_S`: MLflow sets ``PRAGMA busy_timeout = 20000`` (20 s) at the start
    of every session on a SQLite store (mlflow/store/db/utils.py), so a store locked by another writer would
    stall each statement for 20 s. A SQLAlchemy ``before_cursor_execute`` listener on every engine rewrites that
    statement; sqlite3's own connect timeout (5 s) is below the bound already."""
    if _bounded:
        return
    from sqlalchemy import event
    from sqlalchemy.engine import Engine

    event.listen(Engine, "before_cursor_execute", _busy_timeout, retval=True)
    _bounded.append(True)


def _busy_timeout(conn, cursor, statement, parameters, context, executemany):
    if conn.dialect.name == "sqlite" and statement.lstrip()[:19].upper() == "PRAGMA BUSY_TIMEOUT":
        statement = f"PRAGMA busy_timeout = {int(WAIT_S * 1000)};"
    return statement, parameters


def _quiet_logs() -> None:
    for name in ("alembic", "mlflow", "urllib3", "git"):
        logging.getLogger(name).setLevel(logging.WARNING)
    # it logs a locked store's error with a traceback before raising it; the one warning line says it
    logging.getLogger("mlflow.store.db.utils").setLevel(logging.CRITICAL)


def _experiment_id(mlflow, cfg: Config, uri: str) -> str:
    from idc.tracking_models import EXPERIMENT_KIND

    exp = mlflow.get_experiment_by_name(cfg.tracking.experiment)
    if exp is not None:
        if not all(exp.tags.get(k) for k in EXPERIMENT_KIND):  # a store made before the tag
            for k, v in EXPERIMENT_KIND.items():
                mlflow.MlflowClient().set_experiment_tag(exp.experiment_id, k, v)
        return exp.experiment_id
    art = (Path(cfg.paths.root) / "mlartifacts").resolve().as_uri() if uri.startswith("sqlite:") else None
    return mlflow.create_experiment(cfg.tracking.experiment, artifact_location=art, tags=EXPERIMENT_KIND)


def _repro_id() -> str | None:
    """An id of the ``dvc repro`` / ``dvc exp run`` process that runs this stage (its pid and start time),
    the same for every stage it runs; ``None`` outside DVC."""
    if not os.environ.get("DVC_STAGE"):
        return None
    try:
        import psutil

        for proc in psutil.Process().parents():
            cmd = proc.cmdline()
            if any(Path(c).name == "dvc" for c in cmd[:2]) or cmd[1:3] == ["-m", "dvc"]:
                return f"{proc.pid}-{int(proc.create_time() * 1000)}"
    except Exception:  # noqa: BLE001
        return None
    return None


def _dvc_parent(mlflow, cfg: Config, exp_id: str, repro: str) -> str:
    """The parent run of the ``dvc repro`` call ``repro``: found by its ``idc.dvc_repro`` tag, or opened by
    its first stage (under the store lock, so one per call). Each stage marks it FINISHED (or FAILED) when
    it ends, so the parent spans the first stage's start to the last stage's end."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient()
    found = client.search_runs([exp_id], filter_string=f"tags.`idc.dvc_repro` = '{repro}'", max_results=1)
    if found:
        client.update_run(found[0].info.run_id, status="RUNNING")
        return found[0].info.run_id
    from idc.tracking_models import standard_tags

    tags = {"idc.stage": "pipeline", "idc.profile": pipeline_profile(cfg), "idc.runner": "dvc",
            "idc.dvc_repro": repro, "idc.git.dirty": git_dirty(), **standard_tags("dvc repro", git_commit()),
            "mlflow.source.name": "dvc repro"}
    parent = client.create_run(exp_id, start_time=run_start_ms(), tags=tags,
                               run_name=f"dvc-repro-{pipeline_profile(cfg)}-{time.strftime('%m%d-%H%M%S')}")
    return parent.info.run_id


_ended: list[tuple[str, str, str]] = []  # (store, run id, status) of the runs this process ended
_at_exit: list[bool] = []  # whether _stamp_end_at_exit is registered
_started: list[str] = []  # the runs this process opened


def _stamp_end_at_exit() -> None:
    """Move the end of this process's runs to its exit: the stage's process is not over when its body is
    (MLflow's and torch's exit handlers take a few seconds), and the run should last as long as the stage.
    Registered before mlflow is imported, so that it runs after mlflow's own exit handlers."""
    if not _ended or len(_started) != 1:  # a process of several runs (a sweep): each ends when it ended
        return
    with contextlib.suppress(Exception):
        from mlflow.tracking import MlflowClient

        now = int(time.time() * 1000)
        for uri, run_id, status in _ended:
            MlflowClient(tracking_uri=uri).set_terminated(run_id, status=status, end_time=now)


def _set_uri(mlflow, uri: str) -> None:
    """``mlflow.set_tracking_uri`` without its side effect on ``os.environ``: MLflow 3 also exports the URI
    as MLFLOW_TRACKING_URI, which :func:`tracking_uri` would then read for every later stage of this process
    (another ``paths.root`` in a notebook or a test would log to the first one's store)."""
    before = os.environ.get("MLFLOW_TRACKING_URI")
    mlflow.set_tracking_uri(uri)
    if before is None:
        os.environ.pop("MLFLOW_TRACKING_URI", None)
    else:
        os.environ["MLFLOW_TRACKING_URI"] = before


def end_child_runs_at(parent: Run, stage: str, end_ms: int) -> None:
    """Set the end of ``parent``'s child runs of pipeline stage ``stage`` to ``end_ms`` (when the stage's process
    exited, as the pipeline saw it), keeping their status: the child cannot stamp the last seconds of its own
    interpreter shutdown, so its run would otherwise look shorter than the stage on a loaded machine."""
    if not parent.active or not parent.run_id:
        return
    with contextlib.suppress(Exception):
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=parent.uri)
        flt = f"tags.mlflow.parentRunId = '{parent.run_id}' and tags.`idc.dvc_stage` = '{stage}'"
        for r in client.search_runs([parent.experiment_id], filter_string=flt):
            if r.info.end_time is None or r.info.end_time < end_ms:
                client.set_terminated(r.info.run_id, status=r.info.status, end_time=end_ms)


@contextlib.contextmanager
def start_run(cfg: Config, stage: str, run_name: str | None = None, tags: dict | None = None,
              system_metrics: bool = False) -> Iterator[Run]:
    """Open one MLflow run for a stage call, from the start of this process; log the flattened resolved config
    as params and ``config.yaml`` as an artifact; tag it (git commit, dirty tree, stage, pipeline profile,
    DVC stage, runner); yield a :class:`Run`. ``run_name`` (default: the stage) is made distinct by
    :func:`run_label`. Nested under ``IDC_PARENT_RUN_ID`` if set, else under the run active in this process
    (another stage's), else under the run of its ``dvc repro`` call. MLflow's standard tags (source, user,
    commit: :func:`idc.tracking_models.standard_tags`) are set; ``idc.dvc_stage`` only under ``dvc repro`` or
    ``idc pipeline`` (a run by hand, such as ``make shipped``'s eval, is no DVC stage), and the pipeline's
    own run says ``idc.runner=pipeline`` as its children do. ``system_metrics``: log MLflow's system
    metrics (CPU, memory, every 10 s) for the long stages. The run ends FINISHED, or FAILED if the body raises (the exception propagates)."""
    if not cfg.tracking.enabled:
        yield Run()
        return
    # Fail fast instead of retrying for minutes when a tracking server is down: one try of at most 10 s.
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", str(WAIT_S))
    run = Run()
    started = False
    dvc_parent = None
    if not _at_exit and "mlflow" not in sys.modules and _cli_process():
        atexit.register(_stamp_end_at_exit)
        _at_exit.append(True)
    try:
        _quiet_logs()
        import mlflow
        from mlflow.tracking import MlflowClient

        _quiet_logs()  # importing mlflow sets its loggers to INFO (mlflow/utils/logging_utils.py)

        from idc.config import to_yaml

        uri = tracking_uri(cfg)
        if uri.startswith("sqlite:"):
            _bound_sqlite_waits()
        if uri.startswith("sqlite:///"):
            _check_sqlite(uri)
        _set_uri(mlflow, uri)
        # a stage run by another stage in this process (idc rl sweep's evaluation on Ray) nests under its run
        enclosing = mlflow.active_run()
        parent = os.environ.get("IDC_PARENT_RUN_ID") or (enclosing.info.run_id if enclosing else None)
        from idc.tracking_models import standard_tags

        who = runner()
        all_tags = {
            **standard_tags(stage, git_commit()),
            "idc.stage": stage,
            "idc.profile": pipeline_profile(cfg),
            "idc.stage_profile": cfg.profile_name,
            "idc.runner": "pipeline" if stage == "pipeline" and who == "cli" else who,
            "idc.config_hash": config_hash(cfg),
            "idc.git.dirty": git_dirty(),
            **(tags or {}),
        }
        if who != "cli":
            all_tags["idc.dvc_stage"] = dvc_stage(stage)
        with _store_lock(uri):
            exp_id = _experiment_id(mlflow, cfg, uri)
            repro = None if parent else _repro_id()
            if repro:
                parent = dvc_parent = _dvc_parent(mlflow, cfg, exp_id, repro)
            if parent:
                all_tags["mlflow.parentRunId"] = parent
            created = MlflowClient().create_run(exp_id, start_time=run_start_ms(), tags=all_tags,
                                                run_name=run_label(cfg, run_name or stage))
        _started.append(created.info.run_id)
        active = mlflow.start_run(run_id=created.info.run_id, nested=enclosing is not None,
                                  log_system_metrics=system_metrics)
        started = True
        run = Run(mlflow, active.info.run_id, exp_id, uri)
        run.log_params(flatten(to_dict(cfg)))
        run.log_text(to_yaml(cfg), "config.yaml")
    except Exception as exc:  # noqa: BLE001
        run = Run(object())
        run._fail(exc)
    status = "FINISHED"
    try:
        yield run
    except BaseException:
        status = "FAILED"
        raise
    finally:
        if started:
            try:
                import mlflow

                mlflow.end_run(status=status)
                _ended.append((run.uri, run.run_id, status))
                if dvc_parent:
                    from mlflow.tracking import MlflowClient

                    MlflowClient().set_terminated(dvc_parent, status=status)
                    _ended.append((run.uri, dvc_parent, status))
            except Exception as exc:  # noqa: BLE001
                if run.active:
                    run._fail(exc)
