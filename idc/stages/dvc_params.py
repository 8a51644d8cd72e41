"""The params of each dvc.yaml stage, derived from what the stage reads (:data:`STAGE_READS`, the one declaration)
and from the conf/ files it composes (Hydra's defaults list of the stage's command, and the files that its
:data:`STAGE_COMPOSES` function of :mod:`idc.stages.sections` composes while it runs).

A file composed at a section the stage reads whole (``conf/algo/ppo.yaml`` at ``algo``) is a whole-file param;
of any other composed file (``conf/config.yaml``, ``conf/profile/<profile>.yaml``, both at the top level) the
param is the keys the stage reads, plus ``defaults`` when the file has one (it chooses the other files). The
profile file is written ``conf/profile/${profile}.yaml`` (params.yaml chooses it), so its keys must be the same
in every profile: a profile without a key that a stage reads in another one is an error naming both.

``python -m idc.stages.dvc_params`` prints the params block of every stage; tests/test_dvc_params.py checks
that dvc.yaml has exactly these. Torch-free.
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path

import yaml

from idc.config import CONF_DIR, config_groups, load_config
from idc.errors import ConfigError
from idc.stages import sections
from idc.stages.pipeline import STAGES, PipelineStage

__all__ = ["PROFILES", "STAGE_COMPOSES", "STAGE_READS", "composed_files", "covers", "dvc_params", "file_keys",
           "reads_key", "stage_params"]

#: The config each pipeline stage (idc/stages/<module>.py) reads, by key of its composed config: a whole
#: section (``algo``) or one key (``data.dt``). Paths, tracking, the launcher and the profile's name are read
#: by no stage's results. IRL, RL: what reward.pt / policy.pt record (``REWARD_CONFIG_KEYS`` in
#: idc/stages/irl.py, ``POLICY_CONFIG_KEYS`` in idc/stages/rl.py), and RL's scripted DAgger teacher reads
#: ``sim.kp``/``kv``/``v_pref``. eval: learned policies carry their own env settings, the scripted baselines
#: read ``sim.*`` and the simulated cells ``scene``/``crowd``/``env``/``robot``; the replay condition reads
#: ``data.dt`` and ``goed.box_pad``. (Declared here, outside every stage's imports, so that editing it
#: changes no stage's code deps.)
STAGE_READS: dict[str, tuple[str, ...]] = {
    "fetch": ("data.source",),
    "goed": ("goed", "data.dt"),
    "irl": ("seed", "scene", "crowd", "robot", "env", "irl", "goed", "data.dt"),
    "rl": ("seed", "rl", "algo", "reward", "env", "robot", "scene", "crowd", "sim.kp", "sim.kv", "sim.v_pref"),
    "eval": ("seed", "sim.kp", "sim.kv", "sim.v_pref", "eval", "scene", "crowd", "env", "robot", "data.dt",
             "goed.box_pad"),
}

#: The function of :mod:`idc.stages.sections` each stage calls to compose the sections it reads beyond its own
#: config (the other scenes and crowds): their conf/ files are the stage's params too.
STAGE_COMPOSES: dict[str, str] = {"irl": "goed_replay_configs", "rl": "train_scenes", "eval": "eval_sections"}

PROFILES = ("quick", "default", "paper")
PROFILE_PATH = "conf/profile/${profile}.yaml"


def _rel(config_path: str) -> str:
    return f"conf/{config_path}.yaml"


@functools.cache
def _defaults(overrides: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """(file, package) of every conf/ file Hydra merges for ``overrides``, in merge order (``package`` '' is
    the top level)."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        dl = GlobalHydra.instance().config_loader().compute_defaults_list("config", list(overrides), RunMode.RUN)
    return tuple((_rel(d.config_path), d.package or "") for d in dl.defaults
                 if d.config_path and not d.config_path.startswith("hydra/"))


def stage_overrides(stage: PipelineStage, profile: str) -> list[str]:
    """The config overrides of a stage's command (``profile=<profile>`` for a profiled stage)."""
    return [*(a for a in stage.args if "=" in a), *([f"profile={profile}"] if stage.profiled else [])]


def kind(stage: PipelineStage) -> str:
    """The key of a stage in :data:`STAGE_READS` (``rl`` for ``rl@idc``)."""
    return stage.name.split("@")[0]


@contextlib.contextmanager
def _recording(seen: list[tuple[str, ...]]):
    """Record the group choices every ``compose_section`` / ``load_config`` of :mod:`idc.stages.sections` composes
    (the sections taken from them are those groups)."""
    compose_section, load = sections.compose_section, sections.load_config

    def rec_section(group, choice, schema):
        seen.append((f"{group}={choice}",))
        return compose_section(group, choice, schema)

    def rec_load(overrides=None):
        seen.append(tuple(overrides or ()))
        return load(overrides)

    sections.compose_section, sections.load_config = rec_section, rec_load
    try:
        yield
    finally:
        sections.compose_section, sections.load_config = compose_section, load


def composed_files(stage: PipelineStage, profile: str) -> tuple[tuple[str, str], ...]:
    """(file, package) of every conf/ file the stage's config comes from: its own composition and the sections
    its :data:`STAGE_COMPOSES` function composes (only the files of the groups taken)."""
    return _composed(kind(stage), tuple(stage_overrides(stage, profile)))


