"""The import graph of the package: no cycles, the layering rules, no imports of other packages' private names.

The graph is read from the source with :mod:`ast` (every ``import`` and ``from ... import``, at module level
and inside functions, since a function-level import is still a dependency), so importing nothing is needed.
A test of the checker itself builds small packages with an injected cycle, a forbidden import and a private
import and shows that each is caught.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "idc"

#: physics-side modules still in idc/envs (the replay crowd); the rest is idc/sim
PHYSICS_IN_ENVS = ("idc.envs.replay",)
CONFIG_SIDE = ("idc.config", "idc.params", "idc.tracking", "idc.stages")
#: the modules of idc.algos that still build simulators with idc.params.make_sim from config sections: the IRL
#: loop's env set-up (its envs are built in a worker process too, from the config the worker receives)
ALGOS_READING_PARAMS = ("idc.algos.irl.envs", "idc.algos.irl.bc")
ALGOS_FROM_PARAMS = ("idc.algos.rl", "idc.algos.irl.forward_rl", "idc.algos.irl.sampling", "idc.algos.irl.expert",
                     "idc.algos.irl.ciirl", "idc.algos.irl.workers")

#: (who, must not import) — module-name prefixes
RULES: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...] = (
    (("idc.sim",), (*CONFIG_SIDE, "idc.algos", "idc.eval", "idc.report", "idc.models", "idc.envs", "idc.launch",
                    "idc.controllers")),
    (PHYSICS_IN_ENVS, (*CONFIG_SIDE, "idc.algos", "idc.eval", "idc.report", "idc.models")),
    # the task reads no data files: GOED (idc.data) builds on the env's features, never the reverse
    (("idc.envs",), (*CONFIG_SIDE, "idc.algos", "idc.eval", "idc.report", "idc.models", "idc.launch",
                     "idc.controllers", "idc.data")),
    # scripted robots drive the simulator from its true state: sim/ and envs/ only, no config, no learning
    (("idc.controllers",), (*CONFIG_SIDE, "idc.algos", "idc.eval", "idc.report", "idc.models", "idc.launch")),
    (("idc.models",), (*CONFIG_SIDE, "idc.envs", "idc.sim", "idc.algos", "idc.eval", "idc.report",
                       "idc.controllers")),
    (("idc.data",), ("idc.config", "idc.params", "idc.tracking", "idc.stages", "idc.algos", "idc.eval",
                     "idc.report")),
    # algorithms receive typed parameters built at the stage boundary (idc.stages.algo_params), not the Config
    (("idc.algos",), ("idc.config", "idc.tracking", "idc.stages", "idc.eval", "idc.report")),
    # ... and build no simulator from a config either, except the IRL loop's env set-up (ALGOS_READING_PARAMS)
    (ALGOS_FROM_PARAMS, ("idc.params",)),
    # the RL room is below the IRL room: IRL's learner uses RL's update and collectors, never the reverse
    (("idc.algos.rl",), ("idc.algos.irl",)),
    # episode metrics, tables, figures and seed aggregates lay out rows; they run no episode and read no config
    (("idc.report",), (*CONFIG_SIDE, "idc.algos", "idc.eval", "idc.launch")),
)


# ------------------------------------------------------------------------------------------ the checker
def module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST, me: str, is_pkg: bool) -> Iterable[tuple[str, tuple[str, ...], int]]:
    """(imported module, imported names, line) for every import statement, skipping TYPE_CHECKING blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = me.split(".") if is_pkg else me.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            yield mod, tuple(a.name for a in node.names), node.lineno
        stack.extend(ast.iter_child_nodes(node))


def import_graph(root: Path) -> tuple[dict[str, set[str]], list[tuple[str, str, str, int]]]:
    """({module: modules of the package it imports}, [(module, imported module, private name, line)]).

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module of the package, else to ``a.b``."""
    files = {module_name(root, p): p for p in sorted(root.rglob("*.py"))}
    top = root.name
    graph: dict[str, set[str]] = {m: set() for m in files}
    private: list[tuple[str, str, str, int]] = []
    for me, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for mod, names, line in _imports(tree, me, path.name == "__init__.py"):
            if mod != top and not mod.startswith(top + "."):
                continue
            targets = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in files]
            if not targets or len(targets) < len(names):
                targets.append(mod)
            graph[me].update(t for t in targets if t in files and t != me)
            for n in names:
                if n.startswith("_") and not n.startswith("__") and f"{mod}.{n}" not in files \
                        and package_of(mod, files) != package_of(me, files):
                    private.append((me, mod, n, line))
    return graph, private


