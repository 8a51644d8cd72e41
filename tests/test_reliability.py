"""Reliability at the edges (issue 24): bad config values, unwritable or full output folders, a stage killed
between its writes, resume with a changed config, the console, Ctrl-C.

The bad-value corpus runs the real entry point (:func:`idc.cli.main`) in-process under typer's ``CliRunner``
isolation (stdin/stdout/stderr captured), so each case costs one config compose, plus one real subprocess.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from idc import io
from idc.config import RULES, Config, ConfigError, load_config, numeric_leaves, to_dict, validate_values
from idc.errors import IdcError
from tests.conftest import DATA_SOURCE, REPO, invoke_main, one_error_line


# --------------------------------------------------------------------------------------------- value rules
def test_every_numeric_leaf_of_the_config_has_a_rule():
    leaves = numeric_leaves()
    assert set(leaves) == set(RULES), (sorted(set(leaves) - set(RULES)), sorted(set(RULES) - set(leaves)))
    assert {"reward.c_f", "algo.lr", "data.dt", "goed.val_fraction", "eval.n_boot", "algo.hidden",
            "env.t_max", "sweep.seeds"} <= set(leaves)  # plain, list, dict and Optional leaves are all found


def _with_leaf(cfg: Config, key: str, value) -> Config:
    *parents, name = key.split(".")
    chain = [cfg]
    for p in parents:
        chain.append(getattr(chain[-1], p))
    current = getattr(chain[-1], name)
    if isinstance(current, dict):
        value = {"x": value}
    elif isinstance(current, list):
        value = [[value]] if current and isinstance(current[0], list) else [value]
    obj = dataclasses.replace(chain[-1], **{name: value})
    for parent, field in zip(reversed(chain[:-1]), reversed(parents)):
        obj = dataclasses.replace(parent, **{field: obj})
    return obj


@pytest.mark.parametrize("key", sorted(RULES))
def test_every_rule_refuses_nan_and_names_the_key(key):
    """NaN (and inf) fail every leaf, in one line naming the key and the allowed values; the defaults pass."""
    base = load_config(["profile=quick"])
    validate_values(base)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ConfigError) as exc:
            validate_values(_with_leaf(base, key, bad))
        msg = str(exc.value)
        assert msg.startswith(key) and " must be " in msg and "\n" not in msg


def test_rules_bound_sign_range_and_counts():
    cases = {"reward.c_f": (0.0, -1.0), "algo.lr": (1e-3, 0.0), "algo.gamma": (1.0, 1.01),
             "goed.val_fraction": (0.0, 1.0), "algo.max_iterations": (0, -1), "algo.num_envs": (1, 0),
             "irl.workers": (1, 3), "rl.constant_social": (-1.0, 0.5)}
    base = load_config([])
    for key, (ok, bad) in cases.items():
        validate_values(_with_leaf(base, key, ok))
        with pytest.raises(ConfigError, match=rf"^{key.replace('.', '[.]')}"):
            validate_values(_with_leaf(base, key, bad))
    with pytest.raises(ConfigError, match=r"algo\.hidden\[1\] must be >= 1 \(a whole number\), got 0"):
        validate_values(dataclasses.replace(base, algo=dataclasses.replace(base.algo, hidden=[128, 0])))
    with pytest.raises(ConfigError, match="irl.workers must be 0 or 1, got 3"):
        validate_values(_with_leaf(base, "irl.workers", 3))


#: (command, bad override, key the one line names): every stage, NaN, inf, negative, zero counts, fractions
CORPUS = [
    (("goed", "build"), "data.dt.zara01=nan", "data.dt.zara01"),
    (("goed", "build"), "data.dt.zara01=-0.4", "data.dt.zara01"),
    (("goed", "build"), "goed.val_fraction=nan", "goed.val_fraction"),
    (("goed", "build"), "goed.val_fraction=1.5", "goed.val_fraction"),
    (("irl", "train"), "irl.lr=inf", "irl.lr"),
    (("irl", "train"), "irl.rounds=0", "irl.rounds"),
    (("irl", "train"), "irl.rl_gamma=1.5", "irl.rl_gamma"),
    (("rl", "train"), "reward.c_f=nan", "reward.c_f"),
    (("rl", "train"), "reward.c_f=inf", "reward.c_f"),
    (("rl", "train"), "reward.c_f=-1", "reward.c_f"),
    (("rl", "train"), "algo.lr=-1", "algo.lr"),
    (("rl", "train"), "algo.max_iterations=-1", "algo.max_iterations"),
    (("rl", "train"), "algo.num_envs=0", "algo.num_envs"),
    (("eval",), "eval.n_boot=-5", "eval.n_boot"),
    (("eval",), "eval.repeats=0", "eval.repeats"),
    (("eval",), "eval.dt_log=nan", "eval.dt_log"),
    (("sim",), "sim.episodes=0", "sim.episodes"),
    (("sim",), "robot.m_b=-30", "robot.m_b"),
    (("rl", "sweep"), "sweep.seeds=[0,-1]", "sweep.seeds[1]"),
    (("rl", "sweep"), "algo.gamma=nan", "algo.gamma"),
    (("pipeline",), "reward.c_o=nan", "reward.c_o"),
    (("pipeline",), "env.goal_eps=-0.3", "env.goal_eps"),
]


@pytest.mark.parametrize("command, bad, key", CORPUS, ids=[f"{' '.join(c)} {b}" for c, b, _ in CORPUS])
def test_bad_values_are_one_line_exit_2_and_write_nothing(tmp_path, command, bad, key):
    root = tmp_path / "proj"
    code, _, err = invoke_main(*command, "profile=quick", bad, f"paths.root={root}", "tracking.enabled=false")
    assert code == 2, err
    assert one_error_line(err).startswith(f"error: {key} must be ")
    assert not root.exists() and not list(tmp_path.rglob("*"))  # nothing written, not even a folder


def test_bad_value_in_a_real_process(cli):
    proc = cli("rl", "train", "profile=quick", "reward.c_f=nan")
    assert proc.returncode == 2, proc.stderr
    assert one_error_line(proc.stderr) == "error: reward.c_f must be >= 0 (finite), got nan"
    assert not cli.root.joinpath("outputs").exists()


# --------------------------------------------------------------------------------------------- units
@pytest.fixture(scope="module")
def fetched(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fetched")
    from idc.stages import fetch

    fetch.run(load_config([f"paths.root={root}", f"data.source={DATA_SOURCE}", "tracking.enabled=false"]))
    return root


def _fresh(fetched: Path, tmp_path: Path) -> Path:
    root = tmp_path / "proj"
    (root / "data").mkdir(parents=True)
    os.symlink(fetched / "data" / "raw", root / "data" / "raw")
    return root


def _digest(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


KILL_SCRIPT = """
import os, signal, sys
from idc import io
real = io.write_json
def write_then_die(path, obj):  # the stage's second file is written, then the process is killed
    real(path, obj)
    os.kill(os.getpid(), signal.SIGKILL)
