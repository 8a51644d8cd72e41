"""Fault injection (issue 38, part 1): full and read-only disks on real small file systems, write errors, kill -9
during a write, stop-and-resume byte identity, resume with changed inputs, flipped bytes in a model file.

Each case asserts one ``error:`` line on stderr, the exit code, no traceback and nothing half-written. The disk
cases mount a tmpfs (skipped with the reason where mounting is not allowed). Quick profile, tiny budgets.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from idc import checkpoint, io
from tests.conftest import DATA_SOURCE, REPO, invoke_main, one_error_line
from tests.test_checkpoint import flip_weight_byte

pytestmark = pytest.mark.faults

RL = ["tracking.enabled=false", "profile=quick", "reward.social=false", "rl.bc_frames=0", "algo.eval_episodes=1",
      "env.t_max=4", "rl.run_name=x"]
#: the content files of a unit (the manifest lists them); checkpoint.pt and the sidecars differ by design
RL_CONTENT = ("policy.pt", "curves.csv", "metrics.json", "headline.json", "fig_losses.png", "fig_tar.png",
              "manifest.json")


@contextlib.contextmanager
def small_disk(where: Path, size: str, ro: bool = False):
    """A real tmpfs of ``size`` mounted at ``where`` (read-only with ``ro``); skips where mounting is refused."""
    where.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if ro else "")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True,
                          text=True, check=False)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or 'mount failed'}; needs root)")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def _files(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


# ------------------------------------------------------------------------------------------------ disks
def test_preflight_refuses_a_disk_too_small_for_the_outputs(tmp_path):
    with small_disk(tmp_path / "mnt", "300k") as mnt:
        code, _, err = invoke_main("rl", "train", *RL, f"paths.root={mnt}")
        line = one_error_line(err)
        assert code == 1
        assert line.startswith(f"error: {mnt / 'outputs' / 'rl'}: not enough free space for the rl outputs (")
        assert "needed)" in line
        assert _files(mnt) == []  # nothing written (the preflight's probe file is gone too)


def test_a_full_disk_during_torch_save_is_one_line_and_keeps_the_old_file(tmp_path):
    import torch

    with small_disk(tmp_path / "mnt", "256k") as mnt:
        path = mnt / "reward.pt"
        checkpoint.save(path, "reward", tensors={"net": {"w": torch.zeros(10)}})
        before = path.read_bytes()
        with pytest.raises(io.WriteError) as exc:  # 1 MB of weights on a 256 kB disk
            checkpoint.save(path, "reward", tensors={"net": {"w": torch.ones(250_000)}})
        assert str(exc.value) == f"{path}: cannot write (No space left on device)"
        assert exc.value.errno is None or exc.value.errno == errno.ENOSPC
        assert path.read_bytes() == before and _files(mnt) == ["reward.pt"]  # no temp file left


def test_a_full_disk_mid_rl_run_is_one_write_error_line_and_the_old_run_survives(tmp_path, monkeypatch):
    """The preflight's estimate is overruled (as if it were wrong), so the disk fills during the run: the
    failing torch.save of checkpoint.pt is one line naming the file, exit 1, nothing half-written; a first run
    that filled the disk keeps its outputs, file for file."""
    from idc.stages import budget

    monkeypatch.setattr(budget, "output_bytes", lambda stage, cfg: 0)
    with small_disk(tmp_path / "fresh", "600k") as mnt:  # the first checkpoint (0.95 MB) does not fit
        code, _, err = invoke_main("rl", "train", *RL, "algo.max_iterations=1", f"paths.root={mnt}")
        ckpt = mnt / "outputs" / "rl" / "x" / "checkpoint.pt"
        assert code == 1 and one_error_line(err) == f"error: {ckpt}: cannot write (No space left on device)"
        assert _files(mnt) == []  # no half-written checkpoint, no unit folder
    with small_disk(tmp_path / "full", "2400k") as mnt:  # one run's 2.0 MB fit, a second checkpoint does not
        args = [*RL, "algo.max_iterations=1", f"paths.root={mnt}"]
        assert invoke_main("rl", "train", *args)[0] == 0
        dest = mnt / "outputs" / "rl" / "x"
        before = {n: (dest / n).read_bytes() for n in _files(dest)}
        code, _, err = invoke_main("rl", "train", *args, "seed=1")
        assert code == 1
        assert one_error_line(err) == f"error: {dest / 'checkpoint.pt'}: cannot write (No space left on device)"
        assert {n: (dest / n).read_bytes() for n in _files(dest)} == before  # the old run, intact
        assert not [p for p in dest.parent.iterdir() if p.name.startswith(".")]  # no temp unit left
        io.verify_unit(dest, need=["policy.pt"])


def test_a_full_disk_mid_eval_is_one_write_error_line(tmp_path, monkeypatch):
    """``idc eval`` writes its figures in worker calls; the first that finds the disk full is one line naming
    it at its final place, and the unit's temp folder is removed."""
    from idc.stages import budget

    args = ["eval", "profile=quick", "tracking.enabled=false", "eval.policies=[goal_pd]", "eval.scenes=[corridor]",
            "eval.repeats=1", "eval.workers=1"]
    with small_disk(tmp_path / "mnt", "400k") as mnt:
        code, _, err = invoke_main(*args, f"paths.root={mnt}")
        assert code == 1 and "not enough free space for the eval outputs" in one_error_line(err)
        monkeypatch.setattr(budget, "output_bytes", lambda stage, cfg: 0)  # as if the estimate were wrong
        code, _, err = invoke_main(*args, f"paths.root={mnt}")
        line = one_error_line(err)
        assert code == 1
        assert line.startswith(f"error: {mnt / 'outputs' / 'eval'}/") and line.endswith(
            ": cannot write (No space left on device)")
        assert _files(mnt) == []


