"""Each dvc.yaml stage depends on exactly the params it reads, in every profile.

What a stage reads is declared once (:data:`idc.stages.dvc_params.STAGE_READS`, checked here against what
reward.pt and policy.pt record and against the section-composing functions each stage imports); the conf/
files it reads them from are Hydra's composition of its command (:mod:`idc.stages.dvc_params`). dvc.yaml's
params must be exactly what follows from both, and in a temp project whose dvc.lock records the current
params (``dvc commit`` over placeholder deps and outs: only the params matter here), editing any one key of
any param file makes DVC report exactly the stages that read it as changed — for the profile file, in each
of the three profiles."""

from __future__ import annotations

import ast
import copy
import functools
import json
import os
import shutil
from pathlib import Path

import pytest

from idc.stages import dvc_params, irl, pipeline, rl
from idc.stages.dvc_params import PROFILES

REPO = Path(__file__).resolve().parent.parent
STAGES = {s.name: s for s in pipeline.STAGES}


def _yaml():
    from ruamel.yaml import YAML  # DVC's own YAML reader (dvc/utils/serialize/_yaml.py): the values it reads

    return YAML(typ="safe")


# ------------------------------------------------------------------------------------- the declaration
def test_declared_reads_cover_what_the_model_files_record():
    """reward.pt and policy.pt record the config that determines them: all of it is a param of the stage."""
    assert {*irl.REWARD_CONFIG_KEYS, "data.dt"} == set(dvc_params.STAGE_READS["irl"])
    assert set(rl.POLICY_CONFIG_KEYS) <= set(dvc_params.STAGE_READS["rl"])
    assert set(dvc_params.STAGE_READS) == {dvc_params.kind(s) for s in pipeline.STAGES}