io.write_json = write_then_die
sys.argv = ["idc", *sys.argv[1:]]
from idc.cli import main
main()
"""


@pytest.mark.faults
def test_sigkill_between_writes_keeps_the_old_unit_and_the_next_run_cleans_up(fetched, tmp_path):
    from idc.stages import goed, irl

    root = _fresh(fetched, tmp_path)
    args = [f"paths.root={root}", "tracking.enabled=false", "goed.scenes=[zara01]"]  # one scene: faster
    assert invoke_main("goed", "build", *args, "goed.seed=0")[0] == 0
    dest = root / "data" / "goed"
    before = _digest(dest)
    # the content files; config.yaml is a sidecar (its paths differ between clones), stamped with the unit's id
    manifest = json.loads(before["manifest.json"])
    assert set(manifest["files"]) == {"goed.parquet", "summary.json", "headline.json", "fig_goed_frame.png"}
    assert manifest["sidecars"] == ["config.yaml"]

    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", KILL_SCRIPT, "goed", "build", *args, "goed.seed=1"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    leftovers = [p for p in dest.parent.iterdir() if p.name.startswith(".goed.tmp-")]
    assert len(leftovers) == 1 and (leftovers[0] / "goed.parquet").is_file()  # the killed run's half unit
    assert _digest(dest) == before  # the old outputs are intact, file for file
    cfg0 = load_config(args)
    assert len(irl.load_goed(cfg0)) > 0  # the reader accepts the valid old unit

    assert invoke_main("goed", "build", *args, "goed.seed=1")[0] == 0  # the next run cleans the leftover
    assert not [p for p in dest.parent.iterdir() if p.name.startswith(".goed.")]
    after = _digest(dest)
    assert "seed: 1" in after["config.yaml"].decode() and after["goed.parquet"] != before["goed.parquet"]
    io.verify_unit(dest, need=["goed.parquet"])

    # a folder mixed by hand (the old writer's kill: seed 0's config beside seed 1's data) is refused
    (dest / "config.yaml").write_bytes(before["config.yaml"])
    with pytest.raises(io.UnitError, match=r"files do not belong together \(config.yaml changed; "):
        irl.load_goed(cfg0)
    code, _, err = invoke_main("irl", "train", "profile=quick", *args)
    assert code == 1 and "files do not belong together" in one_error_line(err)
    assert goed.goed_dir(cfg0) == dest


@pytest.mark.slow
def test_sigkill_of_rl_train_between_writes_leaves_the_old_run_for_eval(tmp_path):
    """The issue's case: a run killed between policy.pt and metrics.json; the folder still holds the old run
    (its checkpoint.pt, updated in place, is the killed run's resume state), which a reader accepts."""
    from idc.models.policy import load_policy
    from idc.stages import rl as stage

    args = [f"paths.root={tmp_path}", "tracking.enabled=false", "profile=quick", "reward.social=false",
            "algo.max_iterations=1", "rl.bc_frames=0", "algo.eval_episodes=1", "env.t_max=4"]
    dest = stage.out_dir(load_config(args))
    assert invoke_main("rl", "train", *args)[0] == 0
    before = _digest(dest)
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", KILL_SCRIPT, "rl", "train", *args, "seed=1"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    half = next(p for p in dest.parent.iterdir() if p.name.startswith(f".{dest.name}.tmp-"))
    assert {"policy.pt", "curves.csv", "metrics.json"} <= {p.name for p in half.iterdir()}  # killed after these
    after = _digest(dest)
    assert after.pop("checkpoint.pt") != before.pop("checkpoint.pt") and after == before  # the old run, intact
    io.verify_unit(dest, need=["policy.pt"])
    load_policy(dest / "policy.pt")
    assert invoke_main("rl", "train", *args, "seed=1")[0] == 0  # the next run replaces it and cleans up
    assert not [p for p in dest.parent.iterdir() if p.name.startswith(".")]
    assert _digest(dest)["policy.pt"] != before["policy.pt"]


@pytest.mark.faults
def test_leftovers_of_dead_processes_are_removed_and_a_cut_swap_is_undone(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    dest = tmp_path / "run"
    unit = io.stage_output(dest, "test")
    io.write_text(unit.path / "a.txt", "one")
    unit.commit()
    parked = tmp_path / f".run.old-{dead}-00ab"
    os.replace(dest, parked)  # a kill between the two renames of a swap: the old unit parked, none in place
    (tmp_path / f".run.tmp-{dead}-00cd").mkdir()
    clean = io.clean_leftovers(dest)
    assert (dest / "a.txt").read_text() == "one" and not parked.exists() and len(clean) == 1
    mine, legacy = dest / f".a.txt.{os.getpid()}.abcd1234.tmp.txt", dest / ".last.pt.k2j3h4x9.tmp.pt"
    theirs = dest / f".curves.csv.{dead}.abcd1234.tmp.csv"
    for p in (mine, legacy, theirs):
        p.write_bytes(b"")
    io.clean_leftovers(dest)
    assert mine.exists() and not legacy.exists() and not theirs.exists()  # a live writer's file is left alone
    io.verify_unit(dest, need=["a.txt"])


def test_unit_keeps_named_entries_unhashed_and_verify_names_what_differs(tmp_path):
    dest = tmp_path / "run"
    dest.mkdir()
    (dest / "checkpoint.pt").write_bytes(b"resume state")
    (dest / "stale.txt").write_text("from an older run")
    unit = io.stage_output(dest, "rl", keep=("checkpoint.pt",))
    io.write_text(unit.path / "policy.pt", "weights")
    unit.commit()
    assert sorted(p.name for p in dest.iterdir()) == ["checkpoint.pt", "manifest.json", "policy.pt"]
    m = io.verify_unit(dest, need=["policy.pt", "checkpoint.pt"])
    assert set(m["files"]) == {"policy.pt"} and m["mutable"] == ["checkpoint.pt"]
    (dest / "checkpoint.pt").write_bytes(b"a later checkpoint")  # updated in place by a resumed run: fine
    io.verify_unit(dest, need=["policy.pt"])
    (dest / "policy.pt").write_text("another run's weights")
    with pytest.raises(io.UnitError, match=r"policy.pt changed.*records the rl run"):
        io.verify_unit(dest, need=["policy.pt"])
    (dest / "policy.pt").unlink()
    with pytest.raises(io.UnitError, match="policy.pt missing"):
        io.verify_unit(dest)
    with pytest.raises(io.UnitError, match="last.pt not in the manifest"):
        io.write_text(dest / "policy.pt", "weights")
        io.verify_unit(dest, need=["last.pt"])


def test_eval_refuses_a_policy_from_a_mixed_run_folder(tmp_path):
    from idc.stages import evaluate

    shipped = REPO / "models" / "rl" / "idc_sran-eth-social_force-ppo-fast" / "policy.pt"
    dest = tmp_path / "outputs" / "rl" / "mine"
    unit = io.stage_output(dest, "rl")
    (unit.path / "policy.pt").write_bytes(shipped.read_bytes())
    io.write_text(unit.path / "config.yaml", "seed: 0\n")
    unit.commit()
    cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "profile=quick",
                       "eval.policies=[idc_sran]", f"eval.policy_paths.idc_sran={dest / 'policy.pt'}"])
    io.verify_unit(dest, need=["policy.pt"])
    io.write_text(dest / "config.yaml", "seed: 1\n")  # another run's config beside this policy
    with pytest.raises(io.UnitError, match="config.yaml changed"):
        evaluate.run(cfg)
    assert not (tmp_path / "outputs" / "eval").exists()  # refused before any episode


