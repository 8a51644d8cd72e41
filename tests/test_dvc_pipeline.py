"""dvc.yaml is the pipeline: its stages run exactly what ``idc pipeline`` runs, declare the paths the stages
write, and depend on exactly the code they can import. On the outputs of one ``idc pipeline`` run (what
``make demo`` runs; :func:`tests.conftest.pipeline_run`, the quick profile cut to :data:`tests.conftest.TINY`)
with a lock recording them: ``dvc status`` is clean and ``dvc repro`` runs nothing; an identical rerun of a
stage gives the same bytes (the lock still holds); one param change reruns exactly the stages that depend on
it, and reverting it brings back the locked bytes; ``dvc metrics/plots/exp show`` read the results; the
MLflow metric names of docs/PIPELINE.md are the ones the run logged. (Which params each stage names, key by
key and profile by profile: tests/test_dvc_params.py.)"""

from __future__ import annotations

import ast
import functools
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from idc.config import load_config
from idc.stages import evaluate, fetch, goed, irl, pipeline, rl

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
ALL = [s.name for s in pipeline.STAGES]
RL_AND_EVAL = ["rl@idc_sran", "rl@idc", "rl@adm_rl", "eval"]
#: modules a stage imports that cannot change its results: CLI plumbing, tracking, errors, where work runs
#: modules that cannot change a result (errors, tracking, the launcher, the preflight's size estimate): no code
#: dep, and what only they import is none either
PLUMBING = {"idc.errors", "idc.tracking", "idc.tracking_models", "idc.launch", "idc.launch.ray_backend",
            "idc.stages.budget"}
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
            if m not in PLUMBING:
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
    assert all(p.startswith(root) for p in outs("eval")) and f"{root}/episodes.csv" in outs("eval")
    metrics = {name: [o.def_path for o in s.outs if o.metric] for name, s in stages.items()}
    assert all(len(metrics[name]) == 1 and metrics[name][0].endswith("/headline.json")
               for name in ALL if name != "fetch"), metrics


def test_no_out_holds_run_metadata(stages):
    """What differs between two runs of the same config (timings, the git commit, absolute paths: run.json,
    timings.csv, config.yaml, the resume checkpoints) is never an out: a committed dvc.lock matches a rerun."""
    for name, s in stages.items():
        for o in s.outs:
            base = os.path.basename(o.def_path)
            assert base not in {"run.json", "timings.csv", "config.yaml", "checkpoint.pt", "table.md"}, (name, base)


def test_code_deps_are_the_import_closure_of_each_stage(stages):
    """Every idc module a stage can import is a dep (so editing it reruns the stage) and nothing else is;
    plumbing that cannot change a result is left out."""
    for name, s in stages.items():
        mods = import_closure(f"idc.stages.{STAGE_MODULE[name.split('@')[0]]}")
        want = {str(_module_file(m).relative_to(REPO)) for m in mods - PLUMBING
                if _module_file(m).name != "__init__.py"}
        assert _code_deps(s) == want, f"{name}: add {sorted(want - _code_deps(s))}, " \
                                      f"drop {sorted(_code_deps(s) - want)}"


def _has_key(data: dict, key: str) -> bool:
    """Whether a YAML mapping has the dotted ``key`` (DVC's params name nested keys so: ``sim.kp``)."""
    for part in key.split("."):
        if not isinstance(data, dict) or part not in data:
            return False
        data = data[part]
    return True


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
                missing = [k for k in d.params or [] if not _has_key(data, k)]
                assert not missing, f"{name}: {rel} has no key {missing}"


# ------------------------------------------------------------------------------------------- dvc repro
def _dvc(root: Path, env: dict, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(BIN / "dvc"), *args], cwd=root, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
    assert proc.returncode == 0, f"dvc {' '.join(args)}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def _ran(proc: subprocess.CompletedProcess) -> list[str]:
    return re.findall(r"Running stage '([^']+)'", proc.stdout + proc.stderr)


def _restored(proc: subprocess.CompletedProcess) -> list[str]:
    """The stages ``dvc repro`` checked out from its run cache instead of running them."""
    return re.findall(r"Stage '([^']+)' is cached - skipping run", proc.stdout + proc.stderr)


def _status(root: Path, env: dict) -> dict:
    return json.loads(_dvc(root, env, "status", "--json").stdout or "{}")


def _git(root: Path, env: dict, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=root, env=env, capture_output=True, text=True, check=True).stdout


