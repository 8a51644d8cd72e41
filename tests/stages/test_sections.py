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