# --------------------------------------------------------------------------------------------- preflight
@pytest.mark.faults
def test_preflight_refuses_a_read_only_folder_for_a_non_root_user():
    """A real permission check: a forked child drops to an unprivileged uid (tests run as root here)."""
    import shutil
    import tempfile

    if os.geteuid() != 0:
        pytest.skip("needs root to drop to another uid")
    top = Path(tempfile.mkdtemp(prefix="idc-ro-", dir="/tmp"))  # pytest's tmp_path is not traversable by others
    try:
        os.chmod(top, 0o755)
        ro = top / "ro"
        ro.mkdir(mode=0o555)
        os.chmod(ro, 0o555)
        msg = _preflight_as_nobody(ro / "outputs" / "rl" / "x")
    finally:
        shutil.rmtree(top)
    assert msg.startswith(f"{ro}: output folder is not writable (Permission denied)"), msg
    assert "\n" not in msg


def _preflight_as_nobody(dest: Path) -> str:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(r)
        try:
            os.setgid(65534)
            os.setuid(65534)
            try:
                io.preflight(dest, "rl")
                msg = "no error"
            except io.WriteError as exc:
                msg = str(exc)
            os.write(w, msg.encode())
        finally:
            os._exit(0)
    os.close(w)
    msg = os.read(r, 4096).decode()
    os.waitpid(pid, 0)
    return msg