@pytest.fixture(scope="module")
def project(tmp_path_factory, pipeline_run):
    """A copy of the pipeline run's project (:func:`tests.conftest.pipeline_run`: ``idc pipeline`` ran there
    once, as ``make demo`` does) whose dvc.lock records those outputs (``dvc commit``), committed: the state
    of a clone with a committed lock. The tests below rerun stages in it and compare with that lock."""
    root = tmp_path_factory.mktemp("dvc") / "project"
    shutil.copytree(pipeline_run.root, root, symlinks=True)
    env = pipeline_run.env
    _dvc(root, env, "commit", "--force")
    _git(root, env, "add", "dvc.lock")
    _git(root, env, "commit", "-q", "-m", "lock")
    return root, env


@pytest.mark.slow
def test_after_idc_pipeline_dvc_is_up_to_date_and_repro_runs_nothing(project):
    root, env = project
    assert _status(root, env) == {}
    again = _dvc(root, env, "repro")
    assert _ran(again) == [] and "Data and pipelines are up to date" in again.stdout
    assert _git(root, env, "status", "--porcelain", "dvc.lock") == ""

    show = _dvc(root, env, "metrics", "show").stdout
    width = max(len(line) for line in show.splitlines())
    assert width <= 400, f"dvc metrics show is {width} characters wide"
    metrics = json.loads(_dvc(root, env, "metrics", "show", "--json").stdout)[""]["data"]
    assert {"data/goed/headline.json", "outputs/irl/eth/headline.json", "outputs/eval/headline.json"} <= set(metrics)
    assert metrics[f"{rl_runs()['idc_sran']}/headline.json"]["data"]["iterations"] >= 1
    plots = json.loads(_dvc(root, env, "plots", "show", "--json").stdout)["data"]
    assert {"irl_reward_loss", "rl_tar", "rl_losses", "outputs/irl/eth/fig_reward_loss.png"} <= set(plots)
    tar = plots["rl_tar"][0]["content"]["data"]["values"]  # the three variants' curves, one point per iteration
    iterations = sum(metrics[f"{d}/headline.json"]["data"]["iterations"] for d in rl_runs().values())
    assert len(tar) == iterations  # DVC shortens the file names to their distinct part
    assert {p["filename"].split("/")[-2] for p in tar} == {os.path.basename(d) for d in rl_runs().values()}
    exps = json.loads(_dvc(root, env, "exp", "show", "--json").stdout)
    workspace = next(e for e in exps if e["rev"] == "workspace")
    assert workspace["data"]["params"]["params.yaml"]["data"]["profile"] == "quick"


@pytest.mark.slow
def test_an_identical_irl_rerun_gives_the_same_bytes(project):
    """Content stability: IRL run again (by DVC this time) with the same config writes a byte-identical
    reward.pt, curves and metrics, so the committed lock still holds and nothing downstream reruns."""
    root, env = project
    files = ("reward.pt", "curves.csv", "metrics.json", "headline.json", "fig_reward_loss.png")
    before = {f: (root / "outputs/irl/eth" / f).read_bytes() for f in files}
    record = json.loads((root / "outputs/irl/eth/run.json").read_text())
    proc = _dvc(root, env, "repro", "--force", "--single-item", "--no-run-cache", "irl")
    assert _ran(proc) == ["irl"]
    assert {f: (root / "outputs/irl/eth" / f).read_bytes() == b for f, b in before.items()} == dict.fromkeys(
        files, True)
    assert json.loads((root / "outputs/irl/eth/run.json").read_text())["mlflow_run_id"] != record["mlflow_run_id"]
    assert _git(root, env, "diff", "--stat", "dvc.lock") == "" and _status(root, env) == {}


