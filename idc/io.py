"""Atomic file writes, and a stage's outputs written as one unit.

* :func:`atomic_path`: write to a temporary file in the same directory, then ``os.replace``. A crash or a bad
  input never leaves a half-written table, figure or checkpoint behind. A write that fails (a full disk, a
  read-only folder) is one :class:`WriteError` line naming the file.
* :func:`stage_output`: a stage writes all its files into a temporary sibling folder
  (``.<name>.tmp-<pid>-<token>``), records them in ``manifest.json`` (file names, sizes and SHA-256) and swaps
  the folder into place at once (Linux ``renameat2(RENAME_EXCHANGE)``; elsewhere two renames, which the next
  run repairs if a kill falls between them). A reader never sees files of two runs; the temp folders and
  files a killed run left behind are removed by the next run writing there (:func:`clean_leftovers`).
* :func:`verify_unit`: readers (``idc irl train`` reading GOED, ``idc rl train`` the reward, ``idc eval``
  the policies, and so ``dvc repro``) refuse a folder whose files are not the ones its manifest lists.
* :func:`preflight`: before any work a stage checks that its output folder is writable and that the disk
  has room for the stage's estimated output size (:func:`idc.stages.budget.output_bytes`), and reports the free space.
"""

from __future__ import annotations

import contextlib
import errno as _errno
import hashlib
import json
import os
import re
import secrets
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from idc.errors import IdcError

MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1


class WriteError(IdcError, OSError):
    """An output could not be written (no space, no permission, a read-only file system); still an
    ``OSError`` for callers that catch one."""


class UnitError(IdcError):
    """A stage output folder whose files do not belong together (another run's file among them)."""


#: Open (not yet committed) output units of this process: their temp folder -> the folder they replace
_PENDING: dict[Path, Any] = {}  # OutputUnit
#: What a stage has kept on disk so far (the last checkpoint), for the one line Ctrl-C prints
_KEPT: list[str] = []


def _display(path: Path) -> Path:
    """``path`` as the user will find it: a file inside an open unit's temp folder is named at its final place."""
    for tmp, unit in _PENDING.items():
        try:
            return unit.dest / Path(path).relative_to(tmp)
        except ValueError:
            continue
    return Path(path)


def _write_error(path: Path, exc: OSError) -> WriteError:
    if isinstance(exc, WriteError):  # already one line naming its file
        return exc
    reason = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
    m = None if exc.strerror else re.search(r"\[errno (\d+)\]", str(exc), re.IGNORECASE)
    if m:  # pyarrow's "Error writing bytes to file. Detail: [errno 28] No space left on device"
        reason = os.strerror(int(m.group(1)))
    return WriteError(f"{_display(path)}: cannot write ({reason})")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed.

    The temporary name carries this process id (``.<name>.<pid>.<random>.tmp<suffix>``), so that the next run
    can tell a killed run's leftover from a live writer's file. An ``OSError`` while writing (ENOSPC, EACCES,
    EROFS, ...) becomes a one-line :class:`WriteError` naming ``path``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp" + path.suffix,
                                   dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc) from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; outputs are ordinary files
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except OSError as exc:
        raise _write_error(path, exc) from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_csv(path: str | Path, df) -> Path:
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)
    return Path(path)


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    return Path(path)