def test_preflight_reports_free_space_and_stops_a_stage_before_any_work(tmp_path, monkeypatch):
    line = io.preflight(tmp_path / "outputs" / "sim" / "x", "sim")
    assert line.startswith(f"sim: output {tmp_path / 'outputs' / 'sim' / 'x'} (") and line.endswith(" free)")

    def refuse(folder):
        raise PermissionError(errno.EACCES, "Permission denied", str(folder))

    monkeypatch.setattr(io, "_probe", refuse)  # an injected fault in the writer's probe
    from idc.stages import rl_setup

    built = []
    monkeypatch.setattr(rl_setup, "make_trainer", lambda *a, **k: built.append(1))
    code, _, err = invoke_main("rl", "train", "profile=quick", "reward.social=false", f"paths.root={tmp_path}",
                               "tracking.enabled=false")
    assert code == 1 and not built  # nothing trained
    assert one_error_line(err) == (f"error: {tmp_path / 'outputs' / 'rl'}: output folder is not writable "
                                   "(Permission denied) (set paths.root or paths.outputs to a writable folder)")


@pytest.mark.faults
def test_a_full_disk_mid_stage_is_one_line_naming_the_file_and_keeps_the_old_unit(fetched, tmp_path,
                                                                                 monkeypatch):
    import pandas as pd

    root = _fresh(fetched, tmp_path)
    args = ["goed", "build", f"paths.root={root}", "tracking.enabled=false"]
    assert invoke_main(*args)[0] == 0
    dest = root / "data" / "goed"
    before = _digest(dest)

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full)
    code, _, err = invoke_main(*args, "goed.seed=1")
    assert code == 1
    assert one_error_line(err) == f"error: {dest / 'goed.parquet'}: cannot write (No space left on device)"
    assert _digest(dest) == before and not [p for p in dest.parent.iterdir() if p.name.startswith(".goed")]