@functools.cache
def _composed(stage_kind: str, overrides: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    groups = set(config_groups())
    files = list(_defaults(tuple(o for o in overrides if o.split("=", 1)[0] in groups)))  # the group choices
    fn = STAGE_COMPOSES.get(stage_kind)
    if fn:
        seen: list[tuple[str, ...]] = []
        with _recording(seen):
            getattr(sections, fn)(load_config(["tracking.enabled=false", *overrides]))
        for choices in seen:
            groups = {c.split("=", 1)[0] for c in choices}
            files += [(f, p) for f, p in _defaults(choices) if p.split(".")[0] in groups]
    return tuple(dict.fromkeys(files))


def _leaves(data, prefix: str = "") -> list[str]:
    """Dotted paths of a YAML mapping's leaves (a list or an empty mapping is a leaf, as in DVC's params)."""
    out = []
    for k, v in data.items():
        path = f"{prefix}{k}"
        out += _leaves(v, f"{path}.") if isinstance(v, dict) and v else [path]
    return out


@functools.cache
def _file_data(root: str, rel: str) -> dict:
    return yaml.safe_load((Path(root) / rel).read_text()) or {}


def file_keys(rel: str, root: Path | None = None) -> list[str]:
    """The leaves of a conf/ file (``defaults`` is one leaf)."""
    return _leaves(_file_data(str(root or CONF_DIR.parent), rel))


def covers(read: str, path: str) -> bool:
    """Whether reading config key ``read`` reads (part of) config key ``path``."""
    return path == read or path.startswith(read + ".") or read.startswith(path + ".")


def _existing(data: dict, path: str) -> str | None:
    """``path`` if the mapping has it, else its longest prefix that is a leaf of it (None if neither)."""
    node, parts = data, path.split(".")
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
        if not isinstance(node, dict) or not node:
            return ".".join(parts[: i + 1])
    return path


def _full(package: str, key: str) -> str:
    return f"{package}.{key}" if package else key


def reads_key(stage: PipelineStage, profile: str, rel: str, key: str, root: Path | None = None) -> bool:
    """Whether the stage reads leaf ``key`` of conf/ file ``rel`` (``defaults``: any of the file's keys)."""
    reads = STAGE_READS[kind(stage)]
    packages = [p for f, p in composed_files(stage, profile) if f == rel]
    if key == "defaults":
        return any(reads_key(stage, profile, rel, k, root) for k in file_keys(rel, root) if k != "defaults")
    return any(covers(r, _full(p, key)) for p in packages for r in reads)


def stage_params(stage: PipelineStage, profile: str) -> dict[str, list[str] | None]:
    """{file: keys, or None for the whole file} of one stage in one profile."""
    reads = STAGE_READS[kind(stage)]
    out: dict[str, list[str] | None] = {}
    for rel, package in composed_files(stage, profile):
        if package and any(package == r or package.startswith(r + ".") for r in reads):
            out[rel] = None
            continue
        data = _file_data(str(CONF_DIR.parent), rel)
        keys = []
        for r in reads:
            if r == package or r.startswith(package + ".") or not package:
                rest = r[len(package) + 1:] if package else r
                key = _existing(data, rest)
                if key and key != "defaults" and key not in keys:
                    keys.append(key)
        whole = [k for k in data if k != "defaults"]
        if keys and all(any(covers(r, _full(package, k)) and len(r) <= len(_full(package, k)) for r in reads)
                        for k in whole):
            out[rel] = None
        elif keys and rel not in out:
            out[rel] = (["defaults"] if "defaults" in data else []) + sorted(
                keys, key=lambda k: list(data).index(k.split(".")[0]))
    return out


def dvc_params(stage: PipelineStage) -> dict[str, list[str] | None]:
    """:func:`stage_params` as dvc.yaml writes it: the profile file as ``conf/profile/${profile}.yaml``, the
    same keys in every profile (a :class:`ConfigError` names a profile that lacks one)."""
    per = {p: stage_params(stage, p) for p in PROFILES}
    if not stage.profiled:
        return per[PROFILES[0]]
    keys = {p: per[p].pop(f"conf/profile/{p}.yaml", []) for p in PROFILES}
    union = sorted({k for ks in keys.values() for k in ks or []})
    for p, ks in keys.items():
        if set(ks or []) != set(union):
            missing = sorted(set(union) - set(ks or []))
            raise ConfigError(f"conf/profile/{p}.yaml has no key {', '.join(missing)}, which stage {stage.name} "
                              f"reads in another profile (dvc.yaml names the same keys for every profile: add it "
                              f"to conf/profile/{p}.yaml)")
    first = per[PROFILES[0]]
    for p in PROFILES[1:]:
        if per[p] != first:
            raise ConfigError(f"stage {stage.name}: profile {p} composes other conf/ files than {PROFILES[0]}")
    return {**first, **({PROFILE_PATH: union} if union else {})}


def main() -> None:
    for stage in STAGES:
        print(f"{stage.name}:\n  params:")
        for rel, keys in dvc_params(stage).items():
            print(f"    - {rel}:" + "".join(f"\n        - {k}" for k in keys or []))


if __name__ == "__main__":
    main()
