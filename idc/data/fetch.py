"""Fetch the ETH/UCY files into a checksummed local copy (the ``fetch`` stage's library code).

``fetch(source, dest, manifest)`` copies every file listed in a sha256 manifest (``sha256sum`` format,
``<64 hex>  <relative/path>``; :data:`MANIFEST` is the committed one for ``shared/data/eth_ucy``) from a
local directory or an http(s) base URL, verifies each file, and only then puts the verified tree at
``dest``. All files are first written to a temporary directory next to ``dest`` (same file system), so a
checksum mismatch, a missing file or an unreachable source raises :class:`FetchError` and leaves ``dest``
exactly as it was. Replacing an existing, stale ``dest`` is two renames (old → aside, new → dest) with a
roll-back if the second fails; POSIX cannot swap two directories atomically, so that window is the only
non-atomic step.

Sources:

* a local directory laid out like the manifest (e.g. ``/work/shared/data/eth_ucy``);
* an http(s) base URL of a mirror with the same layout (urllib, no extra dependency);
* :data:`UPSTREAM_BASE`, the raw Trajectron++ files at the pinned commit of the data README. Its paths
  differ (README "Source" table, :data:`UPSTREAM_PATHS`), and files that are not upstream (``README.md``)
  are skipped for that source, i.e. not required in ``dest`` either.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import tempfile
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path, PurePosixPath

from idc.errors import IdcError

log = logging.getLogger(__name__)

MANIFEST = Path(__file__).with_name("eth_ucy.sha256")
UPSTREAM_COMMIT = "1031c7bd1a444273af378c1ec1dcca907ba59830"
UPSTREAM_BASE = ("https://raw.githubusercontent.com/StanfordASL/Trajectron-plus-plus/"
                 f"{UPSTREAM_COMMIT}/experiments/pedestrians/raw/raw/")
DEFAULT_SOURCE = UPSTREAM_BASE
#: manifest path → path under :data:`UPSTREAM_BASE` (README "Source" table).
UPSTREAM_PATHS = {
    "eth/biwi_eth.txt": "all_data/biwi_eth.txt",
    "eth/train/biwi_eth_train.txt": "train/biwi_eth_train.txt",
    "eth/val/biwi_eth_val.txt": "val/biwi_eth_val.txt",
    "zara01/crowds_zara01.txt": "all_data/crowds_zara01.txt",
    "zara01/train/crowds_zara01_train.txt": "train/crowds_zara01_train.txt",
    "zara01/val/crowds_zara01_val.txt": "val/crowds_zara01_val.txt",
    "zara02/crowds_zara02.txt": "all_data/crowds_zara02.txt",
    "zara02/train/crowds_zara02_train.txt": "train/crowds_zara02_train.txt",
    "zara02/val/crowds_zara02_val.txt": "val/crowds_zara02_val.txt",
}
TIMEOUT_S = 30.0
_CHUNK = 1 << 16
_LINE = re.compile(r"^([0-9a-fA-F]{64}) [ *](.+)$")

Progress = Callable[[str], None]


class FetchError(IdcError, RuntimeError):
    """Fetching or verifying failed; ``str(e)`` is one line naming the file."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


def read_manifest(manifest: str | Path) -> dict[str, str]:
    """Parse a ``sha256sum``-format manifest into ``{relative posix path: lowercase hex digest}``."""
    manifest = Path(manifest)
    try:
        text = manifest.read_text(encoding="utf-8")
    except OSError as e:
        raise FetchError(f"{manifest}: cannot read manifest: {e.strerror or e}") from None
    entries: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        m = _LINE.match(line)
        if not m:
            raise FetchError(f"{manifest.name}:{n}: not a '<sha256>  <path>' line")
        digest, rel = m.group(1).lower(), m.group(2)
        p = PurePosixPath(rel)
        if p.is_absolute() or ".." in p.parts or rel != p.as_posix():
            raise FetchError(f"{manifest.name}:{n}: path {rel!r} must be relative and normalised")
        if rel in entries:
            raise FetchError(f"{manifest.name}:{n}: {rel} listed twice")
        entries[rel] = digest
    if not entries:
        raise FetchError(f"{manifest.name}: manifest lists no files")
    return entries


def make_manifest(root: str | Path) -> str:
    """The manifest text (sorted ``sha256sum`` lines) for every file under ``root``."""
    root = Path(root)
    files = sorted(p for p in root.rglob("*") if p.is_file())
    return "".join(f"{_sha256_file(p)}  {p.relative_to(root).as_posix()}\n" for p in files)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def _is_url(source: str) -> bool:
    return source.startswith(("http://", "https://"))


def _required(entries: dict[str, str], source: str) -> dict[str, str]:
    """Manifest entries that ``source`` can provide (all, except non-upstream files for upstream)."""
    if source.rstrip("/") == UPSTREAM_BASE.rstrip("/"):
        return {rel: d for rel, d in entries.items() if rel in UPSTREAM_PATHS}
    return entries