# --------------------------------------------------------------------------------------------- resume
def _fake_checkpoint(path: Path, config: str) -> None:
    """A trainer checkpoint with every field a resume reads (tiny stand-ins) and the run's config JSON."""
    from idc import checkpoint

    w = {"w": torch.zeros(1)}
    checkpoint.save(path, "trainer", meta={"layout": {}, "mode": "idc"}, tensors={"actor": w, "critic": w},
                    state={"optimizer": {}, "torch_rng": torch.get_rng_state(), "env": {}, "iteration": 0,
                           "frames": 0, "converged_at": -1, "curves": "[]"}, config={"run": config})


def test_resume_refuses_a_changed_config_naming_the_keys(tmp_path):
    from idc.stages import rl as stage

    base = [f"paths.root={tmp_path}", "tracking.enabled=false", "profile=quick", "reward.social=false"]
    cfg = load_config(base)
    ckpt = stage.out_dir(cfg) / "checkpoint.pt"
    _fake_checkpoint(ckpt, config=json.dumps(to_dict(cfg)))
    with pytest.raises(ConfigError) as exc:
        stage.run(load_config([*base, "rl.resume=true", "seed=7", "algo.lr=0.01", "reward.c_o=0.5"]))
    msg = str(exc.value)
    assert (f"resume refuses a changed config (algo.lr {cfg.algo.lr!r} -> 0.01, reward.c_o {cfg.reward.c_o!r} -> "
            "0.5, seed 0 -> 7)") in msg
    assert "\n" not in msg and "docs/RESUME.md" in msg
    assert sorted(p.name for p in ckpt.parent.iterdir()) == ["checkpoint.pt"]  # refused before any work
    # what resume may change passes the check
    stage.check_resume(ckpt, load_config([*base, "rl.resume=true", "algo.max_iterations=50",
                                          "algo.checkpoint_every=1", "tracking.experiment=other",
                                          "eval.repeats=7"]))
    code, _, err = invoke_main("rl", "train", *base, "--resume", "algo.lr=0.01")
    assert code == 2 and f"algo.lr {cfg.algo.lr!r} -> 0.01" in one_error_line(err)


