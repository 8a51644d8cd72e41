"""idc.checkpoint: one versioned format for policies, rewards, trainer and IRL state (issue 23 item 2).

Unit tests of :func:`idc.checkpoint.save` / :func:`idc.checkpoint.load`: round trips, content-stable bytes,
plain-data checks before writing, and every bad file (missing, truncated, garbage, a pickle that would run
code, another kind, another version, NaN weights) as a one-line error naming the file. The same bad files go
through every command that loads a checkpoint in tests/test_reliability.py (``BAD_CHECKPOINTS``).
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from idc import checkpoint as ck
from tests.conftest import REPO


class RunsCode:
    """Unpickling it would call ``os.system`` (touching the marker file)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def sample(kind: str = "policy") -> dict:
    g = torch.Generator().manual_seed(0)
    return {"meta": {"layout": {"names": ["a", "b"], "version": "v"}, "mode": "idc", "hidden": [4]},
            "tensors": {"actor": {"w": torch.randn(4, 2, generator=g), "b": torch.zeros(4)}},
            "state": {"optimizer": {"state": {0: {"step": torch.tensor(3.0)}}, "param_groups": [{"lr": 0.1}]},
                      "rows": [{"round": 0, "x": 1.5}]},
            "config": {"seed": 0, "algo": {"lr": 3e-4, "hidden": [4]}}}