def test_a_read_only_disk_is_refused_before_any_work(tmp_path):
    with small_disk(tmp_path / "mnt", "1m", ro=True) as mnt:
        code, _, err = invoke_main("rl", "train", *RL, f"paths.root={mnt}")
        assert code == 1
        assert one_error_line(err) == (f"error: {mnt}: output folder is not writable (Read-only file system) "
                                       "(set paths.root or paths.outputs to a writable folder)")


KILL_DURING_SAVE = """
import os, signal, sys, torch
from idc import checkpoint
path = sys.argv[1]
checkpoint.save(path, "reward", tensors={"net": {"w": torch.zeros(3)}})
os.fsync = lambda fd: os.kill(os.getpid(), signal.SIGKILL)  # the new bytes are in the temp file: die
checkpoint.save(path, "reward", tensors={"net": {"w": torch.ones(3)}})
"""


def test_kill_9_during_a_checkpoint_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "run" / "reward.pt"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", KILL_DURING_SAVE, str(path)], env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    left = [p for p in path.parent.iterdir() if p.name != "reward.pt"]
    assert len(left) == 1 and left[0].name.startswith(".reward.pt.")  # the killed write's temp file
    assert float(checkpoint.load(path, "reward").tensors["net"]["w"].sum()) == 0.0  # the old file, whole
    assert io.clean_leftovers(path.parent) == left and not left[0].exists()  # the next run removes it


