"""``idc pipeline``: every stage as its own process, their MLflow runs nested under one parent run that ends
FINISHED (all stages succeeded) or FAILED (a stage failed: the pipeline stops there, one-line error, exit 1)."""

from __future__ import annotations

import pytest

from idc.config import load_config
from idc.stages import pipeline, rl
from tests.conftest import TINY  # everything as small as the stages allow: this checks the orchestration

NO_PARENT = {"MLFLOW_TRACKING_URI": "", "IDC_PARENT_RUN_ID": "", "DVC_STAGE": "", "IDC_PIPELINE_STAGE": ""}


def _runs(root):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{root / 'mlflow.db'}")
    exp = client.get_experiment_by_name("idc")
    return client, client.search_runs([exp.experiment_id], order_by=["attributes.start_time ASC"])


def test_split_profile_takes_the_last_profile_out():
    assert pipeline.split_profile(["seed=1", "profile=quick", "profile=paper"]) == ("paper", ["seed=1"])
    assert pipeline.split_profile(["seed=1"]) == ("default", ["seed=1"])
    stage = pipeline.STAGES[0]
    assert pipeline.stage_command(stage, "quick", ["seed=1"]) == [*stage.args, "seed=1"]  # fetch: no profile


@pytest.mark.slow
def test_the_whole_pipeline_runs_under_one_parent_run(cli):
    proc = cli("pipeline", *TINY, tracking=True, env=NO_PARENT, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    root = cli.root
    assert (root / "outputs/eval/table.md").is_file()
    for s in pipeline.STAGES:
        if s.name.startswith("rl@"):  # each variant's policy, where its config puts it
            cfg = load_config([*s.args[2:], *TINY, f"paths.root={root}", "tracking.enabled=false"])
            assert (rl.out_dir(cfg) / "policy.pt").is_file(), s.name
    out = " ".join(proc.stdout.split())
    assert "idc pipeline: 7 stages (profile quick)" in out
    assert f"mlflow ui --backend-store-uri sqlite:///{root / 'mlflow.db'}" in out
    assert all(f"ok {s.name} in" in proc.stderr for s in pipeline.STAGES)

    client, runs = _runs(root)
    (parent,) = [r for r in runs if r.data.tags["idc.stage"] == "pipeline"]
    children = [r for r in runs if r is not parent]
    assert parent.info.status == "FINISHED" and parent.info.run_name == "pipeline-quick"
    assert parent.data.params["irl.rounds"] == "1" and parent.data.params["paths.root"] == str(root)
    assert {f"pipeline/seconds/{s.name.replace('@', '.')}" for s in pipeline.STAGES} < set(parent.data.metrics)
    assert {a.path for a in client.list_artifacts(parent.info.run_id)} == {"table.md", "metrics.json"}
    # fetch logs no run; every other stage one, nested, named by its DVC stage
    assert [r.data.tags["idc.dvc_stage"] for r in children] == [s.name for s in pipeline.STAGES[1:]]
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent.info.run_id}
    assert {r.info.status for r in children} == {"FINISHED"}
    assert {r.data.tags["idc.runner"] for r in children} == {"pipeline"}
    # goed takes no profile (as in dvc.yaml: no profile changes it); every other stage ran the quick one
    assert {r.data.tags["idc.dvc_stage"]: r.data.params["profile_name"] for r in children} == {
        s.name: "quick" if s.profiled else "default" for s in pipeline.STAGES[1:]}


@pytest.mark.slow
def test_a_failing_stage_stops_the_pipeline_and_fails_the_parent(cli, tmp_path):
    proc = cli("pipeline", *TINY, f"data.source={tmp_path / 'nowhere'}", tracking=True, env=NO_PARENT)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: stage fetch failed (exit 1)"), proc.stderr[-2000:]
    assert "[2/7]" not in proc.stderr and not (cli.root / "data" / "goed").exists()
    _, runs = _runs(cli.root)
    assert [(r.data.tags["idc.stage"], r.info.status) for r in runs] == [("pipeline", "FAILED")]
