"""``idc pipeline``: every stage as its own process, their MLflow runs nested under one parent run that ends
FINISHED (all stages succeeded) or FAILED (a stage failed: the pipeline stops there, one-line error, exit 1).

The MLflow store after one pipeline run (:func:`tests.conftest.pipeline_run`, TINY budgets) tells the truth:
each stage's run lasts as long as the stage did, every run carries the pipeline's profile, the lineage tags
name runs that exist and hashes of the files as they are, the models logged with ``mlflow.pytorch`` give the
same actions as ``policy.pt``, and run names are distinct; and it follows MLflow's own conventions: the standard source tags, models
logged at their selected step and named per variant, eval and RL taking the models they read as inputs,
IRL naming its GOED run, no non-finite metric anywhere, system metrics on the long stages."""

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
    parents = [r for r in runs if r.data.tags["idc.stage"] == "pipeline" and not r.data.tags.get("idc.dvc_repro")]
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
    assert {r.data.tags["idc.runner"] for r in [parent, *children.values()]} == {"pipeline"}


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
    assert all(n.startswith(("rl/train/", "rl/eval/", "rl/time/", "summary/rl/", "system/")) for n in names), names
    irl_names = set(children["irl"].data.metrics)
    assert "irl/loss_goed" in irl_names and "summary/irl/loss_goed" in irl_names
    assert [m.step for m in client.get_metric_history(rl_run.info.run_id, "rl/eval/tar")] == [1]


def _models(client, run):
    """{model id: LoggedModel} of the models ``run`` logged, with the step it logged each at."""
    outs = {o.model_id: o.step for o in run.outputs.model_outputs}
    return {m: (client.get_logged_model(m), step) for m, step in outs.items()}


@pytest.mark.slow
def test_runs_carry_the_standard_source_tags_with_the_commit(pipeline_run, store):
    import getpass
    import subprocess

    _, parent, children = store
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=pipeline_run.root, capture_output=True, text=True,
                            check=True).stdout.strip()
    for r in [parent, *children.values()]:
        tags = r.data.tags
        assert tags["mlflow.source.git.commit"] == commit, r.info.run_name
        assert tags["mlflow.source.type"] == "LOCAL" and tags["mlflow.user"] == getpass.getuser()
        assert tags["mlflow.runName"] == r.info.run_name
    assert parent.data.tags["mlflow.source.name"] == "idc pipeline"
    assert children["rl@idc"].data.tags["mlflow.source.name"] == "idc rl train"
    assert children["irl"].data.tags["mlflow.source.name"] == "idc irl train"


@pytest.mark.slow
def test_each_model_is_named_per_variant_and_carries_its_selected_step(pipeline_run, store):
    """The reward model holds its last round's curve values and the run's summaries (not round 0's); a
    policy holds the values of the iterate policy.pt holds."""
    client, _, children = store
    root = pipeline_run.root
    names = {}
    for stage, kind, folder in [("irl", "reward", "irl/eth"),
                                *[(f"rl@{v}", "policy", f"rl/{v}-eth-social_force-ppo-fast") for v in
                                  ("idc_sran", "idc", "adm_rl")]]:
        run = children[stage]
        ((model_id, (model, step)),) = _models(client, run).items()
        names[stage] = model.name
        assert run.data.tags[f"idc.model.{kind}"] == f"models:/{model_id}"
        saved = json.loads((root / "outputs" / folder / "metrics.json").read_text())
        selected = saved["rounds"] if kind == "reward" else saved.get("selected_iteration", saved["iterations"])
        assert step == selected, stage
        on_model = {m.key: m for m in model.metrics if m.run_id == run.info.run_id}  # not eval's results
        assert on_model and {m.step for m in on_model.values()} == {selected}, stage
        prefix = "summary/irl/" if kind == "reward" else "summary/rl/"
        for key, value in saved.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value):
                assert on_model[prefix + key].value == pytest.approx(value), (stage, key)
                assert run.data.metrics[prefix + key] == pytest.approx(value), (stage, key)
        if kind == "reward":  # its last round's curve values, not the untrained round 0's
            import pandas as pd

            last = pd.read_csv(root / "outputs" / folder / "curves.csv").iloc[-1]
            assert on_model["irl/heldout_auc"].value == pytest.approx(last["heldout_auc"])
            assert on_model["irl/loss_goed"].value == pytest.approx(last["loss_goed"])
            assert on_model["summary/irl/heldout_auc"].dataset_name == "goed"  # linked to its training data
    assert names == {"irl": "reward-eth", "rl@idc_sran": "policy-idc_sran", "rl@idc": "policy-idc",
                     "rl@adm_rl": "policy-adm_rl"}