def package_of(mod: str, files: Mapping[str, Path]) -> str:
    """The package a module belongs to (``idc.envs`` for ``idc.envs.task``; ``idc`` for ``idc.io``)."""
    path = files.get(mod)
    if path is not None and path.name == "__init__.py":
        return mod
    return mod.rpartition(".")[0] or mod


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0

    def visit(v: str) -> None:  # iterative would be longer; the package is a few dozen modules deep at most
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _under(mod: str, prefixes: Iterable[str]) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def violations(graph: Mapping[str, set[str]], rules=RULES) -> list[str]:
    """``"a -> b"`` for every import of the graph against ``rules``."""
    bad = []
    for me, deps in sorted(graph.items()):
        for who, banned in rules:
            if _under(me, who):
                bad += [f"{me} -> {d}" for d in sorted(deps) if _under(d, banned)]
    return sorted(set(bad))


# ------------------------------------------------------------------------------------------ the package
@pytest.fixture(scope="module")
def graph():
    return import_graph(ROOT)


def test_the_package_has_no_import_cycle(graph):
    assert cycles(graph[0]) == []


def test_the_package_follows_the_layering_rules(graph):
    assert violations(graph[0]) == []


def test_no_module_imports_another_packages_private_names(graph):
    assert [f"{m}:{line} imports {mod}.{n}" for m, mod, n, line in graph[1]] == []


def test_nothing_below_the_stages_composes_config(graph):
    """Only idc.config, the CLI and the stages import the composing functions."""
    composers = ("compose", "compose_section", "load_config")
    found = []
    for path in sorted(ROOT.rglob("*.py")):
        me = module_name(ROOT, path)
        if me in ("idc.config", "idc.cli") or _under(me, ("idc.stages",)):
            continue
        for mod, names, line in _imports(ast.parse(path.read_text(encoding="utf-8")), me, False):
            if mod == "idc.config" and set(names) & set(composers):
                found.append(f"{me}:{line}")
    assert found == []


# ------------------------------------------------------------------------------------------ the checker itself
def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "idc"
    for rel, text in {"__init__.py": "", **files}.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


def test_checker_finds_an_injected_cycle_through_a_function_level_import(tmp_path):
    root = _package(tmp_path, {
        "algos/__init__.py": "",
        "algos/a.py": "from idc.algos import b\n",
        "algos/b.py": "def f():\n    from idc.algos.c import g\n    return g\n",
        "algos/c.py": "import idc.algos.a\n\ndef g():\n    pass\n",
        "algos/d.py": "from . import a\n",  # relative import, no cycle
    })
    graph, _ = import_graph(root)
    assert graph["idc.algos.d"] == {"idc.algos.a"}
    assert cycles(graph) == [["idc.algos.a", "idc.algos.b", "idc.algos.c"]]
    (root / "algos" / "c.py").write_text("def g():\n    pass\n")  # break it
    assert cycles(import_graph(root)[0]) == []


def test_checker_finds_layering_and_private_imports(tmp_path):
    root = _package(tmp_path, {
        "config.py": "def load_config():\n    pass\n",
        "envs/__init__.py": "",
        "envs/task.py": "def f():\n    from idc.config import load_config\n",
        "envs/fmwr.py": "from idc.envs import task\n",
        "models/__init__.py": "",
        "models/policy.py": "from idc.envs.task import f\nfrom idc.models.net import _same_package\n",
        "models/net.py": "_same_package = 1\n",
        "plots.py": "def _plt():\n    pass\n",
        "eval/__init__.py": "",
        "eval/figures.py": "from idc.plots import _plt\n",
        "stages/__init__.py": "",
        "stages/rl.py": "from idc.config import load_config\n",  # allowed
    })
    graph, private = import_graph(root)
    assert violations(graph) == ["idc.envs.task -> idc.config", "idc.models.policy -> idc.envs.task"]
    assert [(m, mod, n) for m, mod, n, _ in private] == [("idc.eval.figures", "idc.plots", "_plt")]
    assert cycles(graph) == []
