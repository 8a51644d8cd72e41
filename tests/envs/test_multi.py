"""MultiSim (idc/envs/multi.py): several scenes in one batch behave exactly like their own simulators."""

from __future__ import annotations

import numpy as np
import pytest

from idc.config import load_config
from idc.envs.multi import MultiSim, split_batch
from idc.params import make_sim
from idc.stages import rl_setup
from idc.stages.sections import train_scenes


def _cfg(tmp_path, *extra):
    return load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "reward.social=false",
                        "crowd=social_force", "env.t_max=4", *extra])


def test_split_batch():
    assert split_batch(60, 2) == [30, 30] and split_batch(7, 3) == [3, 2, 2]
    with pytest.raises(ValueError):
        split_batch(1, 2)


def test_multisim_envs_equal_their_own_scene_simulators(tmp_path):
    cfg = _cfg(tmp_path, "env.train_scenes=[eth,corridor]")
    multi = rl_setup.make_batch_sim(cfg, 5, seed=3, scenes=train_scenes(cfg))
    assert isinstance(multi, MultiSim) and [s.B for s in multi.sims] == [3, 2]
    assert [s.scene.name for s in multi.sims] == ["eth", "corridor"]
    alone = [make_sim(cfg, batch_size=3, seed=3),
             make_sim(rl_setup.scene_cfg(cfg, "corridor", train_scenes(cfg)), batch_size=2, seed=3 + 100_003)]
    multi.reset()
    for s in alone:
        s.reset()
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-1, 1, (5, 4))
        out = multi.step(a)
        o1, o2 = alone[0].step(a[:3]), alone[1].step(a[3:])
        np.testing.assert_array_equal(out["obs"], np.concatenate([o1["obs"], o2["obs"]]))
        np.testing.assert_array_equal(out["reward"], np.concatenate([o1["reward"], o2["reward"]]))
        np.testing.assert_array_equal(out["log"]["pose"], np.concatenate([o1["log"]["pose"], o2["log"]["pose"]]))
        done = np.flatnonzero(out["terminated"] | out["truncated"])
        multi.reset(done)
        alone[0].reset(done[done < 3])
        alone[1].reset(done[done >= 3] - 3)
    np.testing.assert_array_equal(multi.observe(), np.concatenate([s.observe() for s in alone]))


def test_multisim_reset_with_seeds_routes_each_seed_to_its_env(tmp_path):
    cfg = _cfg(tmp_path, "env.train_scenes=[eth,corridor]")
    multi = rl_setup.make_batch_sim(cfg, 4, seed=0, scenes=train_scenes(cfg))
    multi.reset(np.arange(4), seeds=[11, 12, 13, 14])
    solo = make_sim(rl_setup.scene_cfg(cfg, "corridor", train_scenes(cfg)), batch_size=2, seed=99)
    solo.reset(np.arange(2), seeds=[13, 14])
    np.testing.assert_array_equal(multi.sims[1].q, solo.q)


def test_unknown_training_scene_is_a_config_error(tmp_path):
    from idc.errors import ConfigError

    with pytest.raises(ConfigError, match="nowhere"):
        train_scenes(_cfg(tmp_path, "env.train_scenes=[eth,nowhere]"))


def test_training_scenes_come_from_the_stage(tmp_path):
    from idc.errors import IdcError

    with pytest.raises(IdcError, match="idc.stages.sections.train_scenes"):  # algos compose nothing
        rl_setup.make_batch_sim(_cfg(tmp_path, "env.train_scenes=[eth,corridor]"), 4)