@pytest.mark.slow
def test_one_param_reruns_exactly_its_dependants_and_reverting_it_restores_the_lock(project):
    """conf/algo/adm_fast.yaml is a param of rl@adm_rl only: changing it reruns that stage and eval (its
    policy changed), nothing else. Changing it back, `dvc repro` finds the locked state in DVC's run cache
    and restores the outputs of the first run without running anything: dvc.lock is again the committed
    one. (That a rerun of a stage gives the same bytes is test_an_identical_irl_rerun_gives_the_same_bytes,
    and for RL tests/algos/rl/test_reproducible.py.) Each `dvc repro` that runs stages opens one parent run in
    MLflow."""
    root, env = project
    t_start = int(time.time() * 1000)
    algo = root / "conf/algo/adm_fast.yaml"
    text = algo.read_text()
    assert re.search(r"(?m)^  c_acc: 0\.0$", text)
    algo.write_text(re.sub(r"(?m)^  c_acc: 0\.0$", "  c_acc: 0.5", text))
    kept = {p: (root / p).read_bytes() for p in ("data/goed/goed.parquet", "outputs/irl/eth/reward.pt",
                                                 f"{rl_runs()['idc_sran']}/policy.pt")}
    proc = _dvc(root, env, "repro")
    assert _ran(proc) == ["rl@adm_rl", "eval"]
    assert _status(root, env) == {}
    assert all((root / p).read_bytes() == b for p, b in kept.items())
    assert yaml.safe_load((root / rl_runs()["adm_rl"] / "config.yaml").read_text())["reward"]["c_acc"] == 0.5
    assert _git(root, env, "diff", "--stat", "dvc.lock") != ""

    algo.write_text(text)
    proc = _dvc(root, env, "repro")
    assert _ran(proc) == [] and _restored(proc) == ["rl@adm_rl", "eval"], proc.stdout
    assert _git(root, env, "diff", "dvc.lock") == ""  # the same bytes as the idc pipeline run's
    assert all((root / p).read_bytes() == b for p, b in kept.items()) and _status(root, env) == {}

    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{root / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("idc").experiment_id])
    by_dvc = [r for r in runs if r.data.tags.get("idc.runner") == "dvc" and r.info.start_time >= t_start]
    parents = [r for r in by_dvc if r.data.tags["idc.stage"] == "pipeline"]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"  # the dvc repro that ran stages
    children = [r for r in by_dvc if r.data.tags["idc.stage"] != "pipeline"]
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parents[0].info.run_id}
    assert sorted(r.data.tags["idc.dvc_stage"] for r in children) == ["eval", "rl@adm_rl"]
    assert {r.data.tags["idc.profile"] for r in by_dvc} == {"quick"}


@pytest.mark.slow
def test_pipeline_md_metric_names_are_the_logged_ones(pipeline_run):
    """docs/PIPELINE.md's table of MLflow metric names against every metric key the pipeline run logged:
    each pattern (``<x>`` one path segment, ``…`` the rest) names some logged metric, and each logged metric
    matches a pattern, so a renamed or new metric family fails here until the table says it."""
    from mlflow.tracking import MlflowClient

    text = (REPO / "docs/PIPELINE.md").read_text()
    table = text[text.index("| prefix | what | step |"):].split("\n\n")[0].splitlines()[2:]
    patterns = [p for row in table for p in re.findall(r"`([^`]+)`", row.split("|")[1])]
    assert len(patterns) >= 8, patterns

    def regex(p: str) -> re.Pattern:
        parts = re.split(r"(<[^>]+>|…)", p)
        return re.compile("".join("[^/]+" if s.startswith("<") else ".+" if s == "…" else re.escape(s)
                                  for s in parts if s) + "$")

    client = MlflowClient(tracking_uri=f"sqlite:///{pipeline_run.root / 'mlflow.db'}")
    exp = client.get_experiment_by_name("idc")
    logged = {k for r in client.search_runs([exp.experiment_id]) for k in r.data.metrics}
    assert logged
    compiled = {p: regex(p) for p in patterns}
    unused = [p for p, rx in compiled.items() if not any(rx.match(k) for k in logged)]
    assert not unused, f"docs/PIPELINE.md names metrics no run logs: {unused}"
    undocumented = sorted(k for k in logged if not any(rx.match(k) for rx in compiled.values()))
    assert not undocumented, f"metrics missing from docs/PIPELINE.md's table: {undocumented[:10]}"


@pytest.mark.slow
def test_every_plot_of_dvc_yaml_is_a_file_the_pipeline_wrote(pipeline_run):
    """`dvc plots show` reads each path of dvc.yaml's plots: each is a file the pipeline run wrote."""
    plots = yaml.safe_load((REPO / "dvc.yaml").read_text())["plots"]
    paths = [p if isinstance(p, str) else f for p in plots for f in ([] if isinstance(p, str) else
                                                                      next(iter(p.values()))["y"])]
    missing = [p for p in paths if not (pipeline_run.root / p).is_file()]
    assert not missing, f"dvc.yaml plots name files no stage writes: {missing}"
