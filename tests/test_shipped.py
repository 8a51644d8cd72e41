"""Shipped models (idc/shipped.py): a missing outputs/ file falls back to its copy under models/, never the other
way round."""

from __future__ import annotations

from idc import shipped
from idc.config import load_config


def _cfg(tmp_path):
    return load_config([f"paths.root={tmp_path}", "tracking.enabled=false"])


def test_outputs_file_wins_over_the_shipped_copy(tmp_path):
    cfg = _cfg(tmp_path)
    out = tmp_path / "outputs" / "rl" / "run" / "policy.pt"
    ship = tmp_path / "models" / "rl" / "run" / "policy.pt"
    ship.parent.mkdir(parents=True)
    ship.write_bytes(b"shipped")
    assert shipped.fallback(cfg, out, "policy") == ship  # outputs/ lacks it: the shipped copy
    out.parent.mkdir(parents=True)
    out.write_bytes(b"mine")
    assert shipped.fallback(cfg, out, "policy") == out  # the user's own file always wins


def test_no_fallback_outside_outputs_or_without_a_shipped_copy(tmp_path):
    cfg = _cfg(tmp_path)
    elsewhere = tmp_path / "somewhere" / "policy.pt"
    assert shipped.fallback(cfg, elsewhere, "policy") == elsewhere
    missing = tmp_path / "outputs" / "rl" / "nothing" / "policy.pt"
    assert shipped.fallback(cfg, missing, "policy") == missing


def test_sha256_of_a_known_file(tmp_path):
    f = tmp_path / "f"
    f.write_bytes(b"abc")
    assert shipped.sha256(f) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def test_a_shipped_file_that_differs_from_its_manifest_is_refused(tmp_path):
    import json

    import pytest

    from idc.checkpoint import CorruptCheckpointError

    cfg = _cfg(tmp_path)
    out = tmp_path / "outputs" / "rl" / "run" / "policy.pt"
    ship = tmp_path / "models" / "rl" / "run" / "policy.pt"
    ship.parent.mkdir(parents=True)
    ship.write_bytes(b"shipped")
    manifest = tmp_path / "models" / "MANIFEST.json"
    manifest.write_text(json.dumps({"entries": [{"path": "rl/run/policy.pt", "sha256": shipped.sha256(ship)}]}))
    assert shipped.fallback(cfg, out, "policy") == ship
    ship.write_bytes(b"damaged")
    with pytest.raises(CorruptCheckpointError, match=r"policy\.pt: shipped file differs from .*MANIFEST\.json") as e:
        shipped.fallback(cfg, out, "policy")
    assert "\n" not in str(e.value) and e.value.exit_code == 2
    manifest.write_text("{")
    with pytest.raises(CorruptCheckpointError, match="unreadable manifest"):
        shipped.fallback(cfg, out, "policy")
