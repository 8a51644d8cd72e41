"""dvc.yaml is the pipeline: its stages run exactly what ``idc pipeline`` runs, declare the paths the stages
write, and depend on exactly the code they can import. In a temp copy of the repo with the quick profile (cut
to the smallest budgets, :data:`tests.conftest.TINY`): ``dvc repro`` runs every stage, a second ``dvc repro``
runs nothing, and changing one reward weight reruns only the three RL stages and the evaluation;
``dvc metrics/plots/exp show`` read the results; each stage's MLflow run carries its DVC stage name."""

from __future__ import annotations

import ast
import functools
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from idc.config import load_config
from idc.stages import evaluate, fetch, goed, irl, pipeline, rl
from tests.conftest import TINY

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
ALL = [s.name for s in pipeline.STAGES]
RL_AND_EVAL = ["rl@idc_sran", "rl@idc", "rl@adm_rl", "eval"]
#: modules a stage imports that cannot change its results: CLI plumbing, tracking, errors, where work runs
PLUMBING = {"idc.errors", "idc.tracking", "idc.launch", "idc.launch.ray_backend"}
STAGE_MODULE = {"fetch": "fetch", "goed": "goed", "irl": "irl", "rl": "rl", "eval": "evaluate"}


@functools.cache
def rl_runs() -> dict[str, str]:
    """Variant -> the run folder its dvc stage writes (outputs/rl/<run name>), from the config."""
    runs = {}
    for s in pipeline.STAGES:
        if s.name.startswith("rl@"):
            cfg = load_config(["tracking.enabled=false", *s.args[2:]])
            runs[s.name[3:]] = os.path.normpath(rl.out_dir(cfg))
    return runs


# ------------------------------------------------------------------------------------------- dvc.yaml
@pytest.fixture(scope="module")
def stages() -> dict:
    from dvc.repo import Repo

    with Repo(str(REPO)) as repo:
        return {s.addressing: s for s in repo.index.stages}


def _profile() -> str:
    return yaml.safe_load((REPO / "params.yaml").read_text())["profile"]


def _code_deps(stage) -> set[str]:
    return {d.def_path for d in stage.deps if str(d.def_path).startswith("idc/") and d.def_path.endswith(".py")}


def _module_file(name: str) -> Path | None:
    p = REPO.joinpath(*name.split("."))
    if (p / "__init__.py").is_file():
        return p / "__init__.py"
    return p.with_suffix(".py") if p.with_suffix(".py").is_file() else None