def flip_weight_byte(path: Path) -> None:
    """Flip the lowest bit of one byte in the middle of the largest tensor record of a torch zip archive (the
    tensor data, not the archive's index): the file still opens and its weights stay finite."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    raw = bytearray(path.read_bytes())
    name_len, extra_len = (int.from_bytes(raw[info.header_offset + o:info.header_offset + o + 2], "little")
                           for o in (26, 28))  # the local file header's name and extra-field lengths
    raw[info.header_offset + 30 + name_len + extra_len + info.file_size // 2] ^= 0x01
    path.write_bytes(bytes(raw))


def make_bad(tmp_path: Path, kind: str, case: str) -> Path:
    """A bad file for a loader of ``kind``: ``wrong_kind`` (a valid checkpoint of another kind),
    ``truncated`` (a valid one cut in half), ``pickle`` (a torch.save'd object whose unpickling runs
    ``os.system``; the marker is ``<file>.ran``), ``version`` (a valid one claiming version 99), ``nan``
    (a valid one with a NaN weight), ``flipped`` (a valid one with one bit of a weight flipped on disk).
    Returns the path."""
    path = tmp_path / f"{case}-{kind}.pt"
    if case == "wrong_kind":
        other = "reward" if kind != "reward" else "policy"
        ck.save(path, other, **sample())
    elif case == "truncated":
        ck.save(path, kind, **sample())
        raw = path.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
    elif case == "pickle":
        torch.save({"format": ck.FORMAT, "version": ck.VERSION, "kind": kind,
                    "meta": RunsCode(path.with_suffix(".ran"))}, path)
    elif case == "version":
        ck.save(path, kind, **sample())
        payload = torch.load(path, weights_only=True)
        torch.save({**payload, "version": 99}, path)
    elif case == "nan":
        s = sample()
        s["tensors"]["actor"]["w"][0, 0] = float("nan")
        ck.save(path, kind, **s)
    elif case == "flipped":
        ck.save(path, kind, **sample())
        flip_weight_byte(path)
    else:
        raise ValueError(case)
    return path


ERRORS = {"wrong_kind": ck.WrongKindError, "truncated": ck.CorruptCheckpointError,
          "pickle": ck.UnsafeCheckpointError, "version": ck.WrongVersionError, "nan": ck.NonFiniteWeightsError,
          "flipped": ck.ChecksumError}
WORDS = {"wrong_kind": "), not a", "truncated": "corrupt or unreadable", "pickle": "would call posix.system",
         "version": "version 99", "nan": "non-finite", "flipped": "do not match their recorded checksum"}


# --------------------------------------------------------------------------------------------- round trip
@pytest.mark.parametrize("kind", sorted(ck.KINDS))
def test_round_trip_of_every_kind(tmp_path, kind):
    s = sample()
    path = ck.save(tmp_path / "sub" / "x.pt", kind, **s)
    c = ck.load(path, kind)
    assert (c.kind, c.version, c.path) == (kind, ck.VERSION, path)
    assert c.meta == s["meta"] and c.config == s["config"]
    assert c.state["rows"] == s["state"]["rows"]
    assert torch.equal(c.state["optimizer"]["state"][0]["step"], torch.tensor(3.0))
    for k, v in s["tensors"]["actor"].items():
        assert torch.equal(c.tensors["actor"][k], v)
    raw = torch.load(path, weights_only=True)
    assert (raw["format"], raw["version"], raw["kind"]) == ("idc-checkpoint", 2, kind)
    assert sorted(raw) == ["config", "format", "kind", "meta", "state", "tensors", "tensors_sha256", "version"]
    assert raw["tensors_sha256"] == ck.tensors_sha256(c.tensors, c.state)  # weights and the optimiser's tensors


def test_same_arguments_give_the_same_bytes(tmp_path):
    a = ck.save(tmp_path / "a.pt", "policy", **sample())
    b = ck.save(tmp_path / "other" / "b.pt", "policy", **sample())
    assert a.read_bytes() == b.read_bytes()
    s = sample()
    s["config"]["seed"] = 1
    assert ck.save(tmp_path / "c.pt", "policy", **s).read_bytes() != a.read_bytes()


def test_plain_data_is_checked_before_anything_is_written(tmp_path):
    p = tmp_path / "x.pt"
    for field, value, where in [("config", {"obj": object()}, r"config\.obj"),
                                ("meta", {"w": torch.zeros(2)}, r"meta\.w: Tensor"),
                                ("state", {"a": [np.zeros(2)]}, r"state\.a\[0\]: ndarray")]:
        with pytest.raises(TypeError, match=where):
            ck.save(p, "policy", **{field: value})
        assert not p.exists() and not list(tmp_path.iterdir())
    with pytest.raises(TypeError, match="not a Tensor"):
        ck.save(p, "policy", tensors={"actor": {"w": 1.0}})
    with pytest.raises(ValueError, match="unknown checkpoint kind"):
        ck.save(p, "model")
    assert not list(tmp_path.iterdir())


def test_numpy_scalars_and_tuples_become_plain(tmp_path):
    c = ck.load(ck.save(tmp_path / "x.pt", "reward", config={"a": np.float64(0.5), "b": (1, 2)}), "reward")
    assert c.config == {"a": 0.5, "b": [1, 2]} and type(c.config["a"]) is float


def test_load_is_weights_only(tmp_path, monkeypatch):
    path = ck.save(tmp_path / "x.pt", "policy", **sample())
    seen = []
    real = torch.load

    def spy(*args, **kwargs):
        seen.append(kwargs.get("weights_only"))
        return real(*args, **kwargs)

    monkeypatch.setattr(torch, "load", spy)
    ck.load(path, "policy")
    assert seen == [True]


def test_a_crash_mid_write_keeps_the_old_file(tmp_path, monkeypatch):
    p = ck.save(tmp_path / "x.pt", "policy", **sample())
    before = p.read_bytes()

    def crash(obj, f, *a, **k):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(OSError, match="disk full"):
        ck.save(p, "policy", config={"other": 1})
    assert p.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["x.pt"]


# --------------------------------------------------------------------------------------------- bad files
def _one_line(exc: BaseException, path: Path) -> str:
    msg = str(exc)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


@pytest.mark.parametrize("kind", sorted(ck.KINDS))
@pytest.mark.parametrize("case", sorted(ERRORS))
def test_bad_files_are_one_line_errors_naming_the_file(tmp_path, kind, case):
    path = make_bad(tmp_path, kind, case)
    with pytest.raises(ERRORS[case]) as exc:
        ck.load(path, kind)
    assert WORDS[case] in _one_line(exc.value, path) and exc.value.exit_code == 2
    assert not path.with_suffix(".ran").exists()  # the pickle's os.system never ran


def test_wrong_kind_says_what_the_file_is_and_what_was_expected(tmp_path):
    path = ck.save(tmp_path / "policy.pt", "reward", **sample())
    with pytest.raises(ck.WrongKindError) as exc:
        ck.load(path, "policy")
    assert str(exc.value) == (f"{path} is a reward checkpoint (reward.pt of `idc irl train`), "
                              "not a policy checkpoint")
    for payload, what in [([1, 2], "a pickled list"), ({"kind": "x"}, "a file of kind 'x'"),
                          ({"a": 1}, "a dict without an idc checkpoint header"), (torch.zeros(3), "a pickled Tensor")]:
        torch.save(payload, path)
        with pytest.raises(ck.WrongKindError, match=f"is not a policy checkpoint \\({what}"):
            ck.load(path, "policy")
    assert ck.load(ck.save(path, "trainer"), ("policy", "trainer")).kind == "trainer"


def test_missing_file_is_exit_1_like_any_missing_input(tmp_path):
    with pytest.raises(ck.MissingCheckpointError) as exc:
        ck.load(tmp_path / "nope.pt", "reward")
    assert str(exc.value) == f"{tmp_path / 'nope.pt'}: no such reward checkpoint" and exc.value.exit_code == 1


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_a_plain_pickle_that_runs_code_is_refused_unrun(tmp_path, protocol):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    path.write_bytes(pickle.dumps(RunsCode(marker), protocol=protocol))
    with pytest.raises(ck.UnsafeCheckpointError, match="would call posix.system") as exc:
        ck.load(path, "policy")
    _one_line(exc.value, path)
    assert not marker.exists()


@pytest.mark.parametrize("data", [b"", b"not a checkpoint", b"PK\x03\x04" + b"\x00" * 40, bytes(range(256))])
def test_garbage_is_corrupt_not_unsafe(tmp_path, data):
    path = tmp_path / "g.pt"
    path.write_bytes(data)
    with pytest.raises(ck.CorruptCheckpointError, match="corrupt or unreadable") as exc:
        ck.load(path, "policy")
    assert not isinstance(exc.value, ck.UnsafeCheckpointError)
    _one_line(exc.value, path)


def test_every_truncation_of_a_checkpoint_is_refused(tmp_path):
    good = ck.save(tmp_path / "good.pt", "policy", **sample())
    raw = good.read_bytes()
    cut = tmp_path / "cut.pt"
    for n in range(0, len(raw), max(1, len(raw) // 23)):
        cut.write_bytes(raw[:n])
        with pytest.raises(ck.CheckpointError) as exc:
            ck.load(cut, "policy")
        _one_line(exc.value, cut)


def test_version_1_of_another_number_is_a_version_error(tmp_path):
    path = tmp_path / "v.pt"
    torch.save({"kind": "idc.policy", "format": 7}, path)
    with pytest.raises(ck.WrongVersionError, match="policy checkpoint of version 7"):
        ck.load(path, "policy")
    torch.save({"kind": "idc.policy", "format": 1}, path)  # version 1 without its fields
    with pytest.raises(ck.CorruptCheckpointError, match="version-1 policy checkpoint lacks"):
        ck.load(path, "policy")


# --------------------------------------------------------------------------------------------- version 1
SHIPPED = sorted((REPO / "models").rglob("*.pt"))


def test_the_shipped_models_load_with_weights_only():
    from idc.models.policy import load_policy
    from idc.models.reward_net import load_reward

    assert len(SHIPPED) == 4
    for path in SHIPPED:
        kind = "reward" if path.name == "reward.pt" else "policy"
        c = ck.load(path, kind)
        assert c.version in (1, ck.VERSION) and c.kind == kind and c.tensors
        if kind == "policy":
            lp = load_policy(path)
            assert lp.act(np.zeros((2, lp.obs_dim))).shape == (2, lp.act_dim)
        else:
            net = load_reward(path)
            assert net(torch.zeros(3, net.in_dim)).shape == (3,)
