"""MLflow's own conventions for the runs of :mod:`idc.tracking`: the standard source tags, logged models at
the selected iterate with their metrics, model and run lineage, and which metrics go to which model.

Tracking code (with :mod:`idc.tracking`, the only modules that import mlflow), called with the ``mlflow``
module of an active run; every function may raise, and :class:`idc.tracking.Run` turns a failure into its
one-line warning.

* Standard tags (:func:`standard_tags`): ``mlflow.source.name`` (the idc command, e.g. ``idc rl train``),
  ``mlflow.source.type`` (``LOCAL``), ``mlflow.user`` and what MLflow's own context providers add
  (``mlflow.source.git.*``), so the UI's Source and Created-by columns show; the commit is the project's.
* Logged models (``mlflow.pytorch.log_model(step=)``): MLflow copies the run's metrics logged at ``step``
  to the model, so a model is logged at its selected iterate (the last IRL round; the RL iterate
  ``policy.pt`` holds) and its one-value summaries are then logged linked to it (``model_id=``).
* Lineage: a run takes the models it reads as inputs (``LoggedModelInput``): RL the reward model, eval
  every policy it evaluates, whose results it logs linked to each policy's model; IRL finds the GOED run
  by the sha256 its output file is tagged with (:data:`GOED_SHA_TAG`).
* Non-finite values are never logged (:func:`finite`): the run page hides a NaN and a logged model stores
  it as 0.0, so a missing value is missing in both places.
"""

from __future__ import annotations

import contextlib
import getpass
import json
import logging
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

from rich.console import Console

_err = Console(stderr=True, highlight=False, emoji=False, markup=True, soft_wrap=True)

#: the sidecar of a stage folder: MLflow run id, git commit, timings (not a DVC dependency of anything)
RUN_RECORD = "run.json"


def file_sha256(path: str | Path) -> str:
    """:func:`idc.io.sha256` of ``path``."""
    from idc.io import sha256

    return sha256(path)


def read_run_record(folder: str | Path) -> dict:
    """The run record of a stage folder, ``{}`` if it has none (a shipped model, an older run)."""
    try:
        return json.loads((Path(folder) / RUN_RECORD).read_text())
    except (OSError, ValueError):
        return {}


#: the tag of the GOED run naming the sha256 of the goed.parquet it wrote (IRL finds its GOED run by it)
GOED_SHA_TAG = "idc.output.goed.sha256"

#: the experiment tag that makes MLflow 3's UI open an experiment on Model training -> Runs, not GenAI
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}


#: the query that makes MLflow 3's UI show its Model training pages (its sidebar's toggle), not GenAI's
ML_WORKFLOW = "workflowType=machine_learning"


def runs_page(experiment_id: str) -> str:
    """The UI route of an experiment's Runs page (Model training -> Runs)."""
    return f"#/experiments/{experiment_id}/runs?{ML_WORKFLOW}"


def finite(metrics: dict[str, Any]) -> dict[str, float]:
    """The entries of ``metrics`` that are finite numbers (bools and strings left out), as floats."""
    out = {}
    for k, v in metrics.items():
        if isinstance(v, bool):
            continue
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            out[k] = f
    return out


def source_name(stage: str) -> str:
    """What ran, for ``mlflow.source.name``: ``idc <command words>`` of an ``idc`` process (``idc rl train``,
    ``idc pipeline``), else ``idc <stage>`` (a stage called in process)."""
    words = []
    for a in sys.argv[1:3]:
        if "=" in a or a.startswith("-"):
            break
        words.append(a)
    arg0 = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    is_cli = arg0 == "idc" or (arg0 == "__main__.py" and os.path.basename(os.path.dirname(sys.argv[0])) == "idc")
    return "idc " + " ".join(words) if is_cli and words else f"idc {stage}"


def standard_tags(stage: str, commit: str) -> dict[str, str]:
    """MLflow's standard run tags (its context providers' ``mlflow.user``, ``mlflow.source.*``, git tags),
    with the idc command as ``mlflow.source.name`` and ``commit`` as ``mlflow.source.git.commit``."""
    tags: dict[str, str] = {}
    with contextlib.suppress(Exception):  # a context provider failing leaves the tags below
        from mlflow.tracking.context.registry import resolve_tags

        tags.update(resolve_tags())
    tags.setdefault("mlflow.user", _user())
    tags["mlflow.source.type"] = "LOCAL"
    tags["mlflow.source.name"] = source_name(stage)
    tags["mlflow.source.git.commit"] = commit
    return {k: str(v) for k, v in tags.items()}


def _user() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001
        return "unknown"