def test_resume_accepts_a_key_added_after_the_checkpoint_only_at_its_default(tmp_path, capsys):
    from idc.stages import rl as stage

    base = [f"paths.root={tmp_path}", "tracking.enabled=false", "profile=quick", "reward.social=false"]
    cfg = load_config(base)
    old = to_dict(cfg)
    del old["reward"]["c_time"]  # a checkpoint written before idc had reward.c_time
    ckpt = stage.out_dir(cfg) / "checkpoint.pt"
    _fake_checkpoint(ckpt, config=json.dumps(old))
    stage.check_resume(ckpt, load_config([*base, "rl.resume=true"]))
    assert "predates the config key(s) reward.c_time; resuming with their defaults" in " ".join(
        capsys.readouterr().err.split())
    with pytest.raises(ConfigError, match=r"reward.c_time None -> 0.1"):  # set away from its default: refused
        stage.check_resume(ckpt, load_config([*base, "rl.resume=true", "reward.c_time=0.1"]))


def test_changed_keys_skip_only_a_key_absent_from_the_saved_config_at_its_default():
    from idc.config import added_at_default, changed_keys

    now = to_dict(load_config(["reward.c_o=0.5"]))
    old = json.loads(json.dumps(now))
    del old["reward"]["c_time"]  # written before idc had reward.c_time (both resume checks share this)
    assert added_at_default(old, now) == ["reward.c_time"] and changed_keys(old, now) == []
    moved = to_dict(load_config(["reward.c_o=0.5", "reward.c_time=0.1"]))
    assert added_at_default(old, moved) == [] and changed_keys(old, moved) == ["reward.c_time"]
    del old["reward"]["c_o"]  # absent, but not at its default: still a change
    assert changed_keys(old, now) == ["reward.c_o"]


def test_irl_resume_refuses_a_changed_learner_env(tmp_path):
    from idc.stages import irl

    cfg = load_config(["profile=quick", "tracking.enabled=false"])
    ckpt = tmp_path / "checkpoint.pt"
    from idc import checkpoint

    checkpoint.save(ckpt, "irl_state", meta={"settings": irl._irl_settings(cfg)},
                    state={"state": {}, "rows": [{"round": 0}]}, config={"run": json.dumps(to_dict(cfg))})

    class State:
        round = 1

        def load_state_dict(self, state):
            self.loaded = state

    with pytest.raises(IdcError, match=r"resume refuses a changed config \(env\.r_ped \S+ -> 0\.3, robot\.v_max \S+ -> 1\.0\)"):
        irl._load_checkpoint(ckpt, State(), load_config(["profile=quick", "env.r_ped=0.3", "robot.v_max=1.0"]))
    resumed = State()  # more rounds, a key of another stage: resumes
    rows = irl._load_checkpoint(ckpt, resumed, load_config(["profile=quick", "irl.rounds=9", "eval.repeats=9"]))
    assert resumed.loaded == {} and rows == [{"round": 0}]


def test_resume_names_what_a_wrong_file_is(tmp_path):
    from idc import checkpoint
    from idc.algos.rl import trainer as rl
    from idc.models.policy import CheckpointError

    ckpt = tmp_path / "checkpoint.pt"
    cases = [("policy", "is a policy checkpoint (policy.pt or last.pt of `idc rl train`), not a trainer"),
             ("reward", "is a reward checkpoint (reward.pt of `idc irl train`), not a trainer"),
             ({"kind": "idc.rl_checkpoint", "format": 99}, "trainer checkpoint of version 99"),
             ({"format": "idc-checkpoint", "kind": "trainer", "version": 3}, "trainer checkpoint of version 3"),
             ([1, 2], "a pickled list"), ({"a": 1}, "a dict without an idc checkpoint header")]
    for payload, what in cases:
        if isinstance(payload, str):
            checkpoint.save(ckpt, payload)
        else:
            torch.save(payload, ckpt)
        with pytest.raises(CheckpointError) as exc:
            rl.read_checkpoint(ckpt)
        assert what in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
        if "version" not in what:
            assert "resume reads the run's checkpoint.pt" in str(exc.value)


def test_resume_allow_list_is_documented():
    from idc.stages import irl, rl

    text = (REPO / "docs" / "RESUME.md").read_text()
    for key in rl.RESUME_MAY_CHANGE:
        assert f"`{key}`" in text, key
    for key in irl._RESUME_FREE:
        assert f"`irl.{key}`" in text, key