def _imports(path: Path, module: str) -> set[str]:
    """idc modules named by any import statement of a file (including imports inside functions)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, *([node.module] if node.module else [])])
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names if _module_file(f"{base}.{a.name}")}
    return {m for m in found if m.split(".")[0] == "idc" and _module_file(m)}


def import_closure(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(_imports(_module_file(m), m))
    return seen


def test_dvc_runs_exactly_what_idc_pipeline_runs(stages):
    assert list(stages) == ALL
    profile = _profile()
    assert profile in {"quick", "default", "paper"}
    for s in pipeline.STAGES:
        assert stages[s.name].cmd == "python -m idc " + " ".join(pipeline.stage_command(s, profile, [])), s.name


def test_the_profile_is_one_param_away(stages):
    """``dvc exp run -S profile=paper``: the profile is a param of params.yaml and selects the profile file."""
    profile = _profile()
    for name in ("irl", "rl@idc_sran", "eval"):
        params = {str(d.def_path): d.params for d in stages[name].deps if d.__class__.__name__ == "ParamsDependency"}
        assert f"conf/profile/{profile}.yaml" in params, name
        assert f"profile={profile}" in stages[name].cmd


def test_declared_outputs_are_where_the_stages_write(stages):
    def outs(name):
        return {os.path.normpath(o.def_path) for o in stages[name].outs}

    def cfg(stage):
        return load_config(["tracking.enabled=false", *stage.args[2 if stage.args[0] != "eval" else 1:],
                            *([f"profile={_profile()}"] if stage.profiled else [])])

    by_name = {s.name: s for s in pipeline.STAGES}
    assert outs("fetch") == {os.path.normpath(fetch.raw_dir(cfg(by_name["fetch"])))}
    g = os.path.normpath(goed.goed_dir(cfg(by_name["goed"])))
    assert {os.path.dirname(p) for p in outs("goed")} == {g} and f"{g}/goed.parquet" in outs("goed")
    i = os.path.normpath(irl.irl_dir(cfg(by_name["irl"])))
    assert {os.path.dirname(p) for p in outs("irl")} == {i} and f"{i}/reward.pt" in outs("irl")
    policies = set()
    for name in ("rl@idc_sran", "rl@idc", "rl@adm_rl"):
        c = cfg(by_name[name])
        d = os.path.normpath(rl.out_dir(c))
        assert os.path.basename(d).startswith(name.split("@")[1] + "-eth-"), d
        assert {os.path.dirname(p) for p in outs(name)} == {d} and f"{d}/policy.pt" in outs(name)
        assert f"{i}/reward.pt" in {d.def_path for d in stages[name].deps}  # the learned social reward
        policies.add(f"{d}/policy.pt")
    e = cfg(by_name["eval"])
    assert {os.path.normpath(e.eval.policy_paths[n]) for n in e.eval.policies if n in e.eval.policy_paths} == policies
    assert policies <= {d.def_path for d in stages["eval"].deps}
    root = os.path.normpath(evaluate.out_dir(e))
    assert all(p.startswith(root) for p in outs("eval")) and f"{root}/table.md" in outs("eval")
    metrics = {name: [o.def_path for o in s.outs if o.metric] for name, s in stages.items()}
    assert all(metrics[name] for name in ALL if name != "fetch"), metrics


def test_code_deps_are_the_import_closure_of_each_stage(stages):
    """Every idc module a stage can import is a dep (so editing it reruns the stage) and nothing else is;
    plumbing that cannot change a result is left out."""
    for name, s in stages.items():
        mods = import_closure(f"idc.stages.{STAGE_MODULE[name.split('@')[0]]}")
        want = {str(_module_file(m).relative_to(REPO)) for m in mods - PLUMBING
                if _module_file(m).name != "__init__.py"}
        assert _code_deps(s) == want, f"{name}: add {sorted(want - _code_deps(s))}, " \
                                      f"drop {sorted(_code_deps(s) - want)}"


def test_every_param_file_and_key_exists_in_every_profile(stages):
    """A param key missing from its file makes ``dvc repro`` fail, so the keys of the profile file must be in
    all three profiles, not only in the one params.yaml names now."""
    profile = _profile()
    for name, s in stages.items():
        for d in s.deps:
            if d.__class__.__name__ != "ParamsDependency":
                continue
            paths = [d.def_path]
            if d.def_path == f"conf/profile/{profile}.yaml":
                paths = [f"conf/profile/{p}.yaml" for p in ("quick", "default", "paper")]
            for rel in paths:
                assert (REPO / rel).is_file(), f"{name}: {rel}"
                data = yaml.safe_load((REPO / rel).read_text()) or {}
                missing = [k for k in d.params or [] if k not in data]
                assert not missing, f"{name}: {rel} has no key {missing}"


# ------------------------------------------------------------------------------------------- dvc repro
def _dvc(root: Path, env: dict, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(BIN / "dvc"), *args], cwd=root, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    assert proc.returncode == 0, f"dvc {' '.join(args)}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def _ran(proc: subprocess.CompletedProcess) -> list[str]:
    return re.findall(r"Running stage '([^']+)'", proc.stdout + proc.stderr)


def _status(root: Path, env: dict) -> dict:
    return json.loads(_dvc(root, env, "status", "--json").stdout or "{}")


@pytest.fixture(scope="module")
def project(tmp_path_factory, data_source):
    """A copy of the repo's files (tracked and new, as a clean clone of this tree would have them) in which
    ``dvc repro`` has run once with the quick profile; MLflow logs to the copy's own mlflow.db."""
    root = tmp_path_factory.mktemp("dvc_project")
    listed = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=REPO, capture_output=True,
                            check=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        src = REPO / rel
        if src.is_file():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, root / rel)
    params = root / "params.yaml"
    params.write_text(re.sub(r"(?m)^profile: \w+", "profile: quick", params.read_text()))
    # the orchestration is what is checked here, not the numbers: the quick profile cut to the smallest budgets
    quick = root / "conf/profile/quick.yaml"
    profile = yaml.safe_load(quick.read_text())
    for item in TINY:
        key, _, value = item.partition("=")
        if key != "profile":
            group, _, name = key.partition(".")
            profile.setdefault(group, {})[name] = yaml.safe_load(value)
    quick.write_text("# @package _global_\n" + yaml.safe_dump(profile, sort_keys=False))
    env = {k: v for k, v in os.environ.items()
           if k not in {"MLFLOW_TRACKING_URI", "IDC_PARENT_RUN_ID", "DVC_STAGE", "IDC_PIPELINE_STAGE", "PYTHONPATH"}}
    env.update({"PATH": f"{BIN}{os.pathsep}{env.get('PATH', '')}", "IDC_DATA_SOURCE": str(data_source),
                "MPLBACKEND": "Agg", "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_NAME": "idc", "GIT_AUTHOR_EMAIL": "idc@test",
                "GIT_COMMITTER_NAME": "idc", "GIT_COMMITTER_EMAIL": "idc@test"})
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "copy"]):
        subprocess.run(["git", *cmd], cwd=root, env=env, check=True, capture_output=True)
    first = _dvc(root, env, "repro")
    return root, env, first