def model_of_run(mlflow, run_id: str) -> str | None:
    """The id of the (first) model that run ``run_id`` logged, ``None`` if it logged none or is not in the
    active store."""
    from mlflow.tracking import MlflowClient

    run = MlflowClient().get_run(run_id)
    outs = run.outputs.model_outputs if run.outputs else []
    return outs[0].model_id if outs else None


def log_model_inputs(mlflow, model_ids: list[str]) -> None:
    """Log ``model_ids`` as inputs of the active run (``LoggedModelInput``), through the client: the fluent
    ``mlflow.log_inputs(models=)`` refuses stores other than Databricks', while the client's is what
    ``mlflow.log_metrics(model_id=)`` itself uses on any store."""
    from mlflow.entities import LoggedModelInput
    from mlflow.tracking import MlflowClient

    if model_ids:
        MlflowClient().log_inputs(mlflow.active_run().info.run_id, models=[LoggedModelInput(m) for m in model_ids])


def find_goed_run(mlflow, experiment_id: str, sha: str) -> str | None:
    """The latest run of the experiment tagged ``GOED_SHA_TAG = sha`` (the GOED build that wrote the file)."""
    from mlflow.tracking import MlflowClient

    found = MlflowClient().search_runs([experiment_id], filter_string=f"tags.`{GOED_SHA_TAG}` = '{sha}'",
                                       order_by=["attributes.start_time DESC"], max_results=1)
    return found[0].info.run_id if found else None


def split_by_policy(flat: dict[str, float], policies: list[str]) -> tuple[dict[str, float], dict[str, dict]]:
    """Split eval metrics ``eval/<condition>/<scene>/<policy>/<metric>`` into the ones of no policy (the
    oracle's, the peak-acceleration ratios, timings) and ``{policy: its metrics}`` for ``policies``."""
    per: dict[str, dict[str, float]] = {p: {} for p in policies}
    rest: dict[str, float] = {}
    for k, v in flat.items():
        parts = k.split("/")
        if len(parts) == 5 and parts[0] == "eval" and parts[3] in per:
            per[parts[3]][k] = v
        else:
            rest[k] = v
    return rest, per


def _dataset(name: str, path: str | Path, sha: str, df=None):
    """An ``mlflow.data`` dataset of a local file: from ``df`` (schema, rows) or, without it, its source and
    hash only."""
    import mlflow.data

    source = str(Path(path).resolve())
    if df is not None:
        return mlflow.data.from_pandas(df, source=source, name=name)
    from mlflow.data.meta_dataset import MetaDataset
    from mlflow.data.sources import LocalArtifactDatasetSource

    return MetaDataset(LocalArtifactDatasetSource(source), name=name, digest=sha[:16])


