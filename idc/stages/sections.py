"""Config sections a stage composes for the envs it builds beyond its own scene: the other scenes of
``env.train_scenes``, the evaluation scenes and crowd, and the IRL loop's GOED-replay envs.

The stages call these once, at their boundary, and hand the results (typed sections or whole
:class:`idc.config.Config` copies) to the algorithms and the evaluator, which compose nothing themselves.
"""

from __future__ import annotations

import dataclasses

from idc.config import Config, CrowdConfig, SceneConfig, compose_section, load_config
from idc.errors import ConfigError

__all__ = ["eval_scene_config", "goed_replay_config", "goed_replay_configs", "train_scenes"]


def train_scenes(cfg: Config) -> dict[str, SceneConfig] | None:
    """{name: scene section} of ``env.train_scenes`` other than ``cfg``'s own scene (None when unset); an
    unknown scene is a one-line :class:`idc.errors.ConfigError`.

    An entry ``<scene>@<n>`` (labelled deviation: a crowd-density mix for training) is ``conf/scene/<scene>``
    with ``n_pedestrians = n``, e.g. ``env.train_scenes=[eth,corridor,eth@4,corridor@3]`` trains a quarter of
    the envs in each; a plain name keeps today's meaning. A suffix ``:blind`` or ``:reactive`` (a crowd mix,
    :func:`train_condition`) sets whether that entry's social-force walkers see the robot, e.g. ``eth:blind``
    or ``eth@8:blind``; without one the entry's crowd is ``crowd`` as composed."""
    names = cfg.env.train_scenes
    if not names:
        return None
    return {n: scene_section(n) for n in dict.fromkeys(names) if n != cfg.scene.name}


#: the crowd conditions a training entry may name (``<scene>[@<n>]:<condition>``), and robot_visible for each
TRAIN_CONDITIONS = {"blind": False, "reactive": True}


def train_condition(entry: str) -> str | None:
    """The crowd condition of an ``env.train_scenes`` entry (``blind``, ``reactive``), or None without one; an
    unknown one is a one-line :class:`ConfigError`."""
    _, sep, cond = entry.partition(":")
    if not sep:
        return None
    if cond not in TRAIN_CONDITIONS:
        raise ConfigError(f"env.train_scenes: '{entry}': the crowd condition after ':' must be one of "
                          f"{', '.join(TRAIN_CONDITIONS)}")
    return cond


def scene_section(entry: str) -> SceneConfig:
    """The scene section of one ``env.train_scenes`` entry: ``<scene>`` or ``<scene>@<n pedestrians>``, either
    with an optional ``:<condition>`` (:func:`train_condition`)."""
    train_condition(entry)
    name, sep, count = entry.partition(":")[0].partition("@")
    section = compose_section("scene", name, SceneConfig)
    if not sep:
        return section
    if not count.isdigit():
        raise ConfigError(f"env.train_scenes: '{entry}': the pedestrian count after '@' must be an integer >= 0")
    return dataclasses.replace(section, n_pedestrians=int(count))


def eval_scene_config(cfg: Config, scene: str, condition: str = "reactive") -> Config:
    """``cfg`` of the simulated evaluation cell (``condition``, ``scene``): the scene's conf/scene section (the
    composed one keeps its command-line overrides), the social-force crowd seeing the robot (reactive) or not
    (blind), task ``eval.task`` (:func:`idc.eval.conditions.cell_config` over :func:`eval_sections`)."""
    from idc.eval.conditions import cell_config

    return cell_config(cfg, condition, scene, eval_sections(cfg))


def goed_replay_config(cfg: Config, scene: str) -> Config:
    """``cfg`` with the GOED-replay env E_G of ``scene``: the scene and crowd sections of
    ``scene=<scene> crowd=zara_replay``, targets from the GOED train split (validation pedestrians stay held
    out for :mod:`idc.algos.irl.eval`)."""
    sub = load_config([f"scene={scene}", "crowd=zara_replay"])
    crowd = dataclasses.replace(sub.crowd, replay_split="train")
    return dataclasses.replace(cfg, scene=sub.scene, crowd=crowd)


def goed_replay_configs(cfg: Config) -> tuple[Config, ...]:
    """:func:`goed_replay_config` of every scene of ``goed.scenes``, in order (the IRL loop's E_G envs)."""
    return tuple(goed_replay_config(cfg, s) for s in cfg.goed.scenes)


def eval_sections(cfg: Config):
    """The config sections ``idc eval``'s cells are built from (:class:`idc.eval.conditions.Sections`): the
    conf/crowd defaults of the social-force and replay crowds and of the composed crowd's kind, and every scene
    of ``eval.scenes`` and ``eval.density_scene`` (the composed scene keeps its command-line overrides)."""
    from idc.eval.conditions import Sections

    kinds = dict.fromkeys(["social_force", "zara_replay", cfg.crowd.kind.value])
    names = dict.fromkeys([*cfg.eval.scenes, *([cfg.eval.density_scene] if cfg.eval.density else [])])
    return Sections(crowds={k: compose_section("crowd", k, CrowdConfig) for k in kinds},
                    scenes={n: cfg.scene if n == cfg.scene.name else compose_section("scene", n, SceneConfig)
                            for n in names})