def _composing_functions() -> set[str]:
    """The functions of idc/stages/sections.py that compose config, directly or through one another."""
    tree = ast.parse((REPO / "idc/stages/sections.py").read_text())
    calls = {f.name: {n.func.id for n in ast.walk(f) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
             for f in tree.body if isinstance(f, ast.FunctionDef)}
    found = {name for name, called in calls.items() if called & {"compose_section", "load_config"}}
    while True:
        more = {name for name, called in calls.items() if called & found} - found
        if not more:
            return found
        found |= more


def _imported_from_sections(module: str) -> set[str]:
    """Names a stage module (or a stage module it imports) imports from idc.stages.sections."""
    names, todo, seen = set(), [module], set()
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        for node in ast.walk(ast.parse((REPO / "idc/stages" / f"{m}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "idc.stages.sections":
                names |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("idc.stages."):
                sub = node.module.split(".")[2]
                if sub not in {"sections", "pipeline"} and (REPO / "idc/stages" / f"{sub}.py").is_file():
                    todo.append(sub)
    return names


def test_each_stage_composes_through_the_declared_function():
    """STAGE_COMPOSES names, of each stage, the one config-composing function of sections.py it calls."""
    composing = _composing_functions()
    assert {"train_scenes", "goed_replay_configs", "eval_sections"} <= composing
    modules = {"fetch": "fetch", "goed": "goed", "irl": "irl", "rl": "rl", "eval": "evaluate"}
    for stage, module in modules.items():
        used = _imported_from_sections(module) & composing
        declared = {dvc_params.STAGE_COMPOSES[stage]} if stage in dvc_params.STAGE_COMPOSES else set()
        assert used == declared, f"{stage}: idc/stages/{module}.py composes through {sorted(used)}"


# ------------------------------------------------------------------------------------- a temp project
def _param_deps(stage) -> dict[str, set[str] | None]:
    from dvc.dependency.param import ParamsDependency

    out: dict[str, set[str] | None] = {}
    for d in stage.deps:
        if isinstance(d, ParamsDependency):
            out[str(d.def_path)] = set(d.params) if d.params else None
    return out


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A DVC project of dvc.yaml, params.yaml and conf/, with a placeholder for every dep and out (their
    content does not matter here), and a function that sets the profile and writes a dvc.lock of it."""
    from dvc.repo import Repo

    root = tmp_path_factory.mktemp("dvc_params")
    shutil.copytree(REPO / "conf", root / "conf")
    for path in (root / "conf").rglob("*.yaml"):
        _compact(path)
    for name in ("dvc.yaml", "params.yaml"):
        shutil.copy2(REPO / name, root / name)
    cwd = os.getcwd()
    os.chdir(root)  # DVC resolves a stage's wdir from the working directory
    try:
        Repo.init(str(root), no_scm=True)

        def lock(profile: str):
            (root / "params.yaml").write_text(f"profile: {profile}\n")
            repo = Repo(str(root))
            for s in repo.index.stages:
                for o in [*s.deps, *s.outs]:
                    p = root / str(o.def_path)
                    if o.__class__.__name__ != "ParamsDependency" and not p.exists():
                        p.parent.mkdir(parents=True, exist_ok=True)
                        if p.suffix:
                            p.write_text(str(o.def_path))
                        else:  # a folder (data/raw/eth_ucy)
                            p.mkdir()
                            (p / "placeholder").write_text("x")
            repo.commit(None, force=True)
            repo.close()
            repo = Repo(str(root))  # the stages with the lock just written
            assert repo.status() == {}, profile
            return repo

        yield root, lock
    finally:
        os.chdir(cwd)


def test_dvc_yaml_params_are_the_derived_ones(project):
    """Every stage's params in dvc.yaml, resolved for each profile, are exactly what it reads
    (`python -m idc.stages.dvc_params` prints them)."""
    from dvc.repo import Repo

    root, _ = project
    for profile in PROFILES:
        (root / "params.yaml").write_text(f"profile: {profile}\n")
        with Repo(str(root)) as repo:
            got = {s.addressing: _param_deps(s) for s in repo.index.stages}
        for name, stage in STAGES.items():
            want = {rel.replace("${profile}", profile): None if keys is None else set(keys)
                    for rel, keys in dvc_params.dvc_params(stage).items()}
            assert got[name] == want, f"{name} ({profile}): dvc.yaml has {got[name]}, it reads {want}"


def _leaves(node, prefix=()):
    out = []
    for k, v in node.items():
        out += _leaves(v, (*prefix, k)) if isinstance(v, dict) and v else [(*prefix, k)]
    return out


def _changed(v):
    """A different value of the same YAML kind."""
    if isinstance(v, bool):
        return not v
    if isinstance(v, (int, float)):
        return v + 1
    if isinstance(v, str):
        return v + "_changed"
    if isinstance(v, list):
        return [*copy.deepcopy(v), "changed"]
    if isinstance(v, dict):
        return {"changed": 1}
    return 1


def _compact(path: Path) -> dict:
    """Rewrite a conf/ file as the same values in JSON (a YAML document DVC reads several times faster than
    the commented original; Hydra never reads this copy) and return them."""
    data = _yaml().load(path.read_text()) or {}
    text = json.dumps(data)
    assert _yaml().load(text) == data, path  # DVC reads the same values
    path.write_text(text)
    return data


class Editor:
    """Edits one leaf of a (compacted) conf/ file at a time; every other value stays the same."""

    def __init__(self, path: Path):
        self.path, self.text = path, path.read_text()
        self.data = json.loads(self.text)
        self.leaves = _leaves(self.data)

    def set(self, leaf):
        data = copy.deepcopy(self.data)
        node = functools.reduce(lambda n, k: n[k], leaf[:-1], data)
        node[leaf[-1]] = _changed(node[leaf[-1]])
        self.path.write_text(json.dumps(data))

    def restore(self):
        self.path.write_text(self.text)


def _stale(repo, rel: str) -> set[str]:
    """The stages DVC reports changed through a param of ``rel`` (the only file changed): each stage's
    ParamsDependency status against the lock, the check `dvc status` makes of params. Deps with the same keys
    and locked values (the three RL stages share most) are asked once."""
    from dvc.dependency.param import ParamsDependency

    answers: dict[tuple, bool] = {}
    stale = set()
    for s in repo.index.stages:
        for d in s.deps:
            if isinstance(d, ParamsDependency) and str(d.def_path) == rel:
                key = (tuple(d.params or ()), json.dumps(d.hash_info.value, sort_keys=True, default=str))
                if key not in answers:
                    answers[key] = bool(d.workspace_status())
                if answers[key]:
                    stale.add(s.addressing)
    return stale


def _expected(rel: str, leaf: tuple, profile: str) -> set[str]:
    key = ".".join(map(str, leaf))
    return {name for name, s in STAGES.items() if dvc_params.reads_key(s, profile, rel, key)}


def _files(profile: str) -> list[str]:
    """The files to edit: every file a stage's params name and every file a stage composes and reads."""
    import yaml
    from dvc.repo import Repo

    files = {rel for s in STAGES.values() for rel, _ in dvc_params.composed_files(s, profile)}
    locked = yaml.safe_load((REPO / "params.yaml").read_text())["profile"]
    with Repo(str(REPO)) as repo:
        files |= {str(d.def_path).replace(f"conf/profile/{locked}.yaml", f"conf/profile/{profile}.yaml")
                  for s in repo.index.stages for d in s.deps if d.__class__.__name__ == "ParamsDependency"}
    return sorted(files)


@pytest.mark.parametrize("profile", PROFILES)
def test_editing_one_key_makes_exactly_its_readers_stale(project, profile):
    """Each leaf of each param file (the profile file in each profile; the others once, under quick: no
    profile changes which files a stage composes, test_dvc_yaml_params_are_the_derived_ones) edited alone:
    the stages DVC then reports changed are exactly the stages that read that key. The issue's case in full
    `dvc status`: an eval-only change (eval.repeats of the profile) reruns eval only."""
    root, lock = project
    repo = lock(profile)
    try:
        profile_file = f"conf/profile/{profile}.yaml"
        files = [f for f in _files(profile)
                 if f == profile_file or (profile == "quick" and not f.startswith("conf/profile/"))]
        assert profile_file in files
        wrong, edits, issue_case = [], 0, None
        for rel in files:
            ed = Editor(root / rel)
            for leaf in ed.leaves:
                ed.set(leaf)
                got, want = _stale(repo, rel), _expected(rel, leaf, profile)
                if got != want:
                    wrong.append(f"{rel}: {'.'.join(map(str, leaf))}: DVC reruns {sorted(got)}, "
                                 f"read by {sorted(want)}")
                if (rel, leaf) == (profile_file, ("eval", "repeats")):
                    issue_case = set(repo.status())
                ed.restore()
                edits += 1
        assert not wrong, "\n".join(wrong)
        assert issue_case == {"eval"}, issue_case
        assert repo.status() == {}
        assert edits >= (300 if profile == "quick" else 5), edits
    finally:
        repo.close()
