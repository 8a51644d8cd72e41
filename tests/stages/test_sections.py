"""idc.stages.sections.train_scenes: plain scene names and the ``<scene>@<n>`` density entries."""

from __future__ import annotations

import pytest

from idc.config import load_config
from idc.errors import ConfigError
from idc.stages import rl_setup
from idc.stages.sections import train_scenes


def _cfg(tmp_path, *extra):
    return load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false",
                        "crowd=social_force", "env.t_max=4", *extra])


def test_density_entries_set_the_pedestrian_count_and_keep_the_scene(tmp_path):
    cfg = _cfg(tmp_path, "env.train_scenes=[eth,corridor,eth@3,corridor@0]")
    scenes = train_scenes(cfg)
    assert set(scenes) == {"corridor", "eth@3", "corridor@0"}  # eth is the composed scene itself
    assert scenes["corridor"].n_pedestrians == 10
    assert scenes["eth@3"].name == "eth" and scenes["eth@3"].n_pedestrians == 3
    assert scenes["eth@3"].polygon == cfg.scene.polygon
    assert scenes["corridor@0"].name == "corridor" and scenes["corridor@0"].n_pedestrians == 0
    multi = rl_setup.make_batch_sim(cfg, 8, seed=1, scenes=scenes)
    assert [s.scene.name for s in multi.sims] == ["eth", "corridor", "eth", "corridor"]
    assert [s.crowd.pos.shape[1] for s in multi.sims] == [15, 10, 3, 0]


@pytest.mark.parametrize("entry", ["eth@x", "eth@-1", "eth@"])
def test_bad_density_entry_is_a_config_error(tmp_path, entry):
    with pytest.raises(ConfigError, match=f"'{entry}'"):
        train_scenes(_cfg(tmp_path, f"env.train_scenes=[corridor,{entry}]"))


def test_a_condition_suffix_sets_whether_that_entrys_walkers_see_the_robot(tmp_path):
    cfg = _cfg(tmp_path, "crowd.robot_visible=true", "env.train_scenes=[eth,eth:blind,corridor@3:blind,corridor]")
    scenes = train_scenes(cfg)
    assert set(scenes) == {"eth:blind", "corridor@3:blind", "corridor"}
    assert scenes["eth:blind"].name == "eth" and scenes["eth:blind"].n_pedestrians == 15
    assert scenes["corridor@3:blind"].name == "corridor" and scenes["corridor@3:blind"].n_pedestrians == 3
    multi = rl_setup.make_batch_sim(cfg, 8, seed=1, scenes=scenes)
    assert [s.scene.name for s in multi.sims] == ["eth", "eth", "corridor", "corridor"]
    assert [s.crowd.params.robot_visible for s in multi.sims] == [True, False, False, True]
    assert [s._crowd_sees_robot for s in multi.sims] == [True, False, False, True]
    react = _cfg(tmp_path, "crowd.robot_visible=false", "env.train_scenes=[eth:reactive,eth]")
    multi = rl_setup.make_batch_sim(react, 4, seed=1, scenes=train_scenes(react))
    assert [s.crowd.params.robot_visible for s in multi.sims] == [True, False]


def test_a_bad_condition_suffix_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="'eth:deaf'.*blind, reactive"):
        train_scenes(_cfg(tmp_path, "env.train_scenes=[corridor,eth:deaf]"))
    rw = load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false",
                      "env.train_scenes=[eth,eth:blind]"])
    with pytest.raises(ConfigError, match="'eth:blind': a crowd condition needs crowd=social_force"):
        rl_setup.make_batch_sim(rw, 4, seed=1, scenes=train_scenes(rw))