class Run:
    """A handle on the active MLflow run; every method is a no-op once tracking is off or has failed."""

    def __init__(self, mlflow_module=None, run_id: str | None = None, experiment_id: str | None = None,
                 uri: str | None = None):
        self._mlflow = mlflow_module
        self.run_id = run_id
        self.experiment_id = experiment_id
        self.uri = uri
        self.failed: str | None = None
        self.datasets: dict[str, Any] = {}  # the input datasets logged, by name (metrics link to them)
        self.models: dict[str, str] = {}  # the model ids logged, by kind (``policy``, ``reward``)

    @property
    def active(self) -> bool:
        return self._mlflow is not None and self.failed is None

    def _call(self, fn_name: str, *args, **kwargs):
        if not self.active:
            return None
        try:
            return getattr(self._mlflow, fn_name)(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - tracking must never break a stage
            self._fail(exc)
            return None

    def _fail(self, exc: BaseException) -> None:
        self.failed = " ".join(str(exc).split())[:300]
        from rich.markup import escape


        _err.print(f"[yellow]warning: MLflow tracking failed ({escape(self.failed)}); results are still written.")

    def log_params(self, params: dict[str, Any]) -> None:
        clean = {k: (str(v)[:500]) for k, v in params.items()}
        items = list(clean.items())
        for i in range(0, len(items), 100):
            self._call("log_params", dict(items[i : i + 100]))

    def log_metrics(self, metrics: dict[str, float], step: int | None = None, model: str | None = None,
                    dataset: str | None = None) -> None:
        """Log the finite numbers of ``metrics`` (NaN, inf, bools and strings are left out: missing on the run
        page and on the model alike) at ``step``, linked to the model logged as ``model`` (a kind, or a
        model id) and the input dataset logged as ``dataset``."""
        vals = finite(metrics)
        if not vals:
            return
        extra = {}
        if model:
            extra["model_id"] = self.models.get(model, model)
        if dataset and dataset in self.datasets:
            extra["dataset"] = self.datasets[dataset]
        self._call("log_metrics", vals, step=step, **extra)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        if Path(path).exists():
            self._call("log_artifact", str(path), artifact_path=artifact_path)

    def log_artifacts(self, directory: str | Path, artifact_path: str | None = None) -> None:
        if Path(directory).is_dir():
            self._call("log_artifacts", str(directory), artifact_path=artifact_path)

    def log_text(self, text: str, artifact_file: str) -> None:
        self._call("log_text", text, artifact_file)

    def set_tags(self, tags: dict[str, Any]) -> None:
        self._call("set_tags", {k: str(v) for k, v in tags.items()})

    def log_dataset(self, name: str, path: str | Path, context: str, df=None) -> None:
        """Log an input dataset (``mlflow.data``) with the sha256 of its file as the input's ``sha256`` tag and
        as the run tag ``idc.input.<name>.sha256``. ``df`` (a DataFrame of the file's rows) gives MLflow the
        schema and row count; without it only the source and the hash are recorded."""
        if not self.active:
            return

        try:
            sha = file_sha256(path)
            with warnings.catch_warnings():
                # "can be interpreted in multiple ways" (both are local files); the schema's integer-column hint
                warnings.simplefilter("ignore")
                ds = _dataset(name, path, sha, df)
                self._mlflow.log_input(ds, context=context, tags={"sha256": sha})
            self.datasets[name] = ds
            self._mlflow.set_tags({f"idc.input.{name}.sha256": sha, f"idc.input.{name}.path": str(path)})
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)

    def log_model(self, module, name: str, input_example, kind: str | None = None, step: int = 0) -> str | None:
        """Log a torch module as the MLflow model ``name`` (``mlflow.pytorch``; e.g. ``policy-idc_sran``) with
        ``input_example`` (which also gives its signature), at ``step``: the selected iterate, whose metrics
        MLflow copies to the model. Returns its model URI (also the run tag ``idc.model.<kind>``), loadable
        with ``mlflow.pytorch.load_model``; ``kind`` (default ``name``) names it for :meth:`log_metrics`.
        The requirements are given, not inferred (inference runs the model in a subprocess)."""
        if not self.active:
            return None
        kind = kind or name
        try:
            import mlflow.pytorch
            import torch

            quiet = logging.getLogger("mlflow.pytorch")  # "pickle ... requires caution": idc's own files
            level = quiet.level
            quiet.setLevel(logging.ERROR)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    info = mlflow.pytorch.log_model(
                        module, name=name, input_example=input_example, serialization_format="pickle",
                        pip_requirements=[f"torch=={torch.__version__.split('+')[0]}"], step=int(step),
                        tags={"idc.kind": kind, **self._source_tags()})
            finally:
                quiet.setLevel(level)
            self._mlflow.set_tag(f"idc.model.{kind}", info.model_uri)
            self.models[kind] = info.model_id
            return info.model_uri
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)
            return None

    def _source_tags(self) -> dict[str, str]:
        """The run's ``mlflow.source.*`` tags, for its models (MLflow would name the script, ``__main__.py``)."""
        try:
            tags = self._mlflow.active_run().data.tags
        except Exception:  # noqa: BLE001
            return {}
        return {k: v for k, v in tags.items() if k.startswith("mlflow.source.")}

    def input_model(self, path: str | Path) -> str | None:
        """Log the MLflow model of the run that wrote ``path`` (its folder's run record) as an input of this
        run (``LoggedModelInput``) and return its id; ``None`` (nothing logged) if that run was tracked in
        another store, or not at all (a shipped model)."""
        if not self.active:
            return None

        rec = read_run_record(Path(path).parent)
        if not rec.get("mlflow_run_id") or rec.get("tracking_uri") != self.uri:
            return None
        try:
            model_id = model_of_run(self._mlflow, rec["mlflow_run_id"])
            if model_id:
                log_model_inputs(self._mlflow, [model_id])
            return model_id
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)
            return None

    def tag_goed_run(self, path: str | Path) -> None:
        """Tag the GOED run that wrote ``path`` (found by its :data:`GOED_SHA_TAG`) as
        ``idc.goed.run_id`` (``none`` if not in this store), with ``idc.goed.sha256`` and ``idc.goed.path``."""
        if not self.active:
            return

        try:
            sha = file_sha256(path)
            run_id = find_goed_run(self._mlflow, self.experiment_id, sha)
            self._mlflow.set_tags({"idc.goed.run_id": run_id or "none", "idc.goed.sha256": sha,
                                   "idc.goed.path": str(path)})
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)
