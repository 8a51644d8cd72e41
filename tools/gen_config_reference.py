#!/usr/bin/env python
"""Generate docs/CONFIG.md, the configuration reference, from conf/ and the schema in idc/config.py.

    python tools/gen_config_reference.py            # rewrite docs/CONFIG.md
    python tools/gen_config_reference.py --check    # exit 1 if docs/CONFIG.md is not what it would write

Where each column comes from:

* values: Hydra compositions of ``conf/config.yaml`` merged into the :class:`idc.config.Config` schema, with
  interpolations left unresolved (``${paths.outputs}``, ``${oc.env:...}``), so the text does not depend on
  the environment it is generated in;
* types: the dataclass annotations of ``idc/config.py`` (enums listed with their values);
* descriptions: the comments of the YAML files (a key's inline comment, its indented continuation lines and
  a comment block directly above it), else the inline comment of the dataclass field (read with
  ``tokenize``/``ast``, nothing is executed).

Hand-written because no library renders a Hydra config tree with its comments. Pure Python: it imports
hydra, omegaconf and idc.config, never torch (tests/test_docs.py checks that).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import enum
import functools
import io
import re
import sys
import tokenize
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from idc import config as C

OUT = REPO / "docs" / "CONFIG.md"
CONF = C.CONF_DIR
SCHEMA_SRC = Path(C.__file__)


# ---------------------------------------------------------------------------------------------------- YAML


@dataclass
class YamlDoc:
    """What one conf file says about itself: header text, ``# @package``, defaults entries, key comments."""

    path: Path
    header: str = ""
    package: str | None = None
    defaults: list[tuple[str, str]] = field(default_factory=list)  # (entry text, comment)
    comments: dict[str, str] = field(default_factory=dict)  # dotted key (relative to the package) -> text


_KEY = re.compile(r"^(\s*)([A-Za-z_][\w-]*)\s*:(?=\s|$)(.*)$")
_ITEM = re.compile(r"^(\s*)-\s+(.*)$")


def _split_comment(text: str) -> tuple[str, str]:
    """``'1.0   # rate [m/s]'`` -> ``('1.0', 'rate [m/s]')``: a ``#`` outside quotes after a blank starts a comment."""
    quote = None
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or text[i - 1] in " \t"):
            return text[:i].rstrip(), text[i + 1:].strip()
    return text.rstrip(), ""


def _join(a: str, b: str) -> str:
    return f"{a} {b}".strip() if a else b


def parse_yaml_comments(path: Path) -> YamlDoc:
    """Read a conf file line by line (the values come from Hydra; only the comments are needed here).

    Rules: comment lines before the first key form the header (``# @package X`` sets the package); a key's
    inline comment and the comment-only lines right below it that start to the right of the key's name
    continue it; a block of comment lines at the key's indentation (or left of it) directly above a key
    (no blank line between) is prepended to that key's comment; entries of ``defaults:`` keep their comment.
    """
    doc = YamlDoc(path)
    stack: list[tuple[int, str]] = []
    pending: list[str] = []
    header: list[str] = []
    seen_key = False
    last_key: str | None = None  # dotted key that a continuation line would extend
    last_col = 0  # continuation lines must start right of this column
    in_defaults = False
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.rstrip()
        if not line.strip():
            pending, last_key = [], None
            continue
        stripped = line.lstrip()
        col = len(line) - len(stripped)
        if stripped.startswith("#"):
            text = stripped[1:].strip()
            m = re.fullmatch(r"@package\s+(\S+)", text)
            if m:
                doc.package = m.group(1)
            elif not seen_key:
                header.append(text)
            elif last_key is not None and col > last_col:
                doc.comments[last_key] = _join(doc.comments.get(last_key, ""), text)
            else:
                pending.append(text)
                last_key = None
            continue
        seen_key = True
        item = _ITEM.match(line)
        if item:
            value, comment = _split_comment(item.group(2))
            if in_defaults:
                doc.defaults.append((value, comment))
            last_key = None
            continue
        key = _KEY.match(line)
        if not key:  # a flow value continued on the next line: nothing to document
            last_key = None
            continue
        indent, name, rest = len(key.group(1)), key.group(2), key.group(3)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        dotted = ".".join([k for _, k in stack] + [name])
        stack.append((indent, name))
        in_defaults = dotted == "defaults"
        _, comment = _split_comment(rest)
        if in_defaults:
            pending, last_key = [], None
            continue
        text = " — ".join(t for t in (" ".join(pending), comment) if t)
        pending = []
        if text:
            doc.comments[dotted] = text
        last_key, last_col = dotted, indent + len(name)
    doc.header = " ".join(h for h in header if h)
    return doc


