"""conf/experiment/a2c_scratch.yaml: A2C from a random initialisation (issue 21)."""

from __future__ import annotations

from idc.config import load_config
from idc.stages import rl_setup
from idc.stages.sections import train_scenes


def test_a2c_scratch_is_a2c_without_any_warm_start(tmp_path):
    cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "experiment=a2c_scratch"])
    assert cfg.algo.name.value == "a2c" and cfg.algo.epochs * cfg.algo.minibatches > 1
    assert not rl_setup.imitates(cfg) and cfg.rl.bc_teacher is None and cfg.rl.init_policy is None
    assert cfg.rl.critic_warmup == 0
    scenes = train_scenes(cfg)
    assert {s.name for s in scenes.values()} | {cfg.scene.name} == {"eth", "corridor"}  # ZARA stays held out
    assert cfg.algo.frames_per_batch % cfg.algo.num_envs == 0
