"""The documentation stays true to the code.

* docs/CONFIG.md is exactly what tools/gen_config_reference.py writes now (so adding a key, a group option or a
  comment without regenerating fails here), it names every key of the composed default config and every
  group option, and the generator imports no torch;
* the generator's comment parser reads inline, continued, block and nested comments as documented;
* every ``idc ...`` command in the README's code blocks names a real command and composes (its ``key=value``
  overrides are valid), and every relative link in README.md and docs/ points at a file that exists;
* the config errors quoted in docs/TROUBLESHOOTING.md are the messages the code raises today;
* docs/PIPELINE.md's "what reruns" table is what dvc.yaml reruns (each row computed from its stages' params,
  deps and outs), it covers every key of every profile, and the reward input's size is the code's.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from idc.config import config_groups, flatten, group_choices, load_config, to_dict
from idc.errors import ConfigError

REPO = Path(__file__).resolve().parent.parent
TOOL = REPO / "tools" / "gen_config_reference.py"
CONFIG_MD = REPO / "docs" / "CONFIG.md"
README = REPO / "README.md"
TROUBLE = REPO / "docs" / "TROUBLESHOOTING.md"
PIPELINE_MD = REPO / "docs" / "PIPELINE.md"


def _tool():
    spec = importlib.util.spec_from_file_location("gen_config_reference", TOOL)
    if spec.name not in sys.modules:
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # dataclasses look their module up while the class is built
        spec.loader.exec_module(mod)
    return sys.modules[spec.name]


@pytest.fixture(scope="module")
def fresh() -> dict:
    """Run the generator in a clean interpreter: the text it writes and whether torch got imported."""
    code = (
        "import json, runpy, sys\n"
        f"gen = runpy.run_path({str(TOOL)!r})\n"
        "text = gen['generate']()\n"
        "print(json.dumps({'torch': 'torch' in sys.modules, 'text': text}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300,
                         check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])  # one JSON line, after anything else printed


def test_committed_config_reference_is_current(fresh):
    committed = CONFIG_MD.read_text(encoding="utf-8")
    assert committed == fresh["text"], (
        "docs/CONFIG.md is stale: run `.venv/bin/python tools/gen_config_reference.py` and commit the result")


def test_generator_imports_no_torch(fresh):
    assert fresh["torch"] is False


def test_reference_names_every_key_and_option(fresh):
    documented = set(re.findall(r"^\| `([^`]+)` \|", fresh["text"], flags=re.MULTILINE))
    keys = flatten(to_dict(load_config([])))
    missing = sorted(k for k in keys if k not in documented)
    assert not missing, f"keys of the composed default config missing from docs/CONFIG.md: {missing}"
    options = [f"`{g}={o}`" for g in config_groups() for o in group_choices(g)]
    assert [o for o in options if o not in fresh["text"]] == []


def test_reference_states_each_keys_rule_and_description(fresh):
    """Every numeric key's row gives its rule from idc.config.RULES; every key row has a description."""
    from idc.config import RULES

    text = fresh["text"]
    keys_part = text[text.index("\n## Keys"):]
    rows = {}
    for line in keys_part.splitlines():  # the key tables (5 columns), not the option diffs (4)
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if line.startswith("| `") and len(cells) == 5:
            rows.setdefault(cells[0].strip("`"), cells)
    assert len(rows) > 200
    for key, rule in RULES.items():
        if key in rows:
            assert rule.describe() in rows[key][3], (key, rows[key][3])
    assert [k for k, c in rows.items() if not c[4]] == [], "key rows without a description"


def test_comment_parser(tmp_path):
    gen = _tool()
    p = tmp_path / "x.yaml"
    p.write_text(
        "# @package _global_\n"
        "# Header line one.\n"
        "# line two.\n"
        "defaults:\n"
        "  - base        # inherit\n"
        "  - _self_\n"
        "a: 1            # inline a\n"
        "                # continued a\n"
        "# block for b\n"
        "b: 'x # not a comment'\n"
        "c:              # section c\n"
        "  d: [1, 2]     # nested d\n"
        "  # block for e\n"
        "  e: null\n"
        "\n"
        "# orphan, then a blank line\n"
        "\n"
        "f: 2\n",
        encoding="utf-8",
    )
    doc = gen.parse_yaml_comments(p)
    assert doc.package == "_global_"
    assert doc.header == "Header line one. line two."
    assert doc.defaults == [("base", "inherit"), ("_self_", "")]
    assert doc.comments == {"a": "inline a continued a", "b": "block for b", "c": "section c",
                            "c.d": "nested d", "c.e": "block for e"}