# ------------------------------------------------------------------------------------------ model checksum
def test_a_bare_model_file_with_flipped_weight_bytes_is_refused(tmp_path):
    import torch

    from idc.models.reward_net import RewardNet, load_reward, save_reward

    net = RewardNet([f"f{i}" for i in range(24)], "v", hidden_sizes=(16,), seed=0)
    path = save_reward(tmp_path / "bare" / "reward.pt", net)  # no run folder, no manifest
    load_reward(path)
    flip_weight_byte(path)
    payload = torch.load(path, weights_only=True)  # still a loadable torch file with finite weights
    assert all(bool(torch.isfinite(t).all()) for t in payload["tensors"]["net"].values())
    with pytest.raises(checkpoint.ChecksumError) as exc:
        load_reward(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: reward checkpoint's tensors do not match their recorded checksum (sha256 ")
    assert "\n" not in msg and exc.value.exit_code == 2


def test_a_file_without_the_checksum_loads_unchecked(tmp_path):
    import torch

    path = checkpoint.save(tmp_path / "r.pt", "reward", tensors={"net": {"w": torch.zeros(2)}})
    payload = torch.load(path, weights_only=True)
    del payload["tensors_sha256"]  # as an idc before the checksum wrote it (the shipped models)
    torch.save(payload, path)
    assert checkpoint.load(path, "reward").tensors["net"]["w"].shape == (2,)


# ------------------------------------------------------------------------------------------------ resume
def _estimate(stage: str, args: list[str], root: Path) -> int:
    from idc.config import load_config
    from idc.stages.budget import output_bytes

    return output_bytes(stage, load_config([*args, f"paths.root={root}"]))


def _digest(folder: Path, names) -> dict[str, bytes]:
    return {n: (folder / n).read_bytes() for n in names}


def test_rl_stopped_and_resumed_is_byte_identical_to_an_uninterrupted_run(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert invoke_main("rl", "train", *RL, f"paths.root={a}", "algo.max_iterations=2")[0] == 0
    assert invoke_main("rl", "train", *RL, f"paths.root={b}", "algo.max_iterations=1")[0] == 0
    assert invoke_main("rl", "train", *RL, f"paths.root={b}", "algo.max_iterations=2", "--resume")[0] == 0
    da, db = (_digest(r / "outputs" / "rl" / "x", RL_CONTENT) for r in (a, b))
    assert [n for n in RL_CONTENT if da[n] != db[n]] == []
    written = sum(p.stat().st_size for p in (a / "outputs" / "rl" / "x").iterdir())
    assert written < _estimate("rl", RL, a) / 2  # the preflight's estimate holds its margin


def test_rl_resume_refuses_a_changed_reward_file(tmp_path):
    from idc.envs.observation import reward_input_layout
    from idc.models.reward_net import RewardNet, save_reward

    layout = reward_input_layout(False)
    reward = tmp_path / "reward" / "reward.pt"
    save_reward(reward, RewardNet(layout.names, layout.version, hidden_sizes=(8,), seed=0))
    old = io.sha256(reward)
    args = [*RL, "reward.social=true", f"reward.social_path={reward}", f"paths.root={tmp_path}"]
    assert invoke_main("rl", "train", *args, "algo.max_iterations=1")[0] == 0
    save_reward(reward, RewardNet(layout.names, layout.version, hidden_sizes=(8,), seed=1))  # same path
    ckpt = tmp_path / "outputs" / "rl" / "x" / "checkpoint.pt"
    before = ckpt.read_bytes()
    code, _, err = invoke_main("rl", "train", *args, "algo.max_iterations=2", "--resume")
    assert code == 2
    assert one_error_line(err) == (
        f"error: {ckpt}: resume refuses changed input files (reward {reward} {old[:12]} -> "
        f"{io.sha256(reward)[:12]}); resume may change only the budget, the stopping rules and bookkeeping keys "
        "such as algo.max_iterations (docs/RESUME.md lists them); drop --resume to start afresh")
    assert ckpt.read_bytes() == before


@pytest.fixture(scope="module")
def goed_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("irl")
    args = [f"paths.root={root}", "tracking.enabled=false", f"data.source={DATA_SOURCE}"]
    assert invoke_main("data", "fetch", *args)[0] == 0
    assert invoke_main("goed", "build", *args, "goed.scenes=[zara01]")[0] == 0
    return root


IRL = ["tracking.enabled=false", "profile=quick", "goed.scenes=[zara01]"]
IRL_CONTENT = ("reward.pt", "curves.csv", "metrics.json", "headline.json", "fig_reward_loss.png", "manifest.json")


def _irl_root(goed_root: Path, tmp: Path) -> Path:
    root = tmp / "proj"
    (root / "data").mkdir(parents=True)
    for name in ("raw", "goed"):
        os.symlink(goed_root / "data" / name, root / "data" / name)
    return root


def test_irl_stopped_and_resumed_is_byte_identical_and_refuses_changes_in_one_format(goed_root, tmp_path,
                                                                                   monkeypatch):
    """IRL's learning-rate schedule is a function of irl.rounds (ciirl.reward_lr), so the stopped run has the
    same budget: it is interrupted (Ctrl-C) right after round 1's checkpoint, then resumed."""
    from idc.stages import irl

    a, b = _irl_root(goed_root, tmp_path / "a"), _irl_root(goed_root, tmp_path / "b")
    run = [*IRL, "irl.rounds=2", "irl.checkpoint_every=1"]
    assert invoke_main("irl", "train", *run, f"paths.root={a}")[0] == 0
    real = irl._save_checkpoint

    def save_then_stop(path, state, rows, cfg, record=None):
        real(path, state, rows, cfg, record)
        if state.round == 2:  # round 1 is done and checkpointed
            raise KeyboardInterrupt

    monkeypatch.setattr(irl, "_save_checkpoint", save_then_stop)
    assert invoke_main("irl", "train", *run, f"paths.root={b}")[0] == 130
    monkeypatch.setattr(irl, "_save_checkpoint", real)
    ckpt = b / "outputs" / "irl" / "eth" / "checkpoint.pt"
    assert not (ckpt.parent / "reward.pt").exists()  # stopped before its outputs
    code, _, err = invoke_main("irl", "train", *run, f"paths.root={b}", "--resume", "irl.batch=32")
    assert code == 2  # the same exit code and format as rl's refusal
    assert one_error_line(err) == (
        f"error: {ckpt}: resume refuses a changed config (irl.batch 64 -> 32); resume may change only "
        "irl.rounds, irl.checkpoint_every and the keys of other stages (docs/RESUME.md lists them); drop --resume "
        "to start afresh")
    assert invoke_main("irl", "train", *run, f"paths.root={b}", "--resume")[0] == 0
    da, db = (_digest(r / "outputs" / "irl" / "eth", IRL_CONTENT) for r in (a, b))
    assert [n for n in IRL_CONTENT if da[n] != db[n]] == []
    written = sum(p.stat().st_size for p in (a / "outputs" / "irl" / "eth").iterdir())
    assert written < _estimate("irl", run, a) / 2  # the preflight's estimate holds its margin
    assert b"rounds_this_call" not in db["metrics.json"]


def test_irl_resume_refuses_a_changed_goed(goed_root, tmp_path):
    root = _irl_root(goed_root, tmp_path)
    assert invoke_main("irl", "train", *IRL, f"paths.root={root}", "irl.rounds=1")[0] == 0
    goed = root / "data" / "goed" / "goed.parquet"
    old = io.sha256(goed)
    # another GOED under the same path (a copy of the project's data folder, rebuilt with another seed)
    (root / "data" / "goed").unlink()
    assert invoke_main("goed", "build", f"paths.root={root}", "tracking.enabled=false", "goed.scenes=[zara01]",
                       "goed.val_fraction=0.3")[0] == 0
    new = io.sha256(goed)
    assert new != old
    ckpt = root / "outputs" / "irl" / "eth" / "checkpoint.pt"
    code, _, err = invoke_main("irl", "train", *IRL, f"paths.root={root}", "irl.rounds=2", "--resume",
                               "goed.val_fraction=0.3")
    assert code == 2
    line = one_error_line(err)
    assert line.startswith(f"error: {ckpt}: resume refuses a changed config (goed.val_fraction ")
    assert f"and changed input files (goed {goed} {old[:12]} -> {new[:12]})" in line


def test_a_full_disk_mid_irl_run_is_one_write_error_line(goed_root, tmp_path, monkeypatch):
    """The issue's irl case: torch.save of the IRL checkpoint on a full disk was a RuntimeError traceback."""
    from idc.stages import budget

    monkeypatch.setattr(budget, "output_bytes", lambda stage, cfg: 0)  # as if the estimate were wrong
    root = _irl_root(goed_root, tmp_path)
    with small_disk(tmp_path / "mnt", "600k") as mnt:  # the checkpoint (1.4 MB) does not fit
        code, _, err = invoke_main("irl", "train", *IRL, "irl.rounds=1", f"paths.root={root}",
                                   f"paths.outputs={mnt}")
        ckpt = mnt / "irl" / "eth" / "checkpoint.pt"
        assert code == 1 and one_error_line(err) == f"error: {ckpt}: cannot write (No space left on device)"
        assert _files(mnt) == []
