"""The only module that talks to MLflow.

Broad ``except Exception`` here is deliberate: tracking must never break a stage.

One MLflow run per stage call, tagged with the git commit, the idc stage, the profile and the DVC stage
(:func:`dvc_stage`). ``idc pipeline`` groups its stages' runs under one parent run (``IDC_PARENT_RUN_ID``).
The store is ``cfg.tracking.uri`` if set, else ``MLFLOW_TRACKING_URI`` if set,
else a SQLite file ``mlflow.db`` under ``cfg.paths.root`` (artifacts under ``mlartifacts/`` beside it), which
``mlflow ui --backend-store-uri sqlite:///mlflow.db`` shows. ``tracking.enabled=false`` turns it off.

Tracking never costs a result: if MLflow fails (server down, store locked, bad URI), the stage goes on, its
files are still written, and one line says that tracking failed.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rich.console import Console

from idc.config import Config, flatten, to_dict

_err = Console(stderr=True)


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


class Run:
    """A handle on the active MLflow run; every method is a no-op once tracking is off or has failed."""

    def __init__(self, mlflow_module=None, run_id: str | None = None, experiment_id: str | None = None):
        self._mlflow = mlflow_module
        self.run_id = run_id
        self.experiment_id = experiment_id
        self.failed: str | None = None

    @property
    def active(self) -> bool:
        return self._mlflow is not None and self.failed is None

    def _call(self, fn_name: str, *args, **kwargs) -> None:
        if not self.active:
            return
        try:
            getattr(self._mlflow, fn_name)(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - tracking must never break a stage
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        self.failed = " ".join(str(exc).split())[:300]
        _err.print(f"[yellow]warning: MLflow tracking failed ({self.failed}); results are still written.")

    def log_params(self, params: dict[str, Any]) -> None:
        clean = {k: (str(v)[:500]) for k, v in params.items()}
        items = list(clean.items())
        for i in range(0, len(items), 100):
            self._call("log_params", dict(items[i : i + 100]))

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        vals = {}
        for k, v in metrics.items():
            try:
                vals[k] = float(v)
            except (TypeError, ValueError):
                continue
        if vals:
            self._call("log_metrics", vals, step=step)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        if Path(path).exists():
            self._call("log_artifact", str(path), artifact_path=artifact_path)

    def log_artifacts(self, directory: str | Path, artifact_path: str | None = None) -> None:
        if Path(directory).is_dir():
            self._call("log_artifacts", str(directory), artifact_path=artifact_path)

    def set_tags(self, tags: dict[str, Any]) -> None:
        self._call("set_tags", {k: str(v) for k, v in tags.items()})


def _check_sqlite(uri: str) -> None:
    """Open a ``sqlite:///`` store once with the stdlib before MLflow does: MLflow retries a store it cannot
    open ten times with exponential back-off (about 100 s, hard-coded in mlflow/store/db/utils.py), which
    would stall the stage; here a bad path (a directory, no permission, not a database) fails at once."""
    import sqlite3

    path = uri[len("sqlite:///"):]
    if not path or path == ":memory:" or not Path(path).parent.is_dir():
        return  # MLflow creates missing parent directories itself
    con = sqlite3.connect(path, timeout=5)
    try:
        con.execute("PRAGMA schema_version").fetchone()
    finally:
        con.close()


def _quiet_logs() -> None:
    for name in ("alembic", "mlflow", "urllib3", "git"):
        logging.getLogger(name).setLevel(logging.WARNING)


@contextlib.contextmanager
def start_run(cfg: Config, stage: str, run_name: str | None = None, tags: dict | None = None) -> Iterator[Run]:
    """Open one MLflow run for a stage call, log the flattened resolved config as params and tags
    (git commit, stage, profile, DVC stage, runner); yield a :class:`Run`. Nested under ``IDC_PARENT_RUN_ID``
    if set. The run ends FINISHED, or FAILED if the body raises (the exception propagates)."""
    if not cfg.tracking.enabled:
        yield Run()
        return
    # Fail fast instead of retrying for minutes when a tracking server is down.
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "1")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    run = Run()
    started = False
    try:
        _quiet_logs()
        import mlflow

        uri = tracking_uri(cfg)
        if uri.startswith("sqlite:///"):
            _check_sqlite(uri)
        mlflow.set_tracking_uri(uri)
        exp = mlflow.get_experiment_by_name(cfg.tracking.experiment)
        if exp is None:
            art = None
            if uri.startswith("sqlite:"):
                art = (Path(cfg.paths.root) / "mlartifacts").resolve().as_uri()
            exp_id = mlflow.create_experiment(cfg.tracking.experiment, artifact_location=art)
        else:
            exp_id = exp.experiment_id
        parent = os.environ.get("IDC_PARENT_RUN_ID")
        all_tags = {
            "idc.stage": stage,
            "idc.profile": cfg.profile_name,
            "idc.dvc_stage": dvc_stage(stage),
            "idc.runner": runner(),
            "mlflow.source.git.commit": git_commit(),
            **({"mlflow.parentRunId": parent} if parent else {}),
            **(tags or {}),
        }
        active = mlflow.start_run(experiment_id=exp_id, run_name=run_name or stage, tags=all_tags)
        started = True
        run = Run(mlflow, active.info.run_id, exp_id)
        run.log_params(flatten(to_dict(cfg)))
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
            except Exception as exc:  # noqa: BLE001
                if run.active:
                    run._fail(exc)