# -------------------------------------------------------------------------------------------------- schema


def _source_comments(path: Path) -> dict[tuple[str, str], str]:
    """(dataclass name, field name) -> the inline comment on the field's line in idc/config.py."""
    src = path.read_text(encoding="utf-8")
    by_line: dict[int, str] = {}
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            by_line[tok.start[0]] = tok.string.lstrip("#").strip()
    out: dict[tuple[str, str], str] = {}
    for node in ast.parse(src).body:
        if isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                    for ln in (item.end_lineno, item.lineno):
                        if ln in by_line:
                            out[(node.name, item.target.id)] = by_line[ln]
                            break
    return out


_DC_COMMENTS = _source_comments(SCHEMA_SRC)


def _type_text(annotation: Any, text: str) -> str:
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return "one of " + ", ".join(m.value for m in annotation)
    return text.replace("Optional[", "optional[").replace("List[", "list[").replace("Dict[", "dict[")


@dataclass
class FieldInfo:
    type: str
    comment: str
    is_dict: bool = False


@functools.cache
def _hints(cls: Any) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def schema_info(dotted: str) -> FieldInfo | None:
    """Type and dataclass comment of a dotted key (``env.yaw_mode``, ``data.dt.zara01``), or None."""
    cls: Any = C.Config
    parts = dotted.split(".")
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return None
        hint = _hints(cls)[part]
        if dataclasses.is_dataclass(hint):
            cls = hint
            continue
        f = fields[part]
        comment = _DC_COMMENTS.get((cls.__name__, part), "")
        origin = typing.get_origin(hint)
        rest = parts[i + 1:]
        if origin is dict:
            if not rest:
                return FieldInfo(_type_text(hint, str(f.type)), comment, is_dict=True)
            value_t = typing.get_args(hint)[1]
            return FieldInfo(_type_text(value_t, getattr(value_t, "__name__", str(value_t))), "")
        if rest:
            return None
        return FieldInfo(_type_text(hint, str(f.type)), comment)
    return None


# --------------------------------------------------------------------------------------------- compose


class Composer:
    """Hydra compositions (:func:`idc.config.compose`, which keeps each group selection's composition)
    merged into the schema, as plain containers with interpolations unresolved."""

    def __enter__(self):
        from omegaconf import OmegaConf

        self._schema = OmegaConf.structured(C.Config)  # built once; merge copies it
        return self

    def __exit__(self, *exc):
        return None

    def __call__(self, overrides: list[str], schema: bool = True) -> dict[str, Any]:
        """The composition merged into the schema, or with ``schema=False`` only what the conf files set."""
        from omegaconf import OmegaConf

        raw = C.compose(overrides)
        if not schema:
            return OmegaConf.to_container(raw, resolve=False)
        merged = OmegaConf.merge(self._schema, raw)
        return OmegaConf.to_container(merged, resolve=False, enum_to_str=True)


