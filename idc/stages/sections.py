"""Config sections a stage composes for the envs it builds beyond its own scene: the other scenes of
``env.train_scenes``, the evaluation scenes and crowd, and the IRL loop's GOED-replay envs.

The stages call these once, at their boundary, and hand the results (typed sections or whole
:class:`idc.config.Config` copies) to the algorithms and the evaluator, which compose nothing themselves.
"""

from __future__ import annotations

import dataclasses

from idc.config import Config, CrowdConfig, SceneConfig, TaskMode, compose_section, load_config

__all__ = ["eval_scene_config", "goed_replay_config", "goed_replay_configs", "train_scenes"]


def train_scenes(cfg: Config) -> dict[str, SceneConfig] | None:
    """{name: scene section} of ``env.train_scenes`` other than ``cfg``'s own scene (None when unset); an
    unknown scene is a one-line :class:`idc.errors.ConfigError`."""
    names = cfg.env.train_scenes
    if not names:
        return None
    return {n: compose_section("scene", n, SceneConfig) for n in dict.fromkeys(names) if n != cfg.scene.name}


def eval_scene_config(cfg: Config, scene: str) -> Config:
    """``cfg`` with scene ``scene``, the evaluation crowd ``eval.crowd`` and task ``eval.task``.

    The scene and crowd sections come from ``conf/scene/<scene>.yaml`` and ``conf/crowd/<eval.crowd>.yaml``
    (composed by :func:`idc.config.compose_section`), except that the already composed section is kept, with
    its command-line overrides, when it is of that name or kind.
    """
    sc = cfg.scene if cfg.scene.name == scene else compose_section("scene", scene, SceneConfig)
    kind = cfg.eval.crowd.value
    cr = cfg.crowd if cfg.crowd.kind.value == kind else compose_section("crowd", kind, CrowdConfig)
    env = dataclasses.replace(cfg.env, task=TaskMode(cfg.eval.task))
    return dataclasses.replace(cfg, scene=sc, crowd=cr, env=env)


def goed_replay_config(cfg: Config, scene: str) -> Config:
    """``cfg`` with the GOED-replay env E_G of ``scene``: the scene and crowd sections of
    ``scene=<scene> crowd=zara_replay``, targets from the GOED train split (validation pedestrians stay held
    out for :mod:`idc.algos.irl_eval`)."""
    sub = load_config([f"scene={scene}", "crowd=zara_replay"])
    crowd = dataclasses.replace(sub.crowd, replay_split="train")
    return dataclasses.replace(cfg, scene=sub.scene, crowd=crowd)


def goed_replay_configs(cfg: Config) -> tuple[Config, ...]:
    """:func:`goed_replay_config` of every scene of ``goed.scenes``, in order (the IRL loop's E_G envs)."""
    return tuple(goed_replay_config(cfg, s) for s in cfg.goed.scenes)