def verify(dest: str | Path, manifest: str | Path = MANIFEST, only: set[str] | None = None) -> list[Path]:
    """Check every manifest file (or those in ``only``) under ``dest``; return their paths in manifest order.

    Raises :class:`FetchError` naming the first missing or mismatching file.
    """
    dest = Path(dest)
    out = []
    for rel, digest in read_manifest(manifest).items():
        if only is not None and rel not in only:
            continue
        p = dest / rel
        if not p.is_file():
            raise FetchError(f"{rel}: missing in {dest}")
        got = _sha256_file(p)
        if got != digest:
            raise FetchError(f"{rel}: sha256 mismatch in {dest} (expected {digest[:12]}…, got {got[:12]}…)")
        out.append(p)
    return out


def _copy_one(source: str, rel: str, target: Path) -> str:
    """Copy ``rel`` from ``source`` to ``target``; return the sha256 of the bytes written."""
    h = hashlib.sha256()
    target.parent.mkdir(parents=True, exist_ok=True)
    if _is_url(source):
        upstream = source.rstrip("/") == UPSTREAM_BASE.rstrip("/")
        url = source.rstrip("/") + "/" + (UPSTREAM_PATHS[rel] if upstream else rel)
        try:
            with urllib.request.urlopen(url, timeout=TIMEOUT_S) as r, open(target, "wb") as f:
                for chunk in iter(lambda: r.read(_CHUNK), b""):
                    h.update(chunk)
                    f.write(chunk)
        except urllib.error.HTTPError as e:
            raise FetchError(f"{rel}: cannot download {url}: HTTP {e.code} {e.reason}") from None
        except urllib.error.URLError as e:
            raise FetchError(f"{rel}: cannot download {url}: {e.reason}") from None
        except (OSError, TimeoutError) as e:
            raise FetchError(f"{rel}: cannot download {url}: {e}") from None
    else:
        src = Path(source) / rel
        if not src.is_file():
            raise FetchError(f"{rel}: missing in source {source}")
        with open(src, "rb") as fi, open(target, "wb") as fo:
            for chunk in iter(lambda: fi.read(_CHUNK), b""):
                h.update(chunk)
                fo.write(chunk)
    return h.hexdigest()


def fetch(source: str | Path, dest: str | Path, manifest: str | Path = MANIFEST,
          progress: Progress | None = None) -> list[Path]:
    """Copy and verify the manifest's files from ``source`` into ``dest``; return their paths.

    Args:
        source: local directory, or http(s) base URL (:data:`DEFAULT_SOURCE` = upstream Trajectron++).
        dest: target directory; created (with parents) if absent; its parent holds the temp dir.
        manifest: sha256 manifest (default :data:`MANIFEST`).
        progress: optional callback receiving one human-readable line per event.
    Returns:
        Paths under ``dest`` of the verified files, in manifest order. If ``dest`` already holds all of
        them verified, nothing is copied (reported through ``progress`` and the log).
    Raises:
        FetchError: one line naming the file, for a missing file, a checksum mismatch, an unreachable
            source or an unreadable manifest; ``dest`` is then left untouched.
    """
    say = progress or (lambda msg: None)
    source, dest = str(source), Path(dest)
    entries = _required(read_manifest(manifest), source)
    if dest.exists() and not dest.is_dir():
        raise FetchError(f"{dest}: destination exists and is not a directory")
    if dest.is_dir():
        try:
            files = verify(dest, manifest, only=set(entries))
        except FetchError as e:
            say(f"{dest} is incomplete or stale ({e}); fetching again")
        else:
            msg = f"{dest} already holds all {len(files)} files, verified; nothing to do"
            log.info(msg)
            say(msg)
            return files
    if not _is_url(source) and not Path(source).is_dir():
        raise FetchError(f"source directory {source} does not exist")

    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.fetch-", dir=dest.parent))
    try:
        for n, (rel, digest) in enumerate(entries.items(), 1):
            got = _copy_one(source, rel, tmp / rel)
            if got != digest:
                raise FetchError(f"{rel}: sha256 mismatch from {source} (expected {digest[:12]}…, "
                                 f"got {got[:12]}…)")
            say(f"[{n}/{len(entries)}] {rel} verified")
        _swap_in(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    files = [dest / rel for rel in entries]
    log.info("fetched %d files from %s into %s", len(files), source, dest)
    say(f"fetched {len(files)} files into {dest}")
    return files


def _swap_in(new: Path, dest: Path) -> None:
    """Put directory ``new`` at ``dest``: one rename if ``dest`` is absent, else two with roll-back."""
    if not dest.exists():
        os.replace(new, dest)
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
    aside.rmdir()
    os.replace(dest, aside)
    try:
        os.replace(new, dest)
    except OSError:
        os.replace(aside, dest)
        raise
    shutil.rmtree(aside, ignore_errors=True)
