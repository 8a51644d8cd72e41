"""idc/tracking.py on a temp SQLite store, in process: tags (git commit, stage, profile, DVC stage, runner),
params = the flattened resolved config, nesting under IDC_PARENT_RUN_ID, FINISHED/FAILED status, and a
store that fails (the stage goes on, one warning line)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import socket
import threading
import time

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
    assert r.info.status == "FINISHED" and r.info.run_name.startswith("idc_sran-eth-random_walk-quick-")
    flat = {k: str(v)[:500] for k, v in flatten(to_dict(cfg)).items()}
    assert r.data.params == flat
    assert r.data.params["seed"] == "5" and r.data.params["profile_name"] == "quick"
    tags = r.data.tags
    assert tags["idc.stage"] == "rl" and tags["idc.profile"] == "quick"
    assert tags["idc.dvc_stage"] == "rl@idc_sran" and tags["idc.runner"] == "dvc"
    assert tags["mlflow.source.git.commit"] == tracking.git_commit()
    assert tags["idc.git.dirty"] == tracking.git_dirty() and tags["idc.git.dirty"] in {"true", "false"}
    assert tags["idc.config_hash"] == tracking.config_hash(cfg)
    assert "mlflow.parentRunId" not in tags
    assert {a.path for a in _client(cfg).list_artifacts(r.info.run_id)} == {"config.yaml"}
    # in process (not an idc command) the run starts when start_run is called, not when the process did
    assert r.info.start_time > tracking.process_start_ms()
    monkeypatch.setattr("sys.argv", ["/venv/bin/idc", "rl", "train"])  # an idc command: from its start
    monkeypatch.setattr(tracking, "_started", [])  # (its first run)
    assert tracking.run_start_ms() == tracking.process_start_ms()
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
    runs = {r.data.tags["idc.stage"]: r for r in _runs(cfg)}
    p, child = runs["pipeline"], runs["eval"]
    assert p.info.run_id == parent.run_id
    assert child.data.tags["mlflow.parentRunId"] == parent.run_id
    assert child.data.tags["idc.dvc_stage"] == "eval" and child.data.tags["idc.runner"] == "pipeline"
    assert p.info.experiment_id == child.info.experiment_id == parent.experiment_id


def test_a_run_by_hand_has_the_standard_tags_and_no_dvc_stage(cfg_for, monkeypatch):
    """MLflow's source and user tags (the UI's Source and Created-by columns); ``make shipped``'s eval, run
    by hand, claims no DVC stage; the pipeline's own run says ``pipeline``, as its children do; the
    experiment opens on the Runs page of MLflow 3's UI."""
    import getpass

    cfg = cfg_for()
    monkeypatch.setattr("sys.argv", ["/venv/bin/idc", "eval", "paths.outputs=outputs/shipped"])
    with tracking.start_run(cfg, "eval"):
        pass
    with tracking.start_run(cfg, "pipeline"):
        pass
    runs = {r.data.tags["idc.stage"]: r for r in _runs(cfg)}
    tags = runs["eval"].data.tags
    assert tags["mlflow.source.name"] == "idc eval" and tags["mlflow.source.type"] == "LOCAL"
    assert tags["mlflow.user"] == getpass.getuser() and tags["mlflow.runName"] == runs["eval"].info.run_name
    assert tags["mlflow.source.git.commit"] == tracking.git_commit() != "unknown"
    assert tags["idc.runner"] == "cli" and "idc.dvc_stage" not in tags
    assert runs["pipeline"].data.tags["idc.runner"] == "pipeline"
    exp = _client(cfg).get_experiment_by_name(cfg.tracking.experiment)
    assert exp.tags["mlflow.experimentKind"] == "custom_model_development"


def test_the_long_stages_run_mlflows_system_metrics_monitor(cfg_for):
    from mlflow.tracking.fluent import run_id_to_system_metrics_monitor as monitors

    cfg = cfg_for()
    with tracking.start_run(cfg, "rl", system_metrics=True) as run:
        assert run.run_id in monitors
    with tracking.start_run(cfg, "goed") as other:
        assert other.run_id not in monitors
    assert run.run_id not in monitors  # stopped with its run