@pytest.mark.slow
def test_repro_runs_every_stage_then_nothing(project):
    root, env, first = project
    assert _ran(first) == ALL
    assert (root / "outputs/eval/table.md").is_file()
    second = _dvc(root, env, "repro")
    assert _ran(second) == [] and "Data and pipelines are up to date" in second.stdout
    assert _status(root, env) == {}

    metrics = json.loads(_dvc(root, env, "metrics", "show", "--json").stdout)[""]["data"]
    assert {"data/goed/summary.json", "outputs/irl/eth/metrics.json", "outputs/eval/metrics.json"} <= set(metrics)
    assert metrics[f"{rl_runs()['idc_sran']}/metrics.json"]["data"]["iterations"] >= 1
    plots = json.loads(_dvc(root, env, "plots", "show", "--json").stdout)["data"]
    assert {"irl_reward_loss", "rl_tar", "rl_losses", "outputs/irl/eth/fig_reward_loss.png"} <= set(plots)
    tar = plots["rl_tar"][0]["content"]["data"]["values"]  # the three variants' curves, one point per iteration
    iterations = sum(metrics[f"{d}/metrics.json"]["data"]["iterations"] for d in rl_runs().values())
    assert len(tar) == iterations  # DVC shortens the file names to their distinct part
    assert {p["filename"].split("/")[-2] for p in tar} == {os.path.basename(d) for d in rl_runs().values()}
    exps = json.loads(_dvc(root, env, "exp", "show", "--json").stdout)
    workspace = next(e for e in exps if e["rev"] == "workspace")
    assert workspace["data"]["params"]["params.yaml"]["data"]["profile"] == "quick"

    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{root / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("idc").experiment_id])
    assert {r.data.tags["idc.dvc_stage"] for r in runs} >= set(ALL) - {"fetch"}  # fetch logs no run
    assert {r.data.tags["idc.runner"] for r in runs} == {"dvc"}


@pytest.mark.slow
def test_a_reward_weight_reruns_only_rl_and_eval(project):
    root, env, _ = project
    reward = root / "conf/reward/default.yaml"
    text = reward.read_text()
    assert re.search(r"(?m)^c_o: 0\.01\b", text)
    reward.write_text(re.sub(r"(?m)^c_o: 0\.01\b", "c_o: 0.02", text))
    kept = {p: (root / p).read_bytes() for p in ("data/goed/goed.parquet", "outputs/irl/eth/reward.pt")}
    proc = _dvc(root, env, "repro")
    assert _ran(proc) == RL_AND_EVAL
    assert _status(root, env) == {}
    assert all((root / p).read_bytes() == b for p, b in kept.items())
    assert yaml.safe_load((root / rl_runs()["idc"] / "config.yaml").read_text())["reward"]["c_o"] == 0.02
