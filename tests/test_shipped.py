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
