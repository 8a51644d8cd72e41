"""idc/tracking.py on a temp SQLite store, in process: tags (git commit, stage, profile, DVC stage, runner),
params = the flattened resolved config, nesting under IDC_PARENT_RUN_ID, FINISHED/FAILED status, and a
store that fails (the stage goes on, one warning line)."""

from __future__ import annotations

import pytest

from idc import tracking
from idc.config import flatten, load_config, to_dict


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """One SQLite store for the module (creating its tables takes seconds); each test uses its own experiment."""
    return tmp_path_factory.mktemp("mlflow")


@pytest.fixture
def cfg_for(store, request, monkeypatch):
    for var in ("MLFLOW_TRACKING_URI", "IDC_PARENT_RUN_ID", "DVC_STAGE", "IDC_PIPELINE_STAGE"):
        monkeypatch.delenv(var, raising=False)

    def make(*extra):
        return load_config([f"paths.root={store}", "tracking.enabled=true", "profile=quick",
                            f"tracking.experiment={request.node.name}", *extra])

    return make


def _client(cfg):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=tracking.tracking_uri(cfg))


def _runs(cfg):
    client = _client(cfg)
    exp = client.get_experiment_by_name(cfg.tracking.experiment)
    return client.search_runs([exp.experiment_id], order_by=["attributes.start_time ASC"])


def test_dvc_stage_name_comes_from_dvc_then_the_pipeline_then_the_stage(monkeypatch):
    monkeypatch.delenv("DVC_STAGE", raising=False)
    monkeypatch.delenv("IDC_PIPELINE_STAGE", raising=False)
    assert (tracking.dvc_stage("rl"), tracking.runner()) == ("rl", "cli")
    monkeypatch.setenv("IDC_PIPELINE_STAGE", "rl@idc")
    assert (tracking.dvc_stage("rl"), tracking.runner()) == ("rl@idc", "pipeline")
    monkeypatch.setenv("DVC_STAGE", "rl@adm_rl")
    assert (tracking.dvc_stage("rl"), tracking.runner()) == ("rl@adm_rl", "dvc")


def test_a_stage_run_has_the_resolved_config_tags_and_step_metrics(cfg_for, monkeypatch):
    cfg = cfg_for("seed=5")
    monkeypatch.setenv("DVC_STAGE", "rl@idc_sran")
    with tracking.start_run(cfg, "rl", run_name="idc_sran-eth-random_walk") as run:
        for i in range(3):
            run.log_metrics({"rl/tar": -10.0 + i, "rl/note": "not a number"}, step=i)
    assert run.active and run.failed is None
    (r,) = _runs(cfg)
    assert r.info.status == "FINISHED" and r.info.run_name == "idc_sran-eth-random_walk"
    flat = {k: str(v)[:500] for k, v in flatten(to_dict(cfg)).items()}
    assert r.data.params == flat
    assert r.data.params["seed"] == "5" and r.data.params["profile_name"] == "quick"
    tags = r.data.tags
    assert tags["idc.stage"] == "rl" and tags["idc.profile"] == "quick"
    assert tags["idc.dvc_stage"] == "rl@idc_sran" and tags["idc.runner"] == "dvc"
    assert tags["mlflow.source.git.commit"] == tracking.git_commit()
    assert "mlflow.parentRunId" not in tags
    history = _client(cfg).get_metric_history(r.info.run_id, "rl/tar")
    assert [(m.step, m.value) for m in history] == [(0, -10.0), (1, -9.0), (2, -8.0)]
    assert "rl/note" not in r.data.metrics


def test_a_stage_run_nests_under_the_pipeline_parent(cfg_for, monkeypatch):
    cfg = cfg_for()
    with tracking.start_run(cfg, "pipeline", run_name="pipeline-quick") as parent:
        pass
    monkeypatch.setenv("IDC_PARENT_RUN_ID", parent.run_id)
    monkeypatch.setenv("IDC_PIPELINE_STAGE", "eval")
    with tracking.start_run(cfg, "eval"):
        pass
    p, child = _runs(cfg)
    assert p.info.run_id == parent.run_id
    assert child.data.tags["mlflow.parentRunId"] == parent.run_id
    assert child.data.tags["idc.dvc_stage"] == "eval" and child.data.tags["idc.runner"] == "pipeline"
    assert p.info.experiment_id == child.info.experiment_id == parent.experiment_id


def test_a_failing_stage_ends_its_run_failed_and_raises(cfg_for):
    cfg = cfg_for()
    with pytest.raises(ZeroDivisionError), tracking.start_run(cfg, "goed") as run:
        run.log_metrics({"goed/rows": 3})
        1 / 0  # noqa: B018
    (r,) = _runs(cfg)
    assert r.info.status == "FAILED" and r.data.metrics == {"goed/rows": 3.0}


def test_a_broken_store_costs_one_warning_and_nothing_else(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    (tmp_path / "not_a_db").mkdir()
    cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=true",
                       f"tracking.uri=sqlite:///{tmp_path / 'not_a_db'}"])  # a directory: sqlite cannot open it
    with tracking.start_run(cfg, "goed") as run:
        run.log_metrics({"goed/rows": 3})
        run.log_artifacts(tmp_path)
        done = True
    assert done and not run.active
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert err.count("MLflow tracking failed") == 1 and "results are still written" in err


def test_tracking_off_touches_no_store(tmp_path):
    cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=false"])
    with tracking.start_run(cfg, "goed") as run:
        run.log_metrics({"goed/rows": 3})
    assert not run.active and run.run_id is None
    assert not (tmp_path / "mlflow.db").exists() and not (tmp_path / "mlartifacts").exists()