def test_non_finite_metrics_are_not_logged(cfg_for):
    """A NaN the run page would hide and a logged model would store as 0.0 is missing in both places."""
    cfg = cfg_for()
    with tracking.start_run(cfg, "rl") as run:
        run.log_metrics({"summary/rl/a": 1.5, "summary/rl/b": float("nan"), "summary/rl/c": float("inf"),
                         "summary/rl/d": True, "summary/rl/e": "text"})
    (r,) = _runs(cfg)
    assert r.data.metrics == {"summary/rl/a": 1.5}


def test_eval_metrics_split_by_policy():
    flat = {"eval/bare/eth/idc_sran/completion_rate": 0.5, "eval/bare/eth/oracle/completion_rate": 1.0,
            "eval/bare/eth/peak_acceleration_ratio": 0.7, "eval/wall_time_s": 3.0,
            "eval/bare/eth/adm_rl/completion_rate": 0.25}
    rest, per = tracking.split_by_policy(flat, ["idc_sran", "adm_rl", "idc"])
    assert per == {"idc_sran": {"eval/bare/eth/idc_sran/completion_rate": 0.5},
                   "adm_rl": {"eval/bare/eth/adm_rl/completion_rate": 0.25}, "idc": {}}
    assert rest == {"eval/bare/eth/oracle/completion_rate": 1.0, "eval/bare/eth/peak_acceleration_ratio": 0.7,
                    "eval/wall_time_s": 3.0}


def test_a_stage_run_inside_another_in_process_nests_under_it(cfg_for):
    """idc rl sweep on Ray evaluates inside its own open run: the evaluation's run nests under it, and the
    sweep's run is the active one again afterwards (it logs its metrics last)."""
    import mlflow

    cfg = cfg_for()
    with tracking.start_run(cfg, "sweep", run_name="sweep-x") as outer:
        with tracking.start_run(cfg, "eval") as inner:
            assert inner.active and inner.run_id != outer.run_id
        assert mlflow.active_run().info.run_id == outer.run_id
        outer.log_metrics({"sweep/after_eval": 1.0})
    runs = {r.data.tags["idc.stage"]: r for r in _runs(cfg)}
    assert runs["eval"].data.tags["mlflow.parentRunId"] == outer.run_id
    assert "mlflow.parentRunId" not in runs["sweep"].data.tags
    assert runs["sweep"].data.metrics["sweep/after_eval"] == 1.0
    assert {r.info.status for r in runs.values()} == {"FINISHED"} and mlflow.active_run() is None


def test_a_run_leaves_no_tracking_uri_in_the_environment(cfg_for, tmp_path):
    """MLflow 3's set_tracking_uri exports MLFLOW_TRACKING_URI; a later stage of the same process with another
    paths.root (a notebook, a test, a subprocess it starts) must still log to its own store."""
    import os

    with tracking.start_run(cfg_for(), "goed"):
        pass
    assert "MLFLOW_TRACKING_URI" not in os.environ
    other = load_config([f"paths.root={tmp_path}", "tracking.enabled=true", "profile=quick"])
    assert tracking.tracking_uri(other) == f"sqlite:///{(tmp_path / 'mlflow.db').resolve()}"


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


def test_run_names_are_distinct_and_name_profile_and_config():
    cfg = load_config(["profile=quick", "seed=3"])
    other = load_config(["profile=quick", "seed=4"])
    a = tracking.run_label(cfg, "eval")
    assert re.fullmatch(r"eval-quick-[0-9a-f]{6}-\d{4}-\d{6}", a)
    assert tracking.config_hash(cfg) != tracking.config_hash(other)
    assert tracking.config_hash(cfg) == tracking.config_hash(load_config(["profile=quick", "seed=3",
                                                                          "tracking.experiment=other"]))


