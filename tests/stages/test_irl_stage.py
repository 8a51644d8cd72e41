"""``idc irl train`` / ``idc irl score`` end to end with profile=quick, in-process (idc/stages/irl.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from idc import checkpoint
from idc.config import load_config
from idc.envs.observation import SOCIAL_MEMORY_LAYOUT, FeatureLayout
from idc.errors import IdcError
from idc.models.reward_net import CheckpointError, RewardNet, read_reward_checkpoint, save_reward
from idc.stages.sections import goed_replay_configs
from tests.conftest import REPO

pytestmark = pytest.mark.slow

_TIMING = ("time_rl", "time_sample", "time_reward", "time_bc")  # time_bc: the warm start, if any


def _cfg(root, *extra):
    return load_config([f"paths.root={root}", "tracking.enabled=false", "profile=quick", *extra])


@pytest.fixture(scope="module")
def goed_root(tmp_path_factory, data_source):
    from idc.stages import fetch, goed

    root = tmp_path_factory.mktemp("irl")
    cfg = _cfg(root, f"data.source={data_source}")
    fetch.run(cfg)
    goed.run(cfg)
    return root


def _fresh_root(goed_root, tmp_path):
    """A project root sharing the fetched data and GOED (symlink), with its own outputs."""
    (tmp_path / "data").symlink_to(goed_root / "data", target_is_directory=True)
    return tmp_path


@pytest.fixture(scope="module")
def trained(goed_root):
    from idc.stages import irl

    cfg = _cfg(goed_root, "irl.rounds=3")
    return cfg, irl.run(cfg)


def test_quick_stage_outputs(trained):
    cfg, res = trained
    out = res.outputs
    for key in ("reward", "curves", "metrics", "figure", "config", "checkpoint"):
        assert out[key].is_file(), key
    curves = pd.read_csv(out["curves"])
    assert curves["round"].tolist() == [0, 1, 2, 3]
    assert curves.loc[0, "loss_goed"] == 1.0 and curves.loc[0, "loss_te"] == 1.0
    for col in ("loss_goed", "loss_te", "reward_expert", "reward_policy", "success_goed", "success_te",
                "heldout_auc"):
        assert np.isfinite(curves[col]).all(), col
    assert ((curves["reward_expert"] <= 0) & (curves["reward_expert"] >= -1)).all()
    m = json.loads(out["metrics"].read_text())
    assert m["rounds"] == 3 and 0.0 <= m["heldout_auc"] <= 1.0 and m["heldout_pairs"] > 0
    assert set(m) >= {"loss_goed", "loss_te", "success_goed", "heldout_auc_rot180",
                      "heldout_auc_rotation", "heldout_auc_speed", "heldout_auc_balanced", "expert_loss_val"}
    # the timings are in the run record and timings.csv, not in the content files
    record = json.loads((out["reward"].parent / "run.json").read_text())
    assert record["timings"]["seconds_per_round"] > 0 and record["timings"]["wall_seconds"] > 0
    assert not [k for k in m if "seconds" in k] and not [c for c in curves.columns if c.startswith("time_")]
    timings = pd.read_csv(out["reward"].parent / "timings.csv")
    assert timings["round"].tolist() == [0, 1, 2, 3] and (timings["time_rl"].iloc[1:] > 0).all()
    assert m["heldout_auc_balanced"] == pytest.approx(0.5 * (m["heldout_auc_rotation"] + m["heldout_auc_speed"]))
    assert m["monitor_estimator"] == cfg.irl.monitor_estimator and m["expert_l_sq_val"] >= 0.0
    for col in ("l_sq_plugin_goed", "l_sq_u_goed", "heldout_auc_balanced"):
        assert np.isfinite(curves[col]).all(), col
    assert "idc irl train" in res.message
    # the heuristic comparison per val scene and pooled, beside the GOED loss
    for scene in ("zara01", "zara02", "all"):
        for scorer in ("reward", "goal", "goal_walk", "margin"):
            for key in ("auc", "auc_rotation", "auc_speed", "auc_balanced", "auc_rot180"):
                assert math.isfinite(m[f"val_{scene}_{scorer}_{key}"]), (scene, scorer, key)
        best = max(m[f"val_{scene}_goal_auc"], m[f"val_{scene}_goal_walk_auc"])
        assert m[f"val_{scene}_margin_auc"] == pytest.approx(m[f"val_{scene}_reward_auc"] - best)
    assert m["val_all_reward_auc"] == pytest.approx(m["heldout_auc"]) or cfg.irl.auc_max_rows
    assert "zara01" in res.message and "heuristics" in res.message


def test_reward_round_trip_and_layout_error(trained, tmp_path):
    cfg, res = trained
    lay = SOCIAL_MEMORY_LAYOUT  # irl.memory=true: sigma + the previous velocity (issue 22)
    ck = read_reward_checkpoint(res.outputs["reward"], expected_feature_names=lay.names,
                                expected_layout_version=lay.version)
    assert FeatureLayout.from_dict(ck.extra["layout"]) == lay
    assert ck.config["irl"]["rounds"] == 3 and ck.extra["rounds"] == 3
    # the saved weights are the trained ones: same rewards as the net in the resume checkpoint
    state = checkpoint.load(res.outputs["checkpoint"], "irl_state").tensors  # the IrlState's networks
    net = RewardNet(lay.names, lay.version)
    net.load_state_dict(state["net"])
    x = torch.rand(16, 26)
    torch.testing.assert_close(ck.net(x), net(x))

    with pytest.raises(CheckpointError, match="feature layout mismatch"):
        read_reward_checkpoint(res.outputs["reward"], expected_feature_names=list(lay.names)[::-1])
    # a reward trained on another feature layout is refused by `idc irl score`, with a clear message
    from idc.stages import irl

    other = tmp_path / "other.pt"
    save_reward(other, RewardNet([f"x{i}" for i in range(24)], "other-v0", seed=0))
    track = cfg.paths.data + "/raw/eth_ucy/zara01/crowds_zara01.txt"
    with pytest.raises(CheckpointError, match=r"other\.pt: feature layout 'other-v0' is none of"):
        irl.score(load_config([f"paths.root={cfg.paths.root}", "tracking.enabled=false",
                               f"irl.reward_path={other}"]), track)


def test_score_a_trajectory_file(trained, tmp_path, capsys):
    from idc.stages import irl

    cfg, _ = trained
    track = f"{cfg.paths.data}/raw/eth_ucy/eth/biwi_eth.txt"  # a scene the reward never saw
    capsys.readouterr()
    out = irl.score(cfg, track)
    err = capsys.readouterr().err  # the quick-profile reward says what it is, in one line
    assert [ln for ln in err.splitlines() if "profile=quick" in ln] == [
        ln for ln in err.splitlines() if ln.startswith("note: ") and "reward.pt was trained at profile=quick" in ln]
    assert sum("profile=quick" in ln for ln in err.splitlines()) == 1
    per = pd.read_csv(out.outputs["scores"])
    assert len(per) == out.metrics["irl/score/pedestrians"] > 50
    cmp = json.loads(out.outputs["comparison"].read_text())
    assert cmp["pairs"] > 1000 and cmp["reward"].endswith("reward.pt")
    for key in ("auc", "auc/rotation", "auc/speed", "auc/balanced"):
        best = max(cmp[f"goal/{key}"], cmp[f"goal_walk/{key}"])
        assert cmp[f"margin/{key}"] == pytest.approx(cmp[f"reward/{key}"] - best)
        assert out.metrics[f"irl/score/reward/{key}"] == cmp[f"reward/{key}"]
    assert "margin over" in out.message
    assert ((per["mean_reward"] <= 0) & (per["mean_reward"] >= -1)).all()
    assert (per["min_reward"] <= per["mean_reward"]).all() and (per["steps"] >= 1).all()
    walk = tmp_path / "walk.txt"  # two people, 3 frames; no scene name in the path
    walk.write_text("".join(f"{10 * f}\t{p}\t{0.5 * f + p}\t{2.0 * p}\n" for f in range(3) for p in (1, 2)))
    with pytest.raises(IdcError, match="sampling interval"):
        irl.score(cfg, walk)
    cfg_dt = load_config([f"paths.root={cfg.paths.root}", "tracking.enabled=false", "irl.score_dt=0.4"])
    small = irl.score(cfg_dt, walk)
    assert pd.read_csv(small.outputs["scores"])["steps"].tolist() == [2, 2]
    bad = tmp_path / "bad_zara01.txt"
    bad.write_text("1 2 3\n")
    with pytest.raises(IdcError, match="bad_zara01.txt:1"):
        irl.score(cfg, bad)
    with pytest.raises(IdcError, match="no such trajectory file"):
        irl.score(cfg, "/nonexistent/file.txt")


def test_resume_repeats_the_uninterrupted_run_and_nan_keeps_checkpoint(trained, goed_root, tmp_path,
                                                                       monkeypatch):
    from idc.algos.irl import conditional, maxent
    from idc.stages import irl

    cfg, full = trained
    root = _fresh_root(goed_root, tmp_path)
    ckpt = root / "outputs" / "irl" / "eth" / "checkpoint.pt"
    module, name = (conditional, "conditional_update") if cfg.irl.estimator == "conditional" else \
        (maxent, "reward_update")
    real_update = getattr(module, name)
    calls, saved = [], []

    def boom_in_round_2(*a, **k):  # rounds 0 and 1 update the reward; round 2's update "diverges"
        calls.append(1)
        if len(calls) == 3:
            saved.append(ckpt.read_bytes())  # the checkpoint after round 1
            raise maxent.NonFiniteError("reward_update: non-finite loss (test)")
        return real_update(*a, **k)

    monkeypatch.setattr(module, name, boom_in_round_2)
    with pytest.raises(irl.IrlDivergedError, match=r"round 2 .*last good checkpoint .*checkpoint\.pt \(round 1\)"):
        irl.run(_cfg(root, "irl.rounds=3", "irl.checkpoint_every=1"))
    assert ckpt.read_bytes() == saved[0]  # the last good checkpoint is kept
    monkeypatch.setattr(module, name, real_update)

    with pytest.raises(IdcError, match=r"resume refuses a changed config \(irl\.batch 64 -> 32\)"):
        irl.run(_cfg(root, "irl.rounds=3", "irl.resume=true", "irl.batch=32"))

    import torch  # a checkpoint from before a setting existed resumes if the setting keeps its default
    payload = torch.load(ckpt, map_location="cpu", weights_only=True)
    del payload["meta"]["settings"]["irl"]["goed_contact"]
    torch.save(payload, ckpt)
    with pytest.raises(IdcError, match=r"resume refuses a changed config \(irl\.goed_contact True -> False\)"):
        irl.run(_cfg(root, "irl.rounds=3", "irl.resume=true", "irl.goed_contact=false"))

    res = irl.run(_cfg(root, "irl.rounds=3", "irl.resume=true"))
    a = pd.read_csv(res.outputs["curves"]).drop(columns=list(_TIMING), errors="ignore")
    b = pd.read_csv(full.outputs["curves"]).drop(columns=list(_TIMING), errors="ignore")
    pd.testing.assert_frame_equal(a, b)


def test_warm_start_runs_once_after_the_baseline_round(goed_root, tmp_path):
    """DAgger warm start (irl.bc_rounds): round 0 is still the untrained learner, the warm start's figures sit
    in row 1 only and in metrics.json."""
    from idc.stages import irl

    root = _fresh_root(goed_root, tmp_path)
    base = pd.read_csv(irl.run(_cfg(root, "irl.rounds=1", "irl.bc_rounds=0")).outputs["curves"])
    res = irl.run(_cfg(root, "irl.rounds=2", "irl.bc_rounds=2", "irl.bc_frames=60", "irl.bc_epochs=2",
                       "irl.bc_hold_rounds=1"))
    curves = pd.read_csv(res.outputs["curves"])
    warm = [c for c in curves.columns if c.startswith("bc_")]
    assert {"bc_success_0", "bc_success_1", "bc_action_mse", "bc_value_mse", "bc_frames"} <= set(warm)
    timings = pd.read_csv(res.outputs["reward"].parent / "timings.csv")
    assert curves[warm].notna().sum().eq(1).all() and curves.loc[1, warm].notna().all()
    assert timings["time_bc"].notna().sum() == 1 and timings.loc[1, "time_bc"] > 0
    cols = ["loss_goed", "loss_te", "l_sq_goed", "reward_policy", "success_goed"]
    pd.testing.assert_frame_equal(curves.loc[[0], cols], base.loc[[0], cols])  # the baseline is untouched
    m = json.loads(res.outputs["metrics"].read_text())
    assert m["loss_goed_after_warm_start"] == curves.loc[1, "loss_goed"] and m["bc_frames"] > 0


def test_resume_without_checkpoint_is_a_clear_error(goed_root, tmp_path):
    from idc.stages import irl

    root = _fresh_root(goed_root, tmp_path)
    with pytest.raises(IdcError, match="no checkpoint to resume from"):
        irl.run(_cfg(root, "irl.resume=true"))


def test_missing_goed_is_a_clear_error(tmp_path):
    from idc.stages import irl

    with pytest.raises(IdcError, match="idc goed build"):
        irl.run(_cfg(tmp_path))


def test_env_worker_runs_are_a_function_of_the_seed_and_resume(goed_root, tmp_path):
    """irl.workers=1 (the TE and one GOED sampling env in a child process): the worker holds the envs of
    REMOTE_ENVS, and a run interrupted after round 1 and resumed repeats the uninterrupted run."""
    from idc.algos.irl import ciirl
    from idc.algos.irl.workers import RemoteEnv
    from idc.stages import irl

    cfg = _cfg(goed_root, "irl.workers=1")
    envs = ciirl.make_irl_envs(cfg, lambda f: np.zeros(len(f)), workers=1, goed=goed_replay_configs(cfg))
    try:
        assert isinstance(envs.train_te, RemoteEnv) and isinstance(envs.sample_te, RemoteEnv)
        assert isinstance(envs.sample_goed[-1], RemoteEnv) and not isinstance(envs.sample_goed[0], RemoteEnv)
        assert envs.train_te.B == cfg.irl.te_envs and envs.sample_goed[-1].B == cfg.irl.sample_goed
        proc = envs.worker._proc
    finally:
        envs.close()
    assert not proc.is_alive()

    # constant lr: the cosine schedule is a function of irl.rounds, which the "interruption" here changes
    extra = ("irl.workers=1", "irl.bc_rounds=0", "irl.checkpoint_every=1", "irl.lr_schedule=constant")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    full = irl.run(_cfg(_fresh_root(goed_root, tmp_path / "a"), "irl.rounds=2", *extra))
    root = _fresh_root(goed_root, tmp_path / "b")
    irl.run(_cfg(root, "irl.rounds=1", *extra))
    res = irl.run(_cfg(root, "irl.rounds=2", "irl.resume=true", *extra))
    a = pd.read_csv(res.outputs["curves"]).drop(columns=list(_TIMING), errors="ignore")
    b = pd.read_csv(full.outputs["curves"]).drop(columns=list(_TIMING), errors="ignore")
    pd.testing.assert_frame_equal(a, b)
    assert a["steps_te"].gt(0).all()  # the worker's TE episodes were sampled


def test_env_worker_errors_are_one_line(goed_root):
    from idc.algos.irl.ciirl import worker_setup
    from idc.algos.irl.workers import EnvWorker, WorkerError

    cfg = _cfg(goed_root)
    with pytest.raises(WorkerError, match=r"building the envs: ValueError: unknown IRL env 'nope'"):
        EnvWorker(cfg, ["nope"], worker_setup)
    worker = EnvWorker(cfg, ["sample_te"], worker_setup)
    worker._proc.kill()
    worker._proc.join(10)
    with pytest.raises(WorkerError, match="ended unexpectedly"):
        worker.send("sample", name="sample_te", seed=0, max_steps=5, torch_seed=0)
        worker.recv()
    worker.close()


def test_diagnose_tool_scores_the_teacher_and_the_learner(trained, capsys):
    """tools/irl_diagnose.py on the quick run's checkpoint: the teacher walks the experts' own tracks, so it
    reaches the goal and scores a lower reward loss than the 3-round learner; a missing checkpoint is one line."""
    import importlib.util

    from tests.conftest import REPO

    spec = importlib.util.spec_from_file_location("irl_diagnose", REPO / "tools" / "irl_diagnose.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    cfg, res = trained
    args = [f"paths.root={cfg.paths.root}", "tracking.enabled=false", "profile=quick"]
    ckpt = ["--checkpoint", str(res.outputs["checkpoint"])]
    assert tool.main([*ckpt, "--episodes", "4", "--student", "--mean-action", "--student-set", "irl.bc_epochs=1",
                      *args]) == 0
    out = capsys.readouterr().out
    rows = {}
    for line in out.splitlines():  # table rows: a label, then return, R/step, L~, goal, collision, time-out
        words = line.split()
        try:
            rows[" ".join(words[:-6])] = [float(x) for x in words[-6:]]
        except ValueError:
            continue
    assert set(rows) == {"teacher (expert track)", "learner, no ped contact", "learner", "DAgger student",
                         "learner, mean action", "student, mean action"}, out
    teacher, learner = rows["teacher (expert track)"], rows["learner"]
    assert teacher[3] >= 0.75  # goal rate of 8 episodes along the recorded tracks
    assert teacher[2] < learner[2]  # normalised reward loss
    assert "learner collisions:" in out

    assert tool.main(["--checkpoint", str(cfg.paths.root) + "/nope.pt", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "nope.pt: no IRL checkpoint there" in err
    assert tool.main([*ckpt, "--student", "--student-set", "irl.nope=1", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: --student-set:") and "nope" in err


def test_score_falls_back_to_the_shipped_reward_and_bad_files_are_one_line(trained, tmp_path, monkeypatch,
                                                                            capsys):
    """`idc irl score` on a fresh clone: no outputs/ reward, so the one under paths.models is used (as
    `idc eval` does with policies); a malformed file or a missing reward is one line, exit 1; a bad
    estimator exit 2. In-process through the console entry point (idc.cli.main)."""
    import sys

    from idc import cli

    _, res = trained
    root = tmp_path / "clone"
    (root / "models" / "irl" / "eth").mkdir(parents=True)
    (root / "models" / "irl" / "eth" / "reward.pt").write_bytes(res.outputs["reward"].read_bytes())
    walk = tmp_path / "walk.txt"  # two people walking 6 frames in a straight line
    walk.write_text("".join(f"{10 * f}\t{p}\t{0.5 * f + p}\t{2.0 * p}\n" for f in range(6) for p in (1, 2)))
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2.0 3.0\n10 1 2.5\n")

    def run(*args):
        monkeypatch.setattr(sys, "argv", ["idc", *args, "tracking.enabled=false"])
        with pytest.raises(SystemExit) as done:
            cli.main()
        cap = capsys.readouterr()
        return done.value.code or 0, cap.out + cap.err, cap.err

    code, out, _ = run("irl", "score", str(walk), "--dt", "0.4", f"paths.root={root}")
    assert code == 0, out
    assert "shipped" in out and "margin over" in out and "goal_walk" in out
    assert (root / "outputs" / "irl" / "eth" / "scores" / "walk.json").is_file()
    code, out, err = run("irl", "score", str(bad), "--dt", "0.4", f"paths.root={root}")
    assert code == 1 and "bad.txt:2: expected 4 fields" in err and "Traceback" not in out
    assert len(err.strip().splitlines()) == 1
    code, out, err = run("irl", "score", str(walk), "--dt", "0.4", f"paths.root={tmp_path / 'empty'}")
    assert code == 1 and "no such reward checkpoint" in err
    code, out, err = run("irl", "train", f"paths.root={root}", "irl.estimator=nope")
    assert code == 2 and "irl.estimator" in err


def test_score_with_the_shipped_reward(trained, capsys):
    """``--reward shipped`` (``irl.reward_path=shipped``) scores with ``models/irl/<scene>/reward.pt``, which was
    trained at the paper profile: no quick-profile note."""
    from idc.stages import irl

    cfg, _ = trained
    track = f"{cfg.paths.data}/raw/eth_ucy/zara01/crowds_zara01.txt"
    base = [f"paths.root={cfg.paths.root}", f"paths.models={REPO / 'models'}", "tracking.enabled=false"]
    capsys.readouterr()
    irl.score(load_config(base), track)  # the quick-profile reward of outputs/ names the shipped one
    note = " ".join(capsys.readouterr().err.split())
    assert f"the shipped reward is {REPO / 'models' / 'irl' / 'eth' / 'reward.pt'}: pass --reward shipped" in note
    shipped_cfg = load_config([*base, "irl.reward_path=shipped"])
    out = irl.score(shipped_cfg, track)
    assert "profile=quick" not in capsys.readouterr().err
    cmp = json.loads(out.outputs["comparison"].read_text())
    assert cmp["reward"] == str(Path(shipped_cfg.paths.models) / "irl" / "eth" / "reward.pt")
    assert cmp["margin/auc"] > 0  # the shipped reward beats both heuristics on zara01
