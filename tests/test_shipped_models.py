"""The trained models shipped in models/ (tools/ship_models.py): every file the manifest names is there with
its checksum, the reward loads with the social feature layout, and every policy loads and fits the env that
`idc eval` builds for it in both scenes, so a fresh clone's `idc eval` runs them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from idc import shipped
from idc.config import load_config
from idc.stages.sections import eval_scene_config

MODELS = Path(__file__).resolve().parents[1] / "models"
MANIFEST = MODELS / "MANIFEST.json"


def _entries():
    return json.loads(MANIFEST.read_text())["entries"]


def test_manifest_lists_a_reward_and_the_three_policies():
    paths = [e["path"] for e in _entries()]
    assert "irl/eth/reward.pt" in paths
    for run in ("idc_sran", "idc", "adm_rl"):
        assert f"rl/{run}-eth-social_force-ppo-fast/policy.pt" in paths


@pytest.mark.parametrize("entry", _entries() if MANIFEST.is_file() else [], ids=lambda e: e["path"])
def test_shipped_file_matches_its_checksum(entry):
    f = MODELS / entry["path"]
    assert f.is_file(), f
    assert shipped.sha256(f) == entry["sha256"], f"{f} changed; rerun tools/ship_models.py"


def test_shipped_reward_loads_with_the_social_layout():
    from idc.envs.observation import SOCIAL_LAYOUT
    from idc.models.reward_net import load_reward

    load_reward(MODELS / "irl/eth/reward.pt", expected_feature_names=SOCIAL_LAYOUT.names)


@pytest.mark.parametrize("scene", ["eth", "corridor"])
def test_shipped_policies_fit_the_eval_envs(tmp_path, scene):
    """resolve_specs falls back to models/ (outputs/ is empty here) and every policy passes the env check."""
    from idc.eval import policies, runner

    cfg = load_config([f"paths.root={tmp_path}", f"paths.models={MODELS}", "tracking.enabled=false",
                       "eval.policies=[idc_sran,idc,adm_rl]"])
    specs = policies.resolve_specs(cfg)
    assert all(Path(s.path).is_relative_to(MODELS) for s in specs)
    runner.check_learned({scene: eval_scene_config(cfg, scene)}, specs)