def rows(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten to documented keys: leaves, plus every dict-typed field as its own row before its entries."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        info = schema_info(key)
        if isinstance(v, dict):  # a dataclass section (no row) or a dict-typed field (a row, then its entries)
            if info is not None and info.is_dict:
                out[key] = v
            out.update(rows(v, key + "."))
        else:
            out[key] = v
    return out


# ---------------------------------------------------------------------------------------------- render


def fmt(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) + "}"
    return str(v)


def code(v: Any) -> str:
    return "`" + fmt(v).replace("|", "\\|") + "`"


def cell(text: str) -> str:
    return text.replace("|", "\\|")


def _defaults_of(doc: YamlDoc) -> dict[str, tuple[str, str]]:
    """The root defaults list as group -> (default option, comment)."""
    out = {}
    for entry, comment in doc.defaults:
        m = re.fullmatch(r"([\w/@.]+)\s*:\s*(\S+)", entry)
        if m:
            out[m.group(1)] = (m.group(2), comment)
    return out


def _file_comments(group: str, option: str, docs: dict[Path, YamlDoc]) -> dict[str, str]:
    """Absolute dotted key -> comment, from a group option file and the files it inherits (``defaults``)."""
    path = CONF / group / f"{option}.yaml"
    doc = docs[path]
    prefix = "" if doc.package == "_global_" else f"{group}."
    out: dict[str, str] = {}
    for entry, _ in doc.defaults:
        parent = entry.strip()
        if parent != "_self_" and ":" not in parent and "@" not in parent and (CONF / group / f"{parent}.yaml").exists():
            out.update(_file_comments(group, parent, docs))
    out.update({prefix + k: v for k, v in doc.comments.items()})
    return out


def _section_title(section: str, groups: list[str]) -> str:
    return f"`{section}`" + (" (config group)" if section in groups else "")


def generate() -> str:
    groups = C.config_groups()
    docs = {p: parse_yaml_comments(p) for p in sorted(CONF.rglob("*.yaml"))}
    root = docs[CONF / "config.yaml"]
    defaults = _defaults_of(root)
    default_choice = {g: defaults[g][0] for g in groups if g in defaults}

    # Comments of the default composition: root file, then each group's default option (and its parents).
    comments: dict[str, str] = dict(root.comments)
    for g, opt in default_choice.items():
        if g != "profile" and opt != "null":  # `experiment: null`: no recipe unless one is picked
            comments.update(_file_comments(g, opt, docs))
    if "profile" in default_choice:  # keys only the profile sets (profile_name)
        for k, v in _file_comments("profile", default_choice["profile"], docs).items():
            comments.setdefault(k, v)

    def describe(key: str, own: dict[str, str] | None = None) -> str:
        if own and key in own:
            return own[key]
        if key in comments:
            return comments[key]
        info = schema_info(key)
        return info.comment if info else ""

    with Composer() as compose:
        base_tree = compose([])
        base = rows(base_tree)
        in_files = _paths(compose([], schema=False))
        no_profile = rows(compose(["~profile"])) if "profile" in default_choice else base
        option_rows = {
            (g, opt): rows(compose([f"{g}={opt}"]))
            for g in groups for opt in C.group_choices(g) if opt != default_choice.get(g)
        }

    profile_keys = set()
    if "profile" in default_choice:
        pdoc = docs[CONF / "profile" / f"{default_choice['profile']}.yaml"]
        profile_keys = {k for k in rows(_yaml_tree(pdoc.path)) if k in base}

    out: list[str] = []
    w = out.append
    w("# Configuration reference")
    w("")
    w("<!-- Generated by tools/gen_config_reference.py from conf/ and idc/config.py: do not edit by hand. "
      "Regenerate with `.venv/bin/python tools/gen_config_reference.py`; tests/test_docs.py fails when this "
      "file is stale. -->")
    w("")
    w("Every command composes `conf/config.yaml` with Hydra and checks the result against the dataclasses of "
      "`idc/config.py`. Change anything on the command line after the command: `key=value` for a key, "
      "`group=option` to pick another file of a config group, e.g. `idc rl train reward.c_o=0.05` or "
      "`idc eval scene=corridor profile=quick`. `idc config show [overrides]` prints the composed, resolved "
      "config and `idc config show --groups` lists the groups and their options. An unknown key, a wrong type "
      "or an unknown option is a one-line error (exit code 2); each stage writes the config it ran with as "
      "`config.yaml` beside its outputs.")
    w("")
    w("Defaults below are those of a plain command (no overrides, so with `profile="
      f"{default_choice.get('profile', 'default')}`). Interpolations are shown as written: `${{paths.outputs}}` "
      "is `${paths.root}/outputs`, `${oc.env:VAR,fallback}` is the environment variable `VAR` if set.")
    w("")

    # --- groups overview
    w("## Config groups")
    w("")
    w("The defaults list of `conf/config.yaml`, in the order Hydra applies it (later entries win):")
    w("")
    w("| group | default | options | note |")
    w("|---|---|---|---|")
    for g, (opt, note) in defaults.items():
        if g in groups:
            opts = ", ".join(f"`{o}`" for o in C.group_choices(g))
            anchor = {"profile": "profiles", "experiment": "recipes"}.get(g, g)
            w(f"| [`{g}`](#{anchor}) | `{opt}` | {opts} | {cell(note)} |")
    w("")
    w("| option file | what it is |")
    w("|---|---|")
    for g in groups:
        for opt in C.group_choices(g):
            p = CONF / g / f"{opt}.yaml"
            w(f"| `{g}={opt}` (`conf/{g}/{opt}.yaml`) | {cell(docs[p].header)} |")
    w("")

    # --- profiles
    if "profile" in default_choice:
        profiles = C.group_choices("profile")
        prof_rows = {p: (base if p == default_choice["profile"] else option_rows[("profile", p)]) for p in profiles}
        changed = [k for k in base
                   if len({fmt(no_profile.get(k))} | {fmt(prof_rows[p].get(k)) for p in profiles}) > 1]
        w("## Profiles")
        w("")
        w("`profile=...` is applied after the other group files (`# @package _global_`), so it sets budgets "
          "across sections; only a recipe (`experiment=...`) and the command line come after it. It changes "
          "only the keys below (the other keys a profile file names keep their value); \"without profile\" is "
          "the value the group files give.")
        w("")
        w("| key | without profile | " + " | ".join(f"`{p}`" for p in profiles) + " |")
        w("|---|---|" + "---|" * len(profiles))
        for k in changed:
            w(f"| `{k}` | {code(no_profile.get(k))} | " + " | ".join(code(prof_rows[p].get(k)) for p in profiles)
              + " |")
        w("")

    # --- recipes
    if "experiment" in groups:
        w("## Recipes")
        w("")
        w("`experiment=NAME` applies `conf/experiment/NAME.yaml` (`# @package _global_`) last of the defaults "
          "list, after the profile; the command line still wins (`experiment=paper_a2c profile=quick`). "
          "[RECIPES.md](RECIPES.md) says what each is for. What each changes from a plain command:")
        for opt in C.group_choices("experiment"):
            alt = option_rows[("experiment", opt)]
            own = _file_comments("experiment", opt, docs)
            diff = [k for k in alt if fmt(alt.get(k)) != fmt(base.get(k))] + [k for k in base if k not in alt]
            w("")
            w(f"`experiment={opt}`: {cell(docs[CONF / 'experiment' / f'{opt}.yaml'].header)}")
            w("")
            w("| key | default | with this recipe | description |")
            w("|---|---|---|---|")
            for k in diff:
                was = code(base[k]) if k in base else "(absent)"
                now = code(alt[k]) if k in alt else "(absent)"
                w(f"| `{k}` | {was} | {now} | {cell(describe(k, own))} |")
        w("")

    # --- sections
    w("## Keys")
    w("")
    w("Every key of the composed config, by section. \"(profile)\" marks a default that the default profile "
      "sets. A key that none of the selected conf files sets (its default comes from the schema) cannot be "
      "overridden as `key=value` but only as `+key=value`; the description says so. The \"allowed\" column "
      "is each numeric field's range, declared beside it in `idc/config.py` (`num(RULE, default)`); NaN and inf "
      "are refused everywhere. Rules between keys, checked at load too:")
    w("")
    for rule in C.CROSS_RULES:
        w(f"* {rule}")
    sections = list(base_tree)
    top = [s for s in sections if not isinstance(base_tree[s], dict)]
    if top:
        w("")
        w("### Top level")
        w("")
        _key_table(w, top, base, describe, profile_keys, no_profile, in_files)
    for s in sections:
        if s in top:
            continue
        w("")
        w(f"### {s}")
        w("")
        if s in groups:
            opts = ", ".join(f"`{o}`" for o in C.group_choices(s))
            w(f"Config group: default `{s}={default_choice.get(s)}`, options {opts}.")
        else:
            w("Set in `conf/config.yaml` or by the profile; no group file.")
        w("")
        keys = [k for k in base if k.split(".")[0] == s]
        _key_table(w, keys, base, describe, profile_keys, no_profile, in_files)
        if s in groups:
            for opt in C.group_choices(s):
                if opt == default_choice.get(s) or (s, opt) not in option_rows:
                    continue
                own = _file_comments(s, opt, docs)
                alt = option_rows[(s, opt)]
                diff = [k for k in alt if fmt(alt.get(k)) != fmt(base.get(k))]
                diff += [k for k in base if k not in alt]
                w("")
                w(f"`{s}={opt}` changes:")
                w("")
                if not diff:
                    w("nothing (same values as the default).")
                    continue
                w("| key | default | with this option | description |")
                w("|---|---|---|---|")
                for k in diff:
                    was = code(base[k]) if k in base else "(absent)"
                    now = code(alt[k]) if k in alt else "(absent)"
                    w(f"| `{k}` | {was} | {now} | {cell(describe(k, own))} |")
    others = [g for g in groups if g not in sections and g not in ("profile", "experiment")]
    if others:
        w("")
        w("## Groups without a section of their own")
        w("")
    for g in others:
        opts = ", ".join(f"`{o}`" for o in C.group_choices(g))
        w(f"* `{g}`: options {opts}; see the option files in `conf/{g}/` (they write under `# @package` paths).")
    w("")
    return "\n".join(out)


def _paths(tree: dict[str, Any], prefix: str = "") -> set[str]:
    """Every dotted path of a nested dict, inner nodes included."""
    out = set()
    for k, v in tree.items():
        out.add(prefix + k)
        if isinstance(v, dict):
            out |= _paths(v, f"{prefix}{k}.")
    return out


def _yaml_tree(path: Path) -> dict[str, Any]:
    from omegaconf import OmegaConf

    tree = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    tree.pop("defaults", None)
    return tree


def allowed(key: str, info: FieldInfo | None) -> str:
    """The values a key accepts: its declared rule (``idc.config.num``, collected in ``idc.config.RULES``;
    checked at load), an enum's values, a bool."""
    if info is None:
        return ""
    rule = C.RULES.get(key)
    if rule is None and "." in key:  # an entry of a dict-typed leaf (data.dt.eth): the dict's rule
        rule = C.RULES.get(key.rsplit(".", 1)[0])
    optional = info.type.startswith("optional[")
    if rule is not None:
        text = rule.describe()
        if info.type.startswith(("list[", "dict[", "optional[list[", "optional[dict[")):
            text = "each " + text
        return text + (", or null" if optional else "")
    if info.type.startswith("one of "):
        return info.type[len("one of "):].replace(", ", " \\| ")
    if info.type in ("bool", "optional[bool]"):
        return "true \\| false" + (" \\| null" if optional else "")
    return ""


def _key_table(w, keys, base, describe, profile_keys, no_profile, in_files) -> None:
    w("| key | type | default | allowed (checked at load) | description |")
    w("|---|---|---|---|---|")
    for k in keys:
        info = schema_info(k)
        typ = info.type if info else ""
        if typ.startswith("one of "):  # the values are in the "allowed" column
            typ = "enum"
        value = code(base[k])
        if k in profile_keys and fmt(no_profile.get(k)) != fmt(base[k]):
            value += f" (profile; group file: {code(no_profile.get(k))})"
        text = describe(k)
        if k not in in_files:
            text = _join(text, f"(Not in the selected conf files: override as `+{k}=...`.)")
        w(f"| `{k}` | {cell(typ)} | {value} | {allowed(k, info)} | {cell(text)} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the file is stale instead of writing it")
    ap.add_argument("--out", type=Path, default=OUT, help=f"output file (default {OUT.relative_to(REPO)})")
    args = ap.parse_args(argv)
    text = generate()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            print(f"{args.out} is stale: run .venv/bin/python tools/gen_config_reference.py", file=sys.stderr)
            return 1
        print(f"{args.out} is up to date")
        return 0
    from idc.io import write_text

    write_text(args.out, text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
