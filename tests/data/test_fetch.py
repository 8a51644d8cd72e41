"""fetch: verified, atomic, idempotent copies of the ETH/UCY files; one-line errors naming the file."""

from __future__ import annotations

import io
import re
import shutil
import urllib.request
from pathlib import Path

import pytest

from idc.data import fetch as F
from idc.data.fetch import MANIFEST, FetchError, fetch, make_manifest, read_manifest, verify


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_committed_manifest_lists_every_data_file(data_source):
    assert MANIFEST.read_text() == make_manifest(data_source)
    entries = read_manifest(MANIFEST)
    assert "README.md" in entries and len(entries) == 10


def test_upstream_paths_match_the_readme_table(data_source):
    table = {}
    for line in (data_source / "README.md").read_text().splitlines():
        m = re.match(r"\| (\S+\.txt) \| \S+ \| (\S+) \| experiments/pedestrians/raw/raw/(\S+) \|", line)
        if m:
            table[m.group(1)] = m.group(3)
            assert m.group(2) in (F.UPSTREAM_COMMIT, "〃")
    assert table == F.UPSTREAM_PATHS
    assert F.UPSTREAM_COMMIT in F.UPSTREAM_BASE and set(F.UPSTREAM_PATHS) == set(read_manifest(MANIFEST)) - {
        "README.md"}


def test_fetch_local_then_idempotent(data_source, tmp_path):
    dest = tmp_path / "raw" / "eth_ucy"
    msgs: list[str] = []
    files = fetch(data_source, dest, MANIFEST, progress=msgs.append)
    assert [p.relative_to(dest).as_posix() for p in files] == list(read_manifest(MANIFEST))
    for p in files:
        assert p.read_bytes() == (data_source / p.relative_to(dest)).read_bytes()
    assert verify(dest) == files
    assert _leftovers(dest.parent) == []
    stamps = {p: p.stat().st_mtime_ns for p in files}

    msgs.clear()
    again = fetch(data_source, dest, MANIFEST, progress=msgs.append)
    assert again == files
    assert len(msgs) == 1 and "nothing to do" in msgs[0]
    assert {p: p.stat().st_mtime_ns for p in files} == stamps


@pytest.fixture
def source_copy(data_source, tmp_path) -> Path:
    src = tmp_path / "src"
    shutil.copytree(data_source, src)
    return src


def test_checksum_mismatch_leaves_dest_absent(source_copy, tmp_path):
    bad = source_copy / "zara01" / "crowds_zara01.txt"
    data = bytearray(bad.read_bytes())
    data[1000] ^= 0x01
    bad.write_bytes(bytes(data))
    dest = tmp_path / "out" / "eth_ucy"
    with pytest.raises(FetchError) as err:
        fetch(source_copy, dest, MANIFEST)
    msg = str(err.value)
    assert msg.startswith("zara01/crowds_zara01.txt: sha256 mismatch") and "\n" not in msg
    assert not dest.exists() and _leftovers(dest.parent) == []


def test_failure_leaves_existing_dest_untouched(source_copy, data_source, tmp_path):
    dest = tmp_path / "out"
    fetch(data_source, dest, MANIFEST)
    stale = dest / "eth" / "biwi_eth.txt"
    stale.write_text("stale\n")  # dest no longer verifies, so fetch tries again ...
    (source_copy / "zara02" / "val" / "crowds_zara02_val.txt").unlink()  # ... from a broken source
    with pytest.raises(FetchError, match=r"^zara02/val/crowds_zara02_val.txt: missing in source"):
        fetch(source_copy, dest, MANIFEST)
    assert stale.read_text() == "stale\n" and _leftovers(tmp_path) == []
    fetch(data_source, dest, MANIFEST)  # a good source replaces the stale copy
    assert verify(dest)[1].read_bytes() == (data_source / "eth" / "biwi_eth.txt").read_bytes()
    assert _leftovers(tmp_path) == []


def test_missing_file_error(source_copy, tmp_path):
    (source_copy / "README.md").unlink()
    dest = tmp_path / "out"
    with pytest.raises(FetchError) as err:
        fetch(source_copy, dest, MANIFEST)
    assert str(err.value) == f"README.md: missing in source {source_copy}"
    assert not dest.exists()


def test_unreachable_url_is_a_one_line_error(tmp_path):
    dest = tmp_path / "out"
    with pytest.raises(FetchError) as err:
        fetch("http://127.0.0.1:9/", dest, MANIFEST)
    msg = str(err.value)
    assert msg.startswith("README.md: cannot download http://127.0.0.1:9/README.md:") and "\n" not in msg
    assert not dest.exists() and _leftovers(tmp_path) == []


def test_other_errors(tmp_path, data_source):
    with pytest.raises(FetchError, match="source directory .* does not exist"):
        fetch(tmp_path / "nowhere", tmp_path / "out", MANIFEST)
    bad = tmp_path / "bad.sha256"
    bad.write_text("0123  eth/biwi_eth.txt\n")
    with pytest.raises(FetchError, match=r"^bad.sha256:1: not a"):
        fetch(data_source, tmp_path / "out", bad)
    bad.write_text("0" * 64 + "  ../escape.txt\n")
    with pytest.raises(FetchError, match="must be relative"):
        read_manifest(bad)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(FetchError, match="not a directory"):
        fetch(data_source, tmp_path / "afile", MANIFEST)


def test_http_path_maps_upstream_names(data_source, tmp_path, monkeypatch):
    """Offline: urlopen is served from the local copy, to check URL mapping and the download code path."""
    requested = []
    reverse = {F.UPSTREAM_BASE + up: rel for rel, up in F.UPSTREAM_PATHS.items()}

    def fake_urlopen(url, timeout):
        requested.append(url)
        rel = reverse.get(url) or url.removeprefix("http://mirror.invalid/data/")
        return io.BytesIO((data_source / rel).read_bytes())

    monkeypatch.setattr(urllib.request, "urlopen", fake_urlopen)
    up = fetch(F.DEFAULT_SOURCE, tmp_path / "up", MANIFEST)
    assert sorted(requested) == sorted(reverse) and len(up) == 9  # README.md is not upstream
    assert fetch(F.DEFAULT_SOURCE, tmp_path / "up", MANIFEST) == up  # idempotent for that source too
    requested.clear()
    mirror = fetch("http://mirror.invalid/data", tmp_path / "mirror", MANIFEST)
    assert len(mirror) == 10 and requested[0] == "http://mirror.invalid/data/README.md"