@pytest.mark.parametrize("override", ["reward.c_f=nan", "data.dt.zara01=-0.4", "algo.max_iterations=-1",
                                      "data.dt.zara01=nan", "reward.c_f=-1", "eval.n_boot=-5"])
def test_docs_quote_the_current_value_errors(override):
    with pytest.raises(ConfigError) as exc:
        load_config(["profile=quick", override])
    docs = (REPO / "docs" / "TROUBLESHOOTING.md").read_text() + (REPO / "docs" / "RESUME.md").read_text()
    assert f"error: {exc.value}" in docs


# --------------------------------------------------------------------------------------------- console
def test_file_names_and_messages_print_literally(tmp_path):
    bad = tmp_path / "crowds_zara01.txt:100:"
    code, _, err = invoke_main("irl", "score", str(bad), "tracking.enabled=false")
    assert code == 1
    line = one_error_line(err)
    assert f"{bad}: no such trajectory file" in line and "\N{HUNDRED POINTS SYMBOL}" not in err

    from idc import cli
    from idc.stages import StageResult

    runner = CliRunner()
    with runner.isolation() as streams:
        cli._report(StageResult("x", {"file": Path("a:100:[bold]b[/bold]")}, {}, "done :100: [red]x[/red]"))
        out = streams[0].getvalue().decode()
    assert "done :100: [red]x[/red]" in out and "a:100:[bold]b[/bold]" in out


def test_interrupt_line_says_what_was_kept(tmp_path):
    from idc import cli

    io.note_kept(f"{tmp_path}/checkpoint.pt (iteration 4; continue with --resume)")
    unit = io.stage_output(tmp_path / "run", "rl")
    try:
        line = cli._interrupt_line()
    finally:
        io._KEPT.clear()
    assert line == (f"interrupted: kept {tmp_path}/checkpoint.pt (iteration 4; continue with --resume); "
                    f"{tmp_path / 'run'} left as it was")
    assert not unit.path.exists()


def test_ctrl_c_inside_an_import_is_an_interrupt(tmp_path, monkeypatch):
    """A SIGINT while a lazily imported extension initialises (pybind11: ImportError raised from the
    KeyboardInterrupt) is Ctrl-C too: exit 130 and the one line, not a traceback."""
    from idc.stages import sim

    def interrupted_import(cfg):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(sim, "run", interrupted_import)
    code, _, err = invoke_main("sim", f"paths.root={tmp_path}", "tracking.enabled=false")
    assert code == 130 and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("interrupted: "), err


def test_ctrl_c_prints_one_line(tmp_path):
    """A real SIGINT during `idc sim`: exit 130, one line, the unfinished unit removed. Sent once the sim has
    opened its output unit; wherever it lands then (a lazy import included, where Python's own handler lost
    it, issue 38), idc's handler stops the run (tests/faults/test_signals.py delivers one mid-import)."""
    env = {**os.environ, "MPLBACKEND": "Agg", "IDC_DATA_SOURCE": str(DATA_SOURCE)}
    # Python's Ctrl-C handler set explicitly: a test run from a background shell starts with SIGINT ignored
    boot = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "sys.argv = ['idc', *sys.argv[1:]]; runpy.run_module('idc', run_name='__main__')")
    cmd = [sys.executable, "-c", boot, "sim", "sim.episodes=500", "sim.batch_size=1", f"paths.root={tmp_path}",
           "tracking.enabled=false"]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim_root = tmp_path / "outputs" / "sim"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (sim_root.is_dir() and any(sim_root.iterdir())):
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()[1]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (shlex.join(cmd), err)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert lines[-1].startswith("interrupted: ") and "left as it was" in lines[-1], err
    assert not list(sim_root.iterdir())  # the unfinished unit is gone, nothing half-written