def test_schema_info_types_and_comments():
    gen = _tool()
    yaw = gen.schema_info("env.yaw_mode")
    assert yaw.type == "one of project, penalty, observe, none"
    assert gen.schema_info("data.dt").is_dict and gen.schema_info("data.dt.zara01").type == "float"
    assert "checkpoint.pt" in gen.schema_info("rl.resume").comment
    assert gen.schema_info("env.no_such_key") is None


# ------------------------------------------------------------------------------------------ README


def _code_lines(text: str) -> list[str]:
    lines, inside = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            inside = not inside
            continue
        if inside:
            lines.append(line)
    return lines


def _idc_commands(text: str) -> list[list[str]]:
    cmds = []
    for line in _code_lines(text):
        line = line.split("  #")[0].strip()
        for prefix in (".venv/bin/idc ", "idc "):
            if line.startswith(prefix):
                cmds.append(shlex.split(line[len(prefix):]))
    return cmds


def test_readme_commands_exist_and_compose():
    import typer.main

    from idc.cli import app

    root = typer.main.get_command(app)
    cmds = _idc_commands(README.read_text(encoding="utf-8"))
    assert len(cmds) >= 10
    for args in cmds:
        cmd, rest = root, list(args)
        while rest and hasattr(cmd, "commands") and rest[0] in cmd.commands:
            cmd = cmd.commands[rest.pop(0)]
        assert not hasattr(cmd, "commands") or rest == ["--help"] or not rest, f"no such command: idc {args}"
        overrides = [a for a in rest if "=" in a and not a.startswith("-")]
        if overrides:
            try:
                load_config(overrides)
            except ConfigError as exc:
                pytest.fail(f"README command `idc {' '.join(args)}`: {exc}")


def _anchors(markdown: str) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped (but - and _), spaces as hyphens."""
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
            for h in re.findall(r"^#+ (.+)$", markdown, flags=re.MULTILINE)}


@pytest.mark.parametrize("doc", [README, *sorted((REPO / "docs").glob("*.md"))], ids=lambda p: p.name)
def test_relative_links_resolve(doc):
    text = doc.read_text(encoding="utf-8")
    broken = []
    for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)\s]*))?\)", text):
        if "://" in target:
            continue
        path = doc.parent / target if target else doc
        if not path.exists():
            broken.append(target)
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path.read_text(encoding="utf-8")):
            broken.append(f"{target}#{anchor}")
    assert not broken, f"{doc.name}: broken links {broken}"


# ------------------------------------------------------------------------------------ troubleshooting


@pytest.mark.parametrize("overrides", [
    ["reward.c_oo=0.05"],
    ["crowd.sfm_v0=1.5"],
    ["scene=plaza"],
    ["env.decision_steps=abc"],
    ["seed"],
], ids=lambda o: o[0])
def test_troubleshooting_quotes_current_config_errors(overrides):
    with pytest.raises(ConfigError) as exc:
        load_config(overrides)
    assert f"error: {exc.value}" in TROUBLE.read_text(encoding="utf-8")


# ------------------------------------------------------------------------------------------ DEVIATIONS

DEVIATIONS = REPO / "docs" / "DEVIATIONS.md"


def _deviation_rows() -> list[list[str]]:
    """The rows of docs/DEVIATIONS.md's tables, as cells (escaped pipes kept inside their cell)."""
    rows = []
    for line in DEVIATIONS.read_text(encoding="utf-8").splitlines():
        if line.startswith("|") and not line.startswith("|---") and not line.startswith("| what |"):
            rows.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
    return rows


def test_deviations_is_tables_of_what_why_evidence_command():
    text = DEVIATIONS.read_text(encoding="utf-8")
    headers = re.findall(r"^\| what \|.*$", text, flags=re.MULTILINE)
    assert headers and set(headers) == {"| what | why | evidence | command |"}
    rows = _deviation_rows()
    assert len(rows) >= 40
    bad = [r[0][:60] for r in rows if len(r) != 4 or not r[0] or not r[1]]
    assert not bad, f"rows without 4 cells, or without what / why: {bad}"
    # one heading per area, each followed by its table (no prose notebooks between the tables)
    for block in text.split("\n## ")[1:]:
        body = block.split("\n", 1)[1]
        assert "| what | why | evidence | command |" in body, block.splitlines()[0]