def test_the_pipeline_profile_tags_every_stage(monkeypatch, tmp_path):
    cfg = load_config([])  # goed's config: no profile
    for var in ("IDC_PIPELINE_PROFILE", "DVC_STAGE", "DVC_ROOT"):
        monkeypatch.delenv(var, raising=False)
    assert tracking.pipeline_profile(cfg) == "default"
    monkeypatch.setenv("IDC_PIPELINE_PROFILE", "quick")  # idc pipeline profile=quick
    assert tracking.pipeline_profile(cfg) == "quick"
    monkeypatch.delenv("IDC_PIPELINE_PROFILE")
    (tmp_path / "params.yaml").write_text("profile: paper\n")  # dvc repro: the profile of params.yaml
    monkeypatch.setenv("DVC_STAGE", "goed")
    monkeypatch.setenv("DVC_ROOT", str(tmp_path))
    assert tracking.pipeline_profile(cfg) == "paper"


def test_lineage_tags_name_the_file_its_hash_and_its_run(tmp_path):
    (tmp_path / "policy.pt").write_bytes(b"weights")
    tags = tracking.lineage_tags("idc.policy.x", tmp_path / "policy.pt")
    assert tags == {"idc.policy.x.path": str(tmp_path / "policy.pt"),
                    "idc.policy.x.sha256": hashlib.sha256(b"weights").hexdigest(), "idc.policy.x.run_id": "none"}
    tracking.write_run_record(tmp_path, tracking.Run(object(), "abc", "1", "sqlite:///x"), "rl", timings={"s": 1})
    assert tracking.lineage_tags("p", tmp_path / "policy.pt")["p.run_id"] == "abc"
    record = json.loads((tmp_path / "run.json").read_text())
    assert record["stage"] == "rl" and record["timings"] == {"s": 1} and record["mlflow_experiment_id"] == "1"


class _SilentServer:
    """A TCP server that accepts connections and never answers (a hung tracking server); counts them."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.accepted, self.conns, self.stop = 0, [], threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.sock.getsockname()[1]}"

    def _serve(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.accepted += 1
            self.conns.append(conn)

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        for c in self.conns:
            c.close()
        self.sock.close()


def test_a_server_that_never_answers_is_tried_once(monkeypatch, tmp_path, capsys):
    """TROUBLESHOOTING promises one try with a 10 s timeout: idc sets no retry (unless the user set one), so a
    hung server sees exactly one request and the stage goes on with one warning. (The timeout is cut to 1 s
    here to keep the test short; the number of tries is what is checked, not a time.)"""
    for var in ("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_TIMEOUT"):
        monkeypatch.setenv(var, "x")  # recorded, so that the teardown removes what start_run sets
        monkeypatch.delenv(var)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "1")
    server = _SilentServer()
    try:
        cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=true", f"tracking.uri={server.url}"])
        with tracking.start_run(cfg, "goed") as run:
            run.log_metrics({"goed/rows": 3})
            run.log_artifacts(tmp_path)
        assert not run.active
        assert os.environ["MLFLOW_HTTP_REQUEST_MAX_RETRIES"] == "0"
        time.sleep(0.5)  # let the accept loop see any late retry
        assert server.accepted == 1
    finally:
        server.close()
    err = " ".join(capsys.readouterr().err.split())
    assert err.count("MLflow tracking failed") == 1


def _first_run(uri: str, root: str, barrier, queue) -> None:
    import mlflow  # noqa: F401 - imported before the barrier, so that both processes open the store at once

    from idc import tracking as trk
    from idc.config import load_config as load

    cfg = load([f"paths.root={root}", "tracking.enabled=true", f"tracking.uri={uri}"])
    barrier.wait(timeout=120)
    with trk.start_run(cfg, "goed") as run:
        run.log_metrics({"goed/rows": 1})
    queue.put((run.run_id, run.failed))


@pytest.mark.slow
def test_two_first_runs_on_a_fresh_store_both_get_their_run(tmp_path, monkeypatch):
    """Two stages start at the same moment on a store that does not exist yet: both create their run (without
    the store lock, one of them lost it to the table creation race: duplicate column name: step)."""
    import multiprocessing as mp

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_first_run, args=(uri, str(tmp_path), barrier, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=300) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert [failed for _, failed in results] == [None, None], results
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    runs = client.search_runs([client.get_experiment_by_name("idc").experiment_id])
    assert {r.info.run_id for r in runs} == {rid for rid, _ in results}
    assert {r.info.status for r in runs} == {"FINISHED"}