@pytest.mark.slow
def test_eval_and_rl_take_the_models_they_read_as_inputs(store):
    """Eval takes each policy's model as an input and links that policy's Table 1 results to it (its model
    page shows them); each RL run takes the reward model."""
    client, _, children = store
    (reward_id,) = _models(client, children["irl"])
    policy_ids = {}
    for v in ("idc_sran", "idc", "adm_rl"):
        run = children[f"rl@{v}"]
        (policy_ids[v],) = _models(client, run)
        inputs = client.get_run(run.info.run_id).inputs  # search_runs leaves the model inputs out
        assert [i.model_id for i in inputs.model_inputs] == [reward_id], v
    ev = children["eval"]
    assert {i.model_id for i in client.get_run(ev.info.run_id).inputs.model_inputs} == set(policy_ids.values())
    for v, model_id in policy_ids.items():
        results = {m.key: m.value for m in client.get_logged_model(model_id).metrics if m.run_id == ev.info.run_id}
        mine = {k: x for k, x in ev.data.metrics.items() if k.startswith("eval/") and k.split("/")[3:4] == [v]}
        assert results and results == mine, v
        assert any(k.endswith("/completion_rate") for k in results), v


@pytest.mark.slow
def test_irl_names_the_goed_run_that_wrote_its_data(pipeline_run, store):
    _, _, children = store
    sha = tracking.file_sha256(pipeline_run.root / "data/goed/goed.parquet")
    assert children["goed"].data.tags["idc.output.goed.sha256"] == sha
    tags = children["irl"].data.tags
    assert tags["idc.goed.run_id"] == children["goed"].info.run_id and tags["idc.goed.sha256"] == sha


@pytest.mark.slow
def test_no_metric_is_non_finite_and_the_long_stages_log_system_metrics(pipeline_run, store):
    """A summary that metrics.json holds as NaN (null), such as ``bc_pd_completion``, is missing from the run
    and from its model alike (the run page would hide it, the model would store 0.0)."""
    import math

    client, parent, children = store
    for r in [parent, *children.values()]:
        assert all(math.isfinite(v) for v in r.data.metrics.values()), r.info.run_name
        for model, _ in _models(client, r).values():
            assert all(math.isfinite(m.value) for m in model.metrics), model.name
    for name in ("rl@idc_sran", "rl@idc", "rl@adm_rl"):
        saved = json.loads((pipeline_run.root / f"outputs/rl/{name[3:]}-eth-social_force-ppo-fast/metrics.json")
                           .read_text())
        nan = [k for k, v in saved.items() if v is None or (isinstance(v, float) and not math.isfinite(v))]
        assert not {f"summary/rl/{k}" for k in nan} & set(children[name].data.metrics), name
    # MLflow samples every 10 s: a stage run of 30 s or more has a sample (test_tracking.py checks the monitor)
    long = [n for n in ("irl", "rl@idc_sran", "rl@idc", "rl@adm_rl", "eval")
            if children[n].info.end_time - children[n].info.start_time >= 30_000]
    for name in long:
        assert any(k.startswith("system/cpu_utilization") for k in children[name].data.metrics), name
    assert not any(k.startswith("system/") for r in (parent, children["goed"]) for k in r.data.metrics)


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
