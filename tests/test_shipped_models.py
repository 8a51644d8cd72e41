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


def test_shipped_reward_loads_with_the_memory_layout():
    from idc.envs.observation import SOCIAL_MEMORY_LAYOUT
    from idc.models.reward_net import load_reward

    net = load_reward(MODELS / "irl/eth/reward.pt", expected_feature_names=SOCIAL_MEMORY_LAYOUT.names,
                      expected_layout_version=SOCIAL_MEMORY_LAYOUT.version)
    assert net.in_dim == SOCIAL_MEMORY_LAYOUT.dim


@pytest.mark.parametrize("scene", ["eth", "corridor"])
def test_shipped_policies_fit_the_eval_envs(tmp_path, scene):
    """resolve_specs falls back to models/ (outputs/ is empty here) and every policy passes the env check."""
    from idc.eval import policies, runner

    cfg = load_config([f"paths.root={tmp_path}", f"paths.models={MODELS}", "tracking.enabled=false",
                       "eval.policies=[idc_sran,idc,adm_rl]"])
    specs = policies.resolve_specs(cfg)
    assert all(Path(s.path).is_relative_to(MODELS) for s in specs)
    runner.check_learned({scene: eval_scene_config(cfg, scene)}, specs)


# --------------------------------------------------------------------------------------------- re-export
def _as_version_1(path: Path) -> None:
    """Rewrite a checkpoint in the layout idc wrote before :mod:`idc.checkpoint` (one dict per kind, format 1)."""
    import torch

    from idc import checkpoint

    kind = "reward" if path.name == "reward.pt" else "policy"
    c = checkpoint.load(path, kind)
    if kind == "reward":
        payload = {"kind": "idc.reward_net", "format": 1, "state_dict": c.tensors["net"], **c.meta,
                   "config": c.config, "extra": c.state["extra"]}
    else:
        payload = {"kind": "idc.policy", "format": 1, **c.tensors, "optimizer": c.state["optimizer"], **c.meta,
                   "config": c.config, "git_commit": c.state["git_commit"], "extra": c.state["extra"]}
    with open(path, "wb") as fh:
        torch.save(payload, fh)


def _ship_models():
    import importlib.util

    spec = importlib.util.spec_from_file_location("ship_models", MODELS.parent / "tools" / "ship_models.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_reexport_keeps_every_action_and_changes_only_the_hashes(tmp_path, capsys):
    """``tools/ship_models.py --reexport`` on the shipped models written in the previous checkpoint version:
    every policy gives the same mean actions (what ``idc eval`` runs) on fixed observations and the reward the
    same values; the manifest changes only in sha256/bytes; a second re-export changes no byte."""
    import shutil

    import numpy as np
    import torch

    from idc import checkpoint
    from idc.eval.policies import Learned
    from idc.models.reward_net import load_reward

    models = tmp_path / "models"
    shutil.copytree(MODELS, models)
    pts = [models / e["path"] for e in _entries() if e["path"].endswith(".pt")]
    for p in pts:
        _as_version_1(p)
    rng = np.random.default_rng(0)

    def outputs():
        res = {}
        for p in pts:
            if p.name == "reward.pt":
                net = load_reward(p)
                res[p] = net(torch.as_tensor(rng_obs[net.in_dim], dtype=torch.float32)).detach().numpy()
            else:
                loaded = Learned(p.parent.name, str(p)).loaded
                res[p] = loaded.act(rng_obs[loaded.obs_dim])
        return res

    rng_obs = {d: rng.uniform(-1.5, 1.5, (64, d)) for d in (24, 26, 30)}
    before = outputs()
    assert {checkpoint.load(p, ("policy", "reward")).version for p in pts} == {1}
    old_manifest = json.loads((models / "MANIFEST.json").read_text())
    assert _ship_models().main(["--reexport", "--models", str(models)]) == 0
    after = outputs()
    for p in pts:
        assert np.array_equal(before[p], after[p]), p
        assert checkpoint.load(p, ("policy", "reward")).version == checkpoint.VERSION
    new_manifest = json.loads((models / "MANIFEST.json").read_text())
    for old, new in zip(old_manifest["entries"], new_manifest["entries"], strict=True):
        assert {k: v for k, v in old.items() if k not in ("sha256", "bytes")} == \
               {k: v for k, v in new.items() if k not in ("sha256", "bytes")}
        f = models / new["path"]
        assert new["sha256"] == shipped.sha256(f) and new["bytes"] == f.stat().st_size
    assert {k: v for k, v in old_manifest.items() if k != "entries"} == \
           {k: v for k, v in new_manifest.items() if k != "entries"}
    first = {p: p.read_bytes() for p in pts}
    assert _ship_models().main(["--reexport", "--models", str(models)]) == 0
    assert {p: p.read_bytes() for p in pts} == first
    assert "version 1 -> 2" in capsys.readouterr().out


def test_committed_models_are_in_the_current_version():
    from idc import checkpoint

    for e in _entries():
        if e["path"].endswith(".pt"):
            c = checkpoint.load(MODELS / e["path"], "reward" if e["path"].endswith("reward.pt") else "policy")
            assert c.version == checkpoint.VERSION, f"{e['path']}: rerun tools/ship_models.py --reexport"
