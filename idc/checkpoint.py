"""One versioned checkpoint format for every ``.pt`` file idc writes: policies, rewards, RL trainer state and
IRL state.

A checkpoint is a plain dict written with ``torch.save`` and read **only** with
``torch.load(..., weights_only=True)``, so opening a file never runs code from it::

    {"format": "idc-checkpoint",  # FORMAT
     "version": 2,                # VERSION
     "kind": "policy" | "reward" | "trainer" | "irl_state",
     "meta": {...},               # layout / shape metadata (plain data: dict, list, str, int, float, bool, None)
     "tensors": {name: {key: Tensor}},   # the networks' weights (checked finite on load)
     "state": {...},              # everything else a reader needs (optimiser state, RNG, counters; may hold Tensors)
     "config": {...},             # the config keys that determined the file (plain data)
     "tensors_sha256": "..."}     # SHA-256 of every tensor in "tensors" and "state" (names, dtypes, shapes, bytes)

:func:`save` writes one atomically (temp file beside it, fsync, rename; :func:`idc.io.atomic_path`) and
content-stably: the same arguments give the same bytes (nothing time- or machine-dependent is added). The
archive is built in memory and then written, so a full disk is an ``OSError`` (ENOSPC) that
:func:`idc.io.atomic_path` reports as one :class:`idc.io.WriteError` line naming the file, not torch's
``RuntimeError: [enforce fail at inline_container.cc] unexpected pos``.
:func:`load` returns a :class:`Checkpoint`; every problem is a one-line :class:`CheckpointError` that names the
file: missing (:class:`MissingCheckpointError`, exit 1 like any missing input), truncated or corrupt
(:class:`CorruptCheckpointError`), a pickle that would run code (:class:`UnsafeCheckpointError`), another kind
(:class:`WrongKindError`, e.g. ``models/x/policy.pt is a reward checkpoint, expected policy``), another version
(:class:`WrongVersionError`), tensors that do not match the recorded ``tensors_sha256`` (flipped bytes,
:class:`ChecksumError`; also for a bare file outside a run folder) or non-finite weights
(:class:`NonFiniteWeightsError`); all but the missing file exit 2. A file without ``tensors_sha256`` (written
by an idc before it, e.g. the shipped models of ``models/``) is read without that check.

Version 1 is the layout idc wrote before this module: one dict per kind, marked ``kind = "idc.policy"`` /
``"idc.reward_net"`` / ``"idc.rl_checkpoint"`` / ``"idc.irl_checkpoint"`` and ``format = 1``. :func:`load` still
reads it (also with ``weights_only=True``) and converts it to the same :class:`Checkpoint` a version-2 file gives,
so the shipped models of ``models/`` written before the change load unchanged; ``tools/ship_models.py
--reexport`` rewrites them in the current version.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import sys
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from idc.errors import IdcError
from idc.io import atomic_path

__all__ = [
    "FORMAT",
    "KINDS",
    "VERSION",
    "Checkpoint",
    "CheckpointError",
    "ChecksumError",
    "CorruptCheckpointError",
    "MismatchError",
    "MissingCheckpointError",
    "NonFiniteWeightsError",
    "UnsafeCheckpointError",
    "WrongKindError",
    "WrongVersionError",
    "check_plain",
    "describe",
    "first_line",
    "load",
    "save",
    "tensors_sha256",
    "to_plain",
]

FORMAT = "idc-checkpoint"
VERSION = 2
#: where each kind comes from (for wrong-kind messages)
KINDS: dict[str, str] = {
    "policy": "policy.pt or last.pt of `idc rl train`",
    "reward": "reward.pt of `idc irl train`",
    "trainer": "the RL resume state, checkpoint.pt of `idc rl train`",
    "irl_state": "the IRL resume state, checkpoint.pt of `idc irl train`",
}
#: version 1: the ``kind`` value of each kind's own dict
LEGACY_KINDS = {"idc.policy": "policy", "idc.reward_net": "reward", "idc.rl_checkpoint": "trainer",
                "idc.irl_checkpoint": "irl_state"}
_PLAIN_SCALARS = (str, int, float, bool, type(None))


# ------------------------------------------------------------------------------------------------- errors
class CheckpointError(IdcError, ValueError):
    """A checkpoint cannot be used. The message is one line and names the file."""

    exit_code = 2


class MissingCheckpointError(CheckpointError):
    """No file at the path (a missing input, like a missing data file: exit 1)."""

    exit_code = 1


class CorruptCheckpointError(CheckpointError):
    """Truncated, not a torch file, or a torch file without the fields its kind needs."""


class UnsafeCheckpointError(CorruptCheckpointError):
    """A pickle that a weights-only load refuses (it would import or call something): refused unopened."""


class WrongKindError(CheckpointError):
    """A checkpoint of another kind (a reward file where a policy is expected, ...)."""


class WrongVersionError(CheckpointError):
    """An idc checkpoint of a version this code does not read."""


class ChecksumError(CorruptCheckpointError):
    """The tensors read are not the ones the file's ``tensors_sha256`` records (bytes flipped on disk)."""