# --------------------------------------------------------------------------------------------- preflight
def _human(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def _probe(folder: Path) -> None:
    """Create and remove one small file in ``folder`` (raises the OSError a real write would)."""
    fd, name = tempfile.mkstemp(prefix=f".probe.{os.getpid()}.", suffix=".tmp", dir=folder)
    try:
        os.write(fd, b"idc")
    finally:
        os.close(fd)
        os.unlink(name)


def _nearest_existing(path: Path) -> Path:
    for p in path.parents:
        try:
            if p.is_dir():
                return p
        except OSError:
            continue
    return path


def preflight(dest: str | Path, stage: str, need: int = 0) -> str:
    """Check, before any work, that ``dest`` (a stage's output folder) can be written: its parent is created
    if need be, a file is created and removed in the parent (where the unit's temp folder goes) and in
    ``dest`` if it exists (checkpoints are updated in place), and the disk has ``need`` bytes free (the new
    unit is written beside the old one). Returns one line naming the folder and the free space; raises a
    one-line :class:`WriteError` naming the folder otherwise."""
    dest = Path(dest)
    where = dest.parent
    try:
        try:
            where.mkdir(parents=True, exist_ok=True)
        except OSError:
            where = _nearest_existing(where)  # name the folder that refuses
            raise
        _probe(where)
        if dest.is_dir():
            where = dest
            _probe(dest)
        free = shutil.disk_usage(dest.parent).free
    except OSError as exc:
        reason = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
        hint = " (set paths.root or paths.outputs to a writable folder)" if exc.errno in (
            _errno.EACCES, _errno.EPERM, _errno.EROFS) else ""
        raise WriteError(f"{where}: output folder is not writable ({reason}){hint}") from None
    if free < need:
        raise WriteError(f"{dest.parent}: not enough free space for the {stage} outputs ({_human(free)} free, "
                         f"about {_human(need)} needed); free some space or set paths.root or paths.outputs to a "
                         "larger disk")
    return f"{stage}: output {dest} ({_human(free)} free" + (f", about {_human(need)} needed)" if need else ")")


# --------------------------------------------------------------------------------------------- leftovers
_UNIT_TMP = re.compile(r"^\.(?P<name>.+)\.(?:tmp|old)-(?P<pid>\d+)-[0-9a-f]+$")
_FILE_TMP = re.compile(r"^\..+\.(?P<pid>\d+)\.[a-z0-9_]{8}\.tmp(\.[^.]*)?$")
_LEGACY_FILE_TMP = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp(\.[^.]*)?$")  # atomic_path before the pid was named


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_leftovers(dest: str | Path) -> list[Path]:
    """Remove what killed runs left around ``dest``: unit temp folders beside it, half-written temp files in
    it (or its subfolders), and restore ``dest`` from its parked copy if a kill fell inside a two-rename swap.
    Leftovers of a process that is still alive are left alone. Returns the paths removed."""
    dest = Path(dest)
    removed: list[Path] = []
    if dest.parent.is_dir():
        for p in sorted(dest.parent.iterdir()):
            m = _UNIT_TMP.match(p.name)
            if not m or m.group("name") != dest.name or _alive(int(m.group("pid"))):
                continue
            if ".old-" in p.name and not dest.exists():
                os.replace(p, dest)  # the swap was cut between its two renames: the old unit is the valid one
                continue
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    if dest.is_dir():
        for p in dest.rglob(".*.tmp*"):
            m = _FILE_TMP.match(p.name)
            stale = (not _alive(int(m.group("pid")))) if m else bool(_LEGACY_FILE_TMP.match(p.name))
            if stale and p.is_file():
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed


# --------------------------------------------------------------------------------------------- one unit
def sha256(path: str | Path) -> str:
    """The hex SHA-256 of a file, read in 1 MiB blocks (manifests, lineage tags, the shipped models)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where the system cannot."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (_errno.ENOSYS, _errno.EINVAL, _errno.ENOTSUP, _errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(b))


class OutputUnit:
    """A stage's output folder being written: files go to :attr:`path` (a temp sibling of :attr:`dest`);
    :meth:`commit` records them in ``manifest.json`` and swaps the folder into place. Build with
    :func:`stage_output`."""

    def __init__(self, dest: Path, stage: str, keep: Iterable[str] = ()):
        self.dest, self.stage, self.keep = Path(dest), stage, tuple(keep)
        self.path = self.dest.parent / f".{self.dest.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
        try:
            self.path.mkdir(parents=True)
        except OSError as exc:
            raise _write_error(self.dest, exc) from None
        _PENDING[self.path] = self

    def _carry(self) -> None:
        """Hard-link (copy where links fail) the kept entries of the old folder into the new one."""
        for name in self.keep:
            src, dst = self.dest / name, self.path / name
            if not src.exists() or dst.exists():
                continue

            def link(s, d):
                try:
                    os.link(s, d)
                except OSError:
                    shutil.copy2(s, d)

            if src.is_dir():
                shutil.copytree(src, dst, copy_function=link)
            else:
                link(src, dst)

    def _manifest(self) -> dict:
        files = {}
        for p in sorted(self.path.rglob("*")):
            rel = p.relative_to(self.path).as_posix()
            if not p.is_file() or rel == MANIFEST or rel.split("/")[0] in self.keep or is_sidecar(rel):
                continue
            files[rel] = {"bytes": p.stat().st_size, "sha256": sha256(p)}
        unit = hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()
        stamped = sorted(p.relative_to(self.path).as_posix() for p in self.path.rglob("*")
                         if p.is_file() and p.name in STAMPED_SIDECARS
                         and p.relative_to(self.path).parts[0] not in self.keep)
        return {"format": MANIFEST_FORMAT, "stage": self.stage, "unit": unit, "files": files,
                "mutable": sorted(self.keep), "sidecars": stamped}

    def _stamp(self, manifest: dict) -> None:
        """Put the unit's id on the first line of each stamped sidecar (``# idc unit <id>``), so that a sidecar
        of another run is refused like a content file although the manifest does not hash it."""
        for name in manifest["sidecars"]:
            p = self.path / name
            write_text(p, _with_stamp(name, p.read_text(encoding="utf-8"), manifest["unit"]))

    def commit(self) -> Path:
        """Write ``manifest.json`` and put the folder in place of :attr:`dest` (the old one is removed)."""
        try:
            self._carry()
            manifest = self._manifest()
            self._stamp(manifest)
            write_json(self.path / MANIFEST, manifest)
            if self.dest.exists():
                if not _exchange(self.path, self.dest):
                    parked = self.dest.parent / f".{self.dest.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
                    os.replace(self.dest, parked)
                    os.replace(self.path, self.dest)
                    os.replace(parked, self.path)
            else:
                os.replace(self.path, self.dest)
        except OSError as exc:
            raise _write_error(self.dest, exc) from None
        _PENDING.pop(self.path, None)
        shutil.rmtree(self.path, ignore_errors=True)  # the old folder, after the swap
        return self.dest

    def discard(self) -> None:
        _PENDING.pop(self.path, None)
        shutil.rmtree(self.path, ignore_errors=True)


def stage_output(dest: str | Path, stage: str, keep: Iterable[str] = ()) -> OutputUnit:
    """Start writing the output folder ``dest`` of ``stage`` as one unit: leftovers of killed runs are
    cleaned, then a temp sibling folder is made (:attr:`OutputUnit.path`). ``keep`` names entries of the old
    folder that carry over into the new one unhashed (a resume checkpoint updated in place, files other
    commands add to the folder)."""
    clean_leftovers(dest)
    return OutputUnit(Path(dest), stage, keep)


def discard_pending() -> list[Path]:
    """Remove the temp folders of units this process opened and did not commit (an error, Ctrl-C)."""
    dests = []
    for unit in list(_PENDING.values()):
        unit.discard()
        dests.append(unit.dest)
    return dests


def note_kept(text: str) -> None:
    """Record what is safely on disk so far (e.g. ``checkpoint.pt at iteration 40``), for Ctrl-C's line."""
    _KEPT[:] = [text]


def kept() -> str | None:
    return _KEPT[-1] if _KEPT else None


def read_manifest(folder: str | Path) -> dict | None:
    """The manifest of a unit folder, ``None`` if it has none (a folder made by hand or by an older idc)."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        return None
    try:
        m = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UnitError(f"{path}: unreadable manifest ({' '.join(str(exc).split())[:120]})") from None
    if not isinstance(m, dict) or not isinstance(m.get("files"), dict):
        raise UnitError(f"{path}: not an idc output manifest (no file list)")
    return m


def verify_unit(folder: str | Path, need: Iterable[str] = ()) -> dict | None:
    """Refuse a folder whose files do not belong together: every file ``manifest.json`` lists must be there
    with its recorded size and SHA-256, and every name in ``need`` must be listed (or be a ``mutable`` entry).
    A folder without a manifest passes (nothing to check against). Returns the manifest."""
    folder = Path(folder)
    m = read_manifest(folder)
    if m is None:
        return None
    bad = []
    for rel, rec in sorted(m["files"].items()):
        p = folder / rel
        if not p.is_file():
            bad.append(f"{rel} missing")
        elif p.stat().st_size != rec.get("bytes") or sha256(p) != rec.get("sha256"):
            bad.append(f"{rel} changed")
    for name in m.get("sidecars", ()):
        p = folder / name
        try:
            stamp = _read_stamp(name, p.read_text(encoding="utf-8")) if p.is_file() else None
        except (OSError, UnicodeDecodeError):
            stamp = ""
        if stamp is None:
            bad.append(f"{name} missing")
        elif stamp != str(m.get("unit")):
            bad.append(f"{name} changed")
    mutable = set(m.get("mutable", ()))
    bad += [f"{n} not in the manifest" for n in need if n not in m["files"] and n.split("/")[0] not in mutable]
    if bad:
        stage = m.get("stage", "the stage")
        raise UnitError(f"{folder}: files do not belong together ({', '.join(bad[:4])}"
                        f"{', ...' if len(bad) > 4 else ''}; {MANIFEST} records the {stage} run "
                        f"{str(m.get('unit', '?'))[:12]}); rerun that stage to rewrite the folder")
    return m


#: files of a stage folder that are not content: the run record (MLflow run id, git commit, timings), the
#: timings sidecars and the whole resolved config (with its absolute paths). The manifest leaves them out, so it
#: is content-stable like the files it lists (dvc.yaml declares it; a committed dvc.lock must match a fresh run)
SIDECAR_NAMES = ("run.json", "config.yaml", "timings.csv", "table.md")  # table.md: it shows timings too
#: sidecars that carry the unit's id on their first line (checked by :func:`verify_unit`), in a comment
STAMPED_SIDECARS = ("config.yaml", "table.md")


_STAMP_RE = re.compile(r"^(?:# idc unit (?P<y>[0-9a-f]+)|<!-- idc unit (?P<m>[0-9a-f]+) -->)$")


def _with_stamp(name: str, text: str, unit: str) -> str:
    """``text`` carrying the unit id in a comment of its format: the first line of a YAML file, the last line of
    a Markdown one (where a reader of the table does not see it first); an older stamp is replaced."""
    lines = [ln for ln in text.split("\n") if not _STAMP_RE.match(ln)]
    if name.endswith(".md"):
        while lines and lines[-1] == "":
            lines.pop()
        return "\n".join([*lines, f"<!-- idc unit {unit} -->", ""])
    return "\n".join([f"# idc unit {unit}", *lines])


def _read_stamp(name: str, text: str) -> str:
    """The unit id stamped in ``text`` by :func:`_with_stamp`, or '' if there is none where it belongs."""
    lines = text.rstrip("\n").split("\n")
    m = _STAMP_RE.match(lines[-1] if name.endswith(".md") else lines[0])
    return (m.group("y") or m.group("m")) if m else ""


def is_sidecar(rel: str) -> bool:
    name = rel.rsplit("/", 1)[-1]
    return name in SIDECAR_NAMES or name.startswith("timing_")


#: what marks a figure as a measurement of time rather than a result: it differs between two runs of the same
#: config, so it stays out of the stage's content files (metrics.json, curves.csv, model files) and goes to the
#: run record / timings sidecar instead (docs/PIPELINE.md, "content-stable outputs")
TIMING_MARKERS = ("seconds", "wall", "fps", "time_rl", "time_sample", "time_reward", "time_bc", "decision_ms",
                  "decision_cpu_ms", "comp_time")


def is_timing(name: str) -> bool:
    return any(m in name for m in TIMING_MARKERS)


def split_timings(d: dict) -> tuple[dict, dict]:
    """``(the entries that are not timings, the timings)`` of a flat dict (:func:`is_timing` on the keys)."""
    return ({k: v for k, v in d.items() if not is_timing(k)}, {k: v for k, v in d.items() if is_timing(k)})