# --------------------------------------------------------------------------------------------- bad checkpoints
#: (name, checkpoint kind the command reads, how to run it with the file at ``bad``) for every command that
#: loads a checkpoint: ``idc eval`` (policy), ``idc rl train`` with ``--resume`` (trainer), with
#: ``rl.init_policy`` (policy) and with ``reward.social_path`` (reward), ``idc rl sweep`` (reward),
#: ``idc irl score --reward`` (reward)
LOADERS = {
    "eval": ("policy", lambda bad, walk: ["eval", "eval.policies=[idc_sran]", f"eval.policy_paths.idc_sran={bad}"]),
    "rl-resume": ("trainer", lambda bad, walk: ["rl", "train", "--resume", "reward.social=false"]),
    "rl-init-policy": ("policy", lambda bad, walk: ["rl", "train", "reward.social=false", f"rl.init_policy={bad}"]),
    "rl-social-reward": ("reward", lambda bad, walk: ["rl", "train", "reward.social=true",
                                                      f"reward.social_path={bad}"]),
    "irl-score": ("reward", lambda bad, walk: ["irl", "score", str(walk), "--dt", "0.4", "--reward", str(bad)]),
    "rl-sweep-reward": ("reward", lambda bad, walk: ["rl", "sweep", "reward.social=true",
                                                     f"reward.social_path={bad}"]),
}
BAD_CHECKPOINTS = ("wrong_kind", "truncated", "pickle", "version", "flipped")


def _files(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}


@pytest.mark.faults
@pytest.mark.parametrize("case", BAD_CHECKPOINTS)
@pytest.mark.parametrize("command", sorted(LOADERS))
def test_bad_checkpoints_are_one_line_exit_2_and_write_nothing(tmp_path, command, case):
    """Issue 23: a wrong kind, a truncated file, a pickle that would run code (its os.system would create a
    marker file), another version or (issue 38) flipped weight bytes in a bare file, at the place each loading command reads it: one line on stderr naming
    the file, exit 2, no traceback, no file written (``idc rl train`` may leave the empty output folder its
    write check made), the pickle never run."""
    from tests.test_checkpoint import make_bad

    root = tmp_path / "proj"
    base = ["profile=quick", f"paths.root={root}", "tracking.enabled=false"]
    kind, args = LOADERS[command]
    if command == "rl-resume":
        from idc.stages import rl as stage

        where = stage.out_dir(load_config(base + ["reward.social=false"])) / "checkpoint.pt"
        where.parent.mkdir(parents=True)
        make_bad(tmp_path, kind, case).replace(where)
        bad = where
    else:
        bad = make_bad(tmp_path, kind, case)
    walk = tmp_path / "walk.txt"  # two people walking 6 frames in a straight line (idc irl score's input)
    walk.write_text("".join(f"{10 * f}\t{p}\t{0.5 * f + p}\t{2.0 * p}\n" for f in range(6) for p in (1, 2)))
    before = _files(tmp_path)
    code, _, err = invoke_main(*args(bad, walk), *base)
    line = one_error_line(err)
    assert code == 2, err
    assert str(bad) in line, line
    assert _files(tmp_path) == before  # nothing written, and the pickle's marker file was not made
    assert not list(tmp_path.rglob("*.ran"))


@pytest.mark.faults
def test_irl_resume_refuses_bad_checkpoints_in_one_line(tmp_path):
    """``idc irl train irl.resume=true`` reads checkpoint.pt through :func:`idc.stages.irl._load_checkpoint`
    (called before any round; the stage needs a GOED first, so the loader is called directly here)."""
    from idc.stages import irl
    from tests.test_checkpoint import ERRORS, make_bad

    class State:
        round = 0

        def load_state_dict(self, state):
            raise AssertionError("a bad checkpoint must be refused before its state is used")

    cfg = load_config(["profile=quick", "tracking.enabled=false"])
    for case in (*BAD_CHECKPOINTS, "nan"):
        bad = make_bad(tmp_path, "irl_state", case)
        with pytest.raises(ERRORS[case]) as exc:
            irl._load_checkpoint(bad, State(), cfg)
        assert str(bad) in str(exc.value) and "\n" not in str(exc.value) and exc.value.exit_code == 2
    assert not list(tmp_path.rglob("*.ran"))
