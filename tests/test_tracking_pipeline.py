"""``idc pipeline``: every stage as its own process, their MLflow runs nested under one parent run that ends
FINISHED (all stages succeeded) or FAILED (a stage failed: the pipeline stops there, one-line error, exit 1).

The MLflow store after one pipeline run (:func:`tests.conftest.pipeline_run`, TINY budgets) tells the truth:
each stage's run lasts as long as the stage did, every run carries the pipeline's profile, the lineage tags
name runs that exist and hashes of the files as they are, the models logged with ``mlflow.pytorch`` give the
same actions as ``policy.pt``, and run names are distinct."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from idc import tracking
from idc.stages import pipeline

NO_PARENT = {"MLFLOW_TRACKING_URI": "", "IDC_PARENT_RUN_ID": "", "DVC_STAGE": "", "IDC_PIPELINE_STAGE": ""}
CHILDREN = [s.name for s in pipeline.STAGES[1:]]  # fetch logs no run


def _runs(root):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{root / 'mlflow.db'}")
    exp = client.get_experiment_by_name("idc")
    return client, client.search_runs([exp.experiment_id], order_by=["attributes.start_time ASC"])


@pytest.fixture(scope="module")
def store(pipeline_run):
    """(client, parent run, {dvc stage: child run}) of the pipeline run's store, read before any DVC test
    adds runs to it."""
    client, runs = _runs(pipeline_run.root)
    parents = [r for r in runs if r.data.tags["idc.stage"] == "pipeline" and r.data.tags["idc.runner"] == "cli"]
    assert len(parents) == 1, [r.info.run_name for r in parents]
    parent = parents[0]
    children = {r.data.tags["idc.dvc_stage"]: r for r in runs
                if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id}
    return client, parent, children


def test_split_profile_takes_the_last_profile_out():
    assert pipeline.split_profile(["seed=1", "profile=quick", "profile=paper"]) == ("paper", ["seed=1"])
    assert pipeline.split_profile(["seed=1"]) == ("default", ["seed=1"])
    stage = pipeline.STAGES[0]
    assert pipeline.stage_command(stage, "quick", ["seed=1"]) == [*stage.args, "seed=1"]  # fetch: no profile


@pytest.mark.slow
def test_the_whole_pipeline_runs_under_one_parent_run(pipeline_run, store):
    root, proc = pipeline_run.root, pipeline_run.proc
    client, parent, children = store
    assert (root / "outputs/eval/table.md").is_file()
    out = " ".join(proc.stdout.split())
    assert "idc pipeline: 7 stages (profile quick)" in out
    assert f"mlflow ui --backend-store-uri sqlite:///{root / 'mlflow.db'}" in out
    assert all(f"ok {s.name} in" in proc.stderr for s in pipeline.STAGES)
    assert "tracking failed" not in proc.stderr

    assert parent.info.status == "FINISHED" and parent.info.run_name.startswith("pipeline-quick-")
    assert parent.data.params["irl.rounds"] == "1" and parent.data.params["profile_name"] == "quick"
    assert {f"pipeline/seconds/{s.name.replace('@', '.')}" for s in pipeline.STAGES} < set(parent.data.metrics)
    arts = {a.path for a in client.list_artifacts(parent.info.run_id)}
    assert {"table.md", "metrics.json", "config.yaml"} <= arts
    assert list(children) == CHILDREN  # in order, each nested, named by its DVC stage
    assert {r.info.status for r in children.values()} == {"FINISHED"}
    assert {r.data.tags["idc.runner"] for r in children.values()} == {"pipeline"}


@pytest.mark.slow
def test_every_child_run_lasts_as_long_as_its_stage(store):
    _, parent, children = store
    for name, r in children.items():
        measured = parent.data.metrics[f"pipeline/seconds/{name.replace('@', '.')}"]
        logged = (r.info.end_time - r.info.start_time) / 1000
        assert abs(logged - measured) <= 0.2 * measured, f"{name}: run {logged:.1f} s, stage {measured:.1f} s"


@pytest.mark.slow
def test_every_run_carries_the_pipeline_profile_and_the_tree_state(store):
    _, parent, children = store
    for r in [parent, *children.values()]:
        tags = r.data.tags
        assert tags["idc.profile"] == "quick", r.info.run_name  # goed's own config has no profile
        assert tags["idc.git.dirty"] in {"true", "false"} and tags["mlflow.source.git.commit"] != "unknown"
    assert children["goed"].data.tags["idc.stage_profile"] == "default"  # what its config composed
    names = [r.info.run_name for r in [parent, *children.values()]]
    assert len(set(names)) == len(names), names
    assert children["rl@adm_rl"].info.run_name.startswith("rl-adm_rl-point_mass-ppo-quick-")


@pytest.mark.slow
def test_lineage_tags_resolve_to_runs_and_file_hashes(pipeline_run, store):
    client, _, children = store
    root = pipeline_run.root
    run_ids = {r.info.run_id for r in children.values()}
    irl_run = children["irl"]
    reward = root / "outputs/irl/eth/reward.pt"
    assert json.loads((reward.parent / "run.json").read_text())["mlflow_run_id"] == irl_run.info.run_id
    for name in ("rl@idc_sran", "rl@idc", "rl@adm_rl"):
        tags = children[name].data.tags
        assert tags["idc.reward.run_id"] == irl_run.info.run_id
        assert tags["idc.reward.sha256"] == tracking.file_sha256(reward)
    ev = children["eval"].data.tags
    cfg = yaml.safe_load((root / "outputs/eval/config.yaml").read_text())
    learned = {p: path for p, path in cfg["eval"]["policy_paths"].items() if p in cfg["eval"]["policies"]}
    assert set(learned) == {"idc_sran", "idc", "adm_rl"}
    for policy, path in learned.items():
        assert ev[f"idc.policy.{policy}.run_id"] in run_ids
        assert ev[f"idc.policy.{policy}.sha256"] == tracking.file_sha256(root / path)
        rl_run = client.get_run(ev[f"idc.policy.{policy}.run_id"])
        assert rl_run.data.tags["idc.dvc_stage"] == f"rl@{policy}"
    # the input datasets, with their hashes
    irl_inputs = {d.dataset.name: {t.key: t.value for t in d.tags} for d in irl_run.inputs.dataset_inputs}
    assert irl_inputs["goed"]["sha256"] == tracking.file_sha256(root / "data/goed/goed.parquet")
    goed_inputs = {d.dataset.name for d in children["goed"].inputs.dataset_inputs}
    assert goed_inputs == {"eth_ucy.zara01", "eth_ucy.zara02"}


@pytest.mark.slow
def test_logged_models_load_and_act_like_the_files(pipeline_run, store):
    """The policies and the reward logged with mlflow.pytorch give the same outputs as the files."""
    import mlflow

    _, _, children = store
    root = pipeline_run.root
    import os

    previous, env = mlflow.get_tracking_uri(), os.environ.get("MLFLOW_TRACKING_URI")
    mlflow.set_tracking_uri(f"sqlite:///{root / 'mlflow.db'}")  # the model URIs (models:/<id>) live there
    try:
        _compare_models(root, children)
    finally:
        mlflow.set_tracking_uri(previous)
        if env is None:  # set_tracking_uri exports it; the tests after this one run the CLI with os.environ
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = env


def _compare_models(root, children):
    import mlflow.pytorch
    import torch

    from idc.models.policy import load_policy
    from idc.models.reward_net import load_reward

    rng = np.random.default_rng(0)
    for name, folder in (("rl@idc_sran", "idc_sran"), ("rl@adm_rl", "adm_rl")):
        policy = load_policy(root / f"outputs/rl/{folder}-eth-social_force-ppo-fast/policy.pt")
        model = mlflow.pytorch.load_model(children[name].data.tags["idc.model.policy"])
        obs = rng.normal(size=(16, policy.obs_dim)).astype(np.float32)
        with torch.no_grad():
            got = model(torch.as_tensor(obs)).numpy()
        np.testing.assert_array_equal(got.astype(np.float64), policy.act(obs))
    net = load_reward(root / "outputs/irl/eth/reward.pt")
    model = mlflow.pytorch.load_model(children["irl"].data.tags["idc.model.reward"])
    sigma = torch.as_tensor(rng.normal(size=(16, net.in_dim)).astype(np.float32))
    with torch.no_grad():
        assert torch.equal(model(sigma), net(sigma))


@pytest.mark.slow
def test_curves_and_summaries_have_their_own_prefixes(store):
    client, _, children = store
    rl_run = children["rl@idc_sran"]
    names = set(rl_run.data.metrics)
    assert {"rl/eval/tar", "rl/eval/completion", "rl/train/loss_policy", "rl/time/fps"} <= names
    assert {"summary/rl/iterations", "summary/rl/final_tar"} <= names
    assert all(n.startswith(("rl/train/", "rl/eval/", "rl/time/", "summary/rl/")) for n in names), names
    irl_names = set(children["irl"].data.metrics)
    assert "irl/loss_goed" in irl_names and "summary/irl/loss_goed" in irl_names
    assert [m.step for m in client.get_metric_history(rl_run.info.run_id, "rl/eval/tar")] == [1]


@pytest.mark.slow
def test_a_failing_stage_stops_the_pipeline_and_fails_the_parent(cli, tmp_path):
    from tests.conftest import TINY

    proc = cli("pipeline", *TINY, f"data.source={tmp_path / 'nowhere'}", tracking=True, env=NO_PARENT)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: stage fetch failed (exit 1)"), proc.stderr[-2000:]
    assert "[2/7]" not in proc.stderr and not (cli.root / "data" / "goed").exists()
    _, runs = _runs(cli.root)
    assert [(r.data.tags["idc.stage"], r.info.status) for r in runs] == [("pipeline", "FAILED")]