class NonFiniteWeightsError(CheckpointError):
    """A weight tensor holds NaN or inf."""


class MismatchError(CheckpointError):
    """A sound checkpoint that does not fit the caller (another observation layout, mode or network size)."""


# ------------------------------------------------------------------------------------------------- plain data
def check_plain(obj: Any, where: str, tensors: bool = True) -> None:
    """Raise TypeError unless ``obj`` is made of dict/list/tuple/str/int/float/bool/None (and Tensors if
    ``tensors``): what ``torch.load(weights_only=True)`` restores. Dict keys must be str or int."""
    if isinstance(obj, _PLAIN_SCALARS) or (tensors and isinstance(obj, torch.Tensor)):
        return
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            if not isinstance(k, (str, int)):
                raise TypeError(f"{where}: key {k!r} must be str or int for a weights-only checkpoint")
            check_plain(v, f"{where}.{k}", tensors)
        return
    if isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            check_plain(v, f"{where}[{i}]", tensors)
        return
    allowed = "dict/list/str/int/float/bool/None" + ("/Tensor" if tensors else "")
    raise TypeError(f"{where}: {type(obj).__name__} cannot be stored in a weights-only checkpoint; "
                    f"convert it to plain {allowed} first")


def to_plain(obj: Any) -> Any:
    """Mappings become plain dicts and tuples lists (a weights-only load restores dict, not e.g. OmegaConf
    containers); numpy scalars become Python numbers. Anything else is returned as it is."""
    if isinstance(obj, Mapping):
        return {k: to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if type(obj).__module__ == "numpy" and hasattr(obj, "item") and getattr(obj, "ndim", None) == 0:
        return obj.item()
    return obj


def _canonical(obj: Any) -> Any:
    """A fresh copy of plain data in which every string is interned: pickle refers back to an object it has
    written before by its identity, so two equal payloads whose strings differ in identity (a config read from
    a checkpoint on resume, the same one built by the running code) would give different bytes."""
    if isinstance(obj, str):
        return sys.intern(obj)
    if isinstance(obj, Mapping):
        return {_canonical(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_canonical(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_canonical(v) for v in obj)
    return obj


def _weights(tensors: Mapping[str, Any], where: str) -> dict[str, dict[str, torch.Tensor]]:
    out: dict[str, dict[str, torch.Tensor]] = {}
    for name, group in tensors.items():
        if not isinstance(group, Mapping):
            raise TypeError(f"{where}: tensors[{name!r}] must be a mapping of names to tensors (a state dict)")
        out[str(name)] = {}
        for k, v in group.items():
            if not isinstance(v, torch.Tensor):
                raise TypeError(f"{where}: tensors[{name!r}][{k!r}] is a {type(v).__name__}, not a Tensor")
            out[str(name)][str(k)] = v.detach().cpu().clone()
    return out


# ------------------------------------------------------------------------------------------------- save
@dataclass
class Checkpoint:
    """What :func:`load` returns (and :func:`save` writes)."""

    kind: str
    meta: dict[str, Any] = field(default_factory=dict)
    tensors: dict[str, dict[str, torch.Tensor]] = field(default_factory=dict)
    state: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    version: int = VERSION
    path: Path | None = None

    def payload(self) -> dict[str, Any]:
        """The dict :func:`save` writes (current version)."""
        return {"format": FORMAT, "version": VERSION, "kind": self.kind, "meta": self.meta,
                "tensors": self.tensors, "state": self.state, "config": self.config,
                "tensors_sha256": tensors_sha256(self.tensors, self.state)}


def _tensor_leaves(obj: Any, name: str) -> Iterator[tuple[str, torch.Tensor]]:
    """Every tensor in nested dicts/lists, with its dotted name, in a fixed order (keys sorted as strings)."""
    if isinstance(obj, torch.Tensor):
        yield name, obj
    elif isinstance(obj, Mapping):
        for k in sorted(obj, key=str):
            yield from _tensor_leaves(obj[k], f"{name}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _tensor_leaves(v, f"{name}[{i}]")


def tensors_sha256(tensors: Mapping[str, Any], state: Mapping[str, Any]) -> str:
    """The SHA-256 of every tensor of a checkpoint (``tensors`` and those inside ``state``): each one's name,
    dtype, shape and raw bytes, in a fixed order. :func:`save` records it, :func:`load` recomputes it."""
    h = hashlib.sha256()
    for name, t in _tensor_leaves({"tensors": tensors, "state": state}, ""):
        t = t.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save(path: str | os.PathLike[str], kind: str, *, meta: Mapping[str, Any] | None = None,
         tensors: Mapping[str, Mapping[str, torch.Tensor]] | None = None, state: Mapping[str, Any] | None = None,
         config: Mapping[str, Any] | None = None) -> Path:
    """Write a checkpoint of ``kind`` atomically and return its path.

    ``meta`` and ``config`` must be plain data (no tensors), ``tensors`` maps names to state dicts (copied to
    the CPU), ``state`` is plain data that may hold tensors. Anything else is a TypeError raised before
    anything is written. The bytes depend only on the arguments' values (the archive is built in memory, so
    the temp file's name does not enter it, and strings are interned, so their identity does not either)."""
    if kind not in KINDS:
        raise ValueError(f"unknown checkpoint kind {kind!r} (one of {', '.join(KINDS)})")
    ck = Checkpoint(kind, meta=_canonical(to_plain(dict(meta or {}))),
                    tensors=_canonical(_weights(tensors or {}, kind)), state=_canonical(to_plain(dict(state or {}))),
                    config=_canonical(to_plain(dict(config or {}))))
    check_plain(ck.meta, "meta", tensors=False)
    check_plain(ck.config, "config", tensors=False)
    check_plain(ck.state, "state")
    buf = io.BytesIO()  # serialised in memory: a write error then is the OSError of the write below
    torch.save(ck.payload(), buf)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(buf.getbuffer())
        fh.flush()
        os.fsync(fh.fileno())  # the bytes are on disk before the rename makes them visible
    return Path(path)


# ------------------------------------------------------------------------------------------------- load
def first_line(exc: BaseException) -> str:
    text = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
    first = text[0].split(". ")[0][:120] if text else ""
    return f"{type(exc).__name__}: {first}".rstrip(": ")


def _read(path: Path, what: str = "") -> Any:
    """``torch.load(path, weights_only=True)`` with every failure as a one-line error naming the file."""
    if not path.is_file():
        raise MissingCheckpointError(f"{path}: no such {what}checkpoint")
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the error below says it in one line
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" in str(exc):
            named = _pickle_globals(path)
            if named:
                raise UnsafeCheckpointError(
                    f"{path}: refused: unpickling it would call {', '.join(named[:3])} (a weights-only load opens "
                    "only tensors and plain data; nothing in the file was run)") from None
        raise CorruptCheckpointError(f"{path}: corrupt or unreadable checkpoint, truncated or not written by "
                                     f"torch.save ({first_line(exc)})") from None
    except Exception as exc:  # noqa: BLE001 - RuntimeError (zip), EOFError, KeyError, ...: a broken file
        raise CorruptCheckpointError(f"{path}: corrupt or unreadable checkpoint, truncated or not written by "
                                     f"torch.save ({first_line(exc)})") from None


_STRING_OPS = {"SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE", "SHORT_BINSTRING", "BINSTRING",
               "STRING"}
#: what torch.save itself pickles (tensor rebuilds, storages, OrderedDict): not worth naming in a refusal
_TORCH_GLOBALS = ("torch.", "collections.OrderedDict")


def _pickle_globals(path: Path) -> list[str]:
    """The callables a pickle file names (``GLOBAL`` / ``STACK_GLOBAL`` opcodes), other than torch's own, read
    with :mod:`pickletools` (which decodes opcodes and executes nothing). For the data pickle of a torch zip
    archive, or each pickle of a legacy (non-zip) file; [] for bytes that are no pickle."""
    import io
    import pickletools
    import zipfile

    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                name = next((n for n in z.namelist() if n.endswith("data.pkl")), None)
                data = z.read(name) if name else b""
        else:
            data = path.read_bytes()
    except (OSError, zipfile.BadZipFile, KeyError):
        return []
    found: list[str] = []
    stream = io.BytesIO(data)
    strings: list[str] = []
    try:
        while stream.tell() < len(data):
            for op, arg, _ in pickletools.genops(stream):
                if op.name == "GLOBAL":
                    found.append(".".join(str(arg).split(" ", 1)))
                elif op.name == "STACK_GLOBAL" and len(strings) >= 2:
                    found.append(f"{strings[-2]}.{strings[-1]}")
                if op.name in _STRING_OPS:
                    strings.append(str(arg))
    except Exception:  # noqa: BLE001 - the rest is not a pickle: keep what was decoded
        strings.clear()
    return [g for g in dict.fromkeys(found) if not g.startswith(_TORCH_GLOBALS)]


def _kind_of(payload: Any) -> str | None:
    """The kind of a loaded payload (either version), None if it is no idc checkpoint."""
    if not isinstance(payload, dict):
        return None
    if payload.get("format") == FORMAT:
        return payload.get("kind") if isinstance(payload.get("kind"), str) else None
    return LEGACY_KINDS.get(payload.get("kind"))


def _article(kind: str) -> str:
    return "an" if kind[0] in "aeiou" else "a"


def describe(payload: Any) -> str:
    """What a loaded ``.pt`` payload is, in words (``a reward checkpoint (reward.pt of `idc irl train`)``)."""
    if not isinstance(payload, dict):
        return f"a pickled {type(payload).__name__}, not an idc checkpoint"
    kind = _kind_of(payload)
    if kind in KINDS:
        return f"{_article(kind)} {kind} checkpoint ({KINDS[kind]})"
    raw = payload.get("kind")
    return f"a file of kind {raw!r}, not an idc checkpoint" if raw is not None else \
        "a dict without an idc checkpoint header"


def load(path: str | os.PathLike[str], kind: str | tuple[str, ...]) -> Checkpoint:
    """Read the checkpoint at ``path``, which must be of ``kind`` (or one of several).

    Raises a one-line :class:`CheckpointError` subclass naming the file (see the module docstring)."""
    path = Path(path)
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise ValueError(f"unknown checkpoint kind {unknown} (one of {', '.join(KINDS)})")
    expected = " or ".join(kinds)
    payload = _read(path, f"{expected} ")
    found = _kind_of(payload)
    if found is None:
        raise WrongKindError(f"{path} is not {_article(expected)} {expected} checkpoint ({describe(payload)})")
    if found not in kinds:
        raise WrongKindError(f"{path} is {describe(payload)}, not {_article(expected)} {expected} checkpoint")
    if payload.get("format") == FORMAT:
        version = payload.get("version")
        if version != VERSION:
            raise WrongVersionError(f"{path}: {found} checkpoint of version {version!r}; this idc reads versions "
                                    f"1 and {VERSION} (retrain, or update idc)")
        bad = [k for k in ("meta", "tensors", "state", "config") if not isinstance(payload.get(k), dict)]
        if bad:
            raise CorruptCheckpointError(f"{path}: {found} checkpoint lacks {bad}")
        ck = Checkpoint(found, meta=payload["meta"], tensors=payload["tensors"], state=payload["state"],
                        config=payload["config"], version=VERSION, path=path)
    else:
        version = payload.get("format")
        if version != 1:
            raise WrongVersionError(f"{path}: {found} checkpoint of version {version!r}; this idc reads versions "
                                    f"1 and {VERSION} (retrain, or update idc)")
        try:
            ck = _from_v1(found, payload)
        except (KeyError, TypeError, AttributeError) as exc:
            raise CorruptCheckpointError(f"{path}: version-1 {found} checkpoint lacks fields "
                                         f"({first_line(exc)})") from None
        ck.path = path
    for name, group in ck.tensors.items():
        if not isinstance(group, dict) or not all(isinstance(t, torch.Tensor) for t in group.values()):
            raise CorruptCheckpointError(f"{path}: {found} checkpoint: tensors[{name!r}] is not a state dict")
    recorded = payload.get("tensors_sha256") if payload.get("format") == FORMAT else None
    if recorded is not None:  # files of an idc before the checksum (the shipped models) have none
        actual = tensors_sha256(ck.tensors, ck.state)
        if actual != recorded:
            raise ChecksumError(f"{path}: {found} checkpoint's tensors do not match their recorded checksum "
                                f"(sha256 {str(recorded)[:12]} -> {actual[:12]}): the file was altered or damaged "
                                "on disk; retrain, or restore it from its source")
    for name, group in ck.tensors.items():
        for key, t in group.items():
            if t.is_floating_point() and not bool(torch.isfinite(t).all()):
                raise NonFiniteWeightsError(f"{path}: {found} checkpoint holds non-finite weights ({name}.{key})")
    return ck


# ------------------------------------------------------------------------------------------------- version 1
_V1_POLICY_META = ("obs_dim", "act_dim", "hidden", "layout", "mode", "settings")
_V1_REWARD_META = ("hidden_sizes", "feature_names", "layout_version")


def _from_v1(kind: str, p: dict) -> Checkpoint:
    """A version-1 payload (idc's per-kind dicts before this module) as the version-2 :class:`Checkpoint`."""
    if kind == "policy":
        absent = [k for k in ("actor", "critic", *_V1_POLICY_META) if k not in p]
        if absent:
            raise KeyError(f"{absent}")
        return Checkpoint("policy", meta={k: p[k] for k in _V1_POLICY_META},
                          tensors={"actor": p["actor"], "critic": p["critic"]},
                          state={"optimizer": p.get("optimizer"), "git_commit": p.get("git_commit", "unknown"),
                                 "extra": p.get("extra") or {}},
                          config=p.get("config") or {}, version=1)
    if kind == "reward":
        absent = [k for k in ("state_dict", *_V1_REWARD_META) if k not in p]
        if absent:
            raise KeyError(f"{absent}")
        return Checkpoint("reward", meta={k: p[k] for k in _V1_REWARD_META}, tensors={"net": p["state_dict"]},
                          state={"extra": p.get("extra") or {}}, config=p.get("config") or {}, version=1)
    if kind == "trainer":
        rest = {k: v for k, v in p.items() if k not in ("kind", "format", "actor", "critic", "layout", "mode",
                                                         "config")}
        return Checkpoint("trainer", meta={"layout": p["layout"], "mode": p["mode"]},
                          tensors={"actor": p["actor"], "critic": p["critic"]}, state=rest,
                          config={"run": p["config"]} if "config" in p else {}, version=1)
    # irl_state
    return Checkpoint("irl_state", meta={"settings": p["settings"]}, tensors={},
                      state={"state": p["state"], "rows": p["rows"]},
                      config={"run": p["config"]} if "config" in p else {}, version=1)