def test_deviations_commands_exist():
    """Every command cell names what exists: `idc ...` commands compose, scripts and test paths exist."""
    for row in _deviation_rows():
        for cmd in re.findall(r"`([^`]+)`", row[3]):
            words = shlex.split(cmd)
            if words[0] == "idc":
                overrides = [w for w in words[1:] if "=" in w and not w.startswith("-")]
                if overrides:
                    load_config(overrides)
            elif words[0] == "python":
                assert (REPO / words[1]).is_file(), cmd
            elif words[0] == "pytest":
                for path in words[1:]:
                    assert (REPO / path.split("::")[0]).exists(), cmd
            elif words[0] == "make":
                assert re.search(rf"^{words[1]}:", (REPO / "Makefile").read_text(), flags=re.MULTILINE), cmd


# ------------------------------------------------------------------------------------------ docs/PIPELINE.md
def _reruns_rows() -> list[tuple[str, str, str]]:
    text = PIPELINE_MD.read_text()
    head = text.index("| you change | key | DVC reruns |")
    rows = []
    for line in text[head:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        rows.append(tuple(c.strip() for c in line.strip("|").split("|")))
    return rows


def _ticked(cell: str) -> list[str]:
    return re.findall(r"`([^`]+)`", cell)


def _covers(a: str, b: str) -> bool:
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def test_pipeline_reruns_table_is_what_dvc_yaml_reruns():
    """Each row: a file, keys of it (``any``: every key; ``—``: a code file), and the stages `dvc repro` then
    runs: the stages with a param (or dep) on it and, transitively, those that read their outputs."""
    import yaml
    from dvc.dependency.param import ParamsDependency
    from dvc.repo import Repo

    from idc.stages.dvc_params import PROFILES, file_keys

    profile = yaml.safe_load((REPO / "params.yaml").read_text())["profile"]
    with Repo(str(REPO)) as repo:
        stages = {s.addressing: s for s in repo.index.stages}
    outs = {name: {str(o.def_path) for o in s.outs} for name, s in stages.items()}
    deps = {name: {str(d.def_path) for d in s.deps if not isinstance(d, ParamsDependency)}
            for name, s in stages.items()}
    params = {name: {str(d.def_path): list(d.params or []) for d in s.deps if isinstance(d, ParamsDependency)}
              for name, s in stages.items()}

    def reruns(rel: str, key: str | None) -> set[str]:
        todo = {n for n in stages if (rel in deps[n] if key is None else
                                      rel in params[n] and (not params[n][rel] or
                                                            any(_covers(key, p) for p in params[n][rel])))}
        done: set[str] = set()
        while todo:
            n = todo.pop()
            done.add(n)
            todo |= {m for m in stages if m not in done and any(
                d == o or d.startswith(o + "/") for d in deps[m] for o in outs[n])}
        return done

    rl = {n for n in stages if n.startswith("rl@")}
    rows = _reruns_rows()
    assert len(rows) >= 10
    documented: set[str] = set()
    for change, keys, listed in rows:
        rel = _ticked(change)[0]
        want = set().union(*[rl if n == "rl@*" else {n} for n in _ticked(listed)]) if listed != "nothing" else set()
        assert want <= set(stages), listed
        files = [rel.replace("<profile>", p) for p in PROFILES] if "<profile>" in rel else [rel]
        for path in files:
            assert (REPO / path).is_file(), path
            locked = path.replace(path, f"conf/profile/{profile}.yaml") if "<profile>" in rel else path
            if keys == "—":
                checked = {None}
            else:
                named = _ticked(keys) if not keys.startswith("any") else [""]
                checked = {k for k in file_keys(path) for n in named if n == "" or _covers(k, n)}
                if "<profile>" in rel:
                    documented |= {k.split(".")[0] for k in checked}
                assert checked or "<profile>" in rel, f"{path} has no key {keys}"
            for key in checked:
                assert reruns(locked, key) == want, f"{path} {key}: dvc.yaml reruns {sorted(reruns(locked, key))}"
    for p in PROFILES:
        missing = {k.split(".")[0] for k in file_keys(f"conf/profile/{p}.yaml")} - documented
        assert not missing, f"docs/PIPELINE.md's reruns table has no row for conf/profile/{p}.yaml: {missing}"


def test_pipeline_reward_input_size_is_the_codes():
    from idc.envs.observation import reward_input_layout

    text = PIPELINE_MD.read_text()
    models = text[text.index("* **models**"):].split("\n* ")[0]
    dims = {reward_input_layout(load_config([f"profile={p}"]).irl.memory).dim for p in ("quick", "default", "paper")}
    assert re.findall(r"(\d+)-D", models) == [str(d) for d in dims], models
