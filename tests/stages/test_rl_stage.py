"""``idc rl train`` / ``idc rl compare`` (idc.stages.rl): quick-profile smoke runs of the three variants,
outputs, run names, resume, errors."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from idc.config import load_config
from idc.errors import IdcError
from idc.models.policy import load_policy
from idc.params import make_sim
from idc.stages import rl as stage

BASE = ["profile=quick", "tracking.enabled=false", "reward.social=false", "env.t_max=4", "algo.frames_per_batch=120",
        "algo.eval_episodes=1"]


def _cfg(tmp_path, *extra):
    return load_config([f"paths.root={tmp_path}", *BASE, *extra])


@pytest.mark.slow
@pytest.mark.parametrize("variant, name, mode, act_dim", [
    ([], "idc_sran-eth-random_walk", "idc", 4),
    (["reward.force=false"], "idc-eth-random_walk", "idc", 4),
    (["algo=adm"], "adm_rl-eth-random_walk", "adm", 2),
])
def test_quick_profile_smoke(tmp_path, variant, name, mode, act_dim):
    cfg = _cfg(tmp_path, *variant)
    res = stage.run(cfg)
    dest = tmp_path / "outputs" / "rl" / name
    assert res.outputs["policy"] == dest / "policy.pt"
    for f in ("policy.pt", "checkpoint.pt", "curves.csv", "metrics.json", "config.yaml", "fig_losses.png",
              "fig_tar.png"):
        assert (dest / f).is_file(), f
    curves = pd.read_csv(dest / "curves.csv")
    assert list(curves["iteration"]) == [1, 2, 3]
    assert (pd.read_csv(dest / "timings.csv")["fps"] > 0).all()  # the speed is a sidecar, not a curve
    assert not [c for c in curves.columns if "fps" in c or c == "wall_s"]
    for col in ("loss_policy", "loss_value", "entropy", "tar", "eval_completion", "eval_collision",
                "r_force", "r_avoidance", "r_collision", "r_completion", "r_social"):
        assert np.isfinite(curves[col]).all(), col
    if "reward.force=false" in variant or mode == "adm":
        assert (curves["r_force"] == 0).all()
    else:
        assert (curves["r_force"] != 0).any()
    metrics = json.loads((dest / "metrics.json").read_text())
    assert metrics["iterations"] == 3 and metrics["frames"] == 3 * cfg.algo.frames_per_batch
    assert metrics["mode"] == mode
    pol = load_policy(dest / "policy.pt")
    sim = make_sim(cfg, batch_size=3)
    sim.reset()
    pol_layout = pol.layout
    assert pol.mode == mode and pol_layout == sim.layout.to_dict()  # the checkpoint keeps the layout as data
    assert pol.settings["decision_steps"] == cfg.env.decision_steps
    a = pol.act(sim.observe())
    assert a.shape == (3, act_dim) and a.dtype == np.float64
    assert "idc rl train" in res.message and name in res.message


def test_zero_iterations_is_a_warm_start_only_run(tmp_path):
    """algo.max_iterations=0 with a DAgger warm start: the warm-started policy is evaluated and written, the
    per-iteration figures are null (it crashed on the empty curves once)."""
    cfg = _cfg(tmp_path, "algo.max_iterations=0", "rl.bc_teacher=social_force", "rl.bc_frames=40",
               "rl.bc_rounds=2", "rl.bc_epochs=1", "rl.keep_best=true", "rl.bc_launch_time=1",
               "rl.bc_launch_weight=3")
    res = stage.run(cfg)
    dest = tmp_path / "outputs" / "rl" / "idc_sran-eth-random_walk"
    metrics = json.loads((dest / "metrics.json").read_text())
    assert metrics["iterations"] == 0 and metrics["frames"] == 0 and metrics["selected_iteration"] == 0
    assert metrics["final_tar"] is None and "fps_mean" not in metrics
    assert json.loads((dest / "run.json").read_text())["timings"]["fps_mean"] is None
    assert np.isfinite(metrics["warm_tar"]) and 0 <= metrics["warm_eval_completion"] <= 1
    assert metrics["bc_rounds"] == 2
    assert load_policy(dest / "policy.pt").mode == "idc"
    assert "warm-start evaluation" in res.message and "peak |a|" in res.message


def test_run_names():
    c = load_config(["algo=ppo", "++rl.tag=fast"])
    assert stage.run_name(c) == "idc_sran-eth-random_walk-ppo-fast"
    assert stage.run_name(load_config(["crowd=social_force", "scene=corridor", "reward.force=false"])) == \
        "idc-corridor-social_force"
    assert stage.run_name(load_config(["rl.run_name=mine"])) == "mine"


@pytest.mark.slow
def test_resume_continues_a_stopped_run(tmp_path):
    stage.run(_cfg(tmp_path, "algo.max_iterations=2"))
    stage.run(_cfg(tmp_path, "algo.max_iterations=3", "rl.resume=true"))
    curves = pd.read_csv(tmp_path / "outputs" / "rl" / "idc_sran-eth-random_walk" / "curves.csv")
    assert list(curves["iteration"]) == [1, 2, 3]


def test_user_errors_are_idc_errors(tmp_path):
    with pytest.raises(IdcError, match="no checkpoint to resume"):
        stage.run(_cfg(tmp_path, "rl.resume=true"))
    with pytest.raises(IdcError, match="no learned social reward"):
        stage.run(_cfg(tmp_path, "reward.social=true"))
    with pytest.raises(IdcError, match="no such run"):
        stage.compare(_cfg(tmp_path), ["nope"])


def test_compare_overlays_runs(tmp_path):
    # two runs' curves as `idc rl train` writes them (columns of curves.csv), with and without R_f
    for name, shift in (("idc_sran-eth-random_walk", 0.0), ("idc-eth-random_walk", 5.0)):
        it = np.arange(1, 13)
        df = pd.DataFrame({"iteration": it, "loss_policy": -1.0 / it, "loss_value": 10.0 / it + shift,
                           "tar": np.where(it % 2 == 0, it - shift, np.nan), "eval_completion": it / 12})
        d = tmp_path / "outputs" / "rl" / name
        d.mkdir(parents=True)
        df.to_csv(d / "curves.csv", index=False)
    res = stage.compare(_cfg(tmp_path), ["idc_sran-eth-random_walk", "idc-eth-random_walk"])
    assert res.outputs["fig_tar"].is_file() and res.outputs["fig_losses"].is_file()
    table = pd.read_csv(res.outputs["table"]).set_index("run")
    # criterion 1/2 (|L_pi| + L_V) < 1 over 10 iterations: first met at iteration 12 without the shift
    assert table.loc["idc_sran-eth-random_walk", "converged_iteration"] == 12
    assert np.isnan(table.loc["idc-eth-random_walk", "converged_iteration"])
    assert table.loc["idc-eth-random_walk", "final_tar"] == 12 - 5.0
    assert "idc-eth-random_walk" in res.message
    bad = tmp_path / "outputs" / "rl" / "bad"
    bad.mkdir()
    (bad / "curves.csv").write_text("a,b\n1,2\n")
    with pytest.raises(IdcError, match="not an idc rl curves file"):
        stage.compare(_cfg(tmp_path), ["bad"])


def _has_rl_command() -> bool:
    from idc import cli

    return any(g.name == "rl" for g in cli.app.registered_groups)


@pytest.mark.slow
@pytest.mark.skipif(not _has_rl_command(), reason="`idc rl` is not registered in idc/cli.py yet")
def test_cli_train_and_compare(idc):
    """Through the console entry point (idc.cli.main) in this process; `idc rl train` in a fresh interpreter is
    tests/test_reliability.py::test_bad_value_in_a_real_process and ::test_sigkill_of_rl_train_between_writes_*."""
    r = idc("rl", "train", *BASE[:1], *BASE[2:], "algo.max_iterations=1")
    assert r.returncode == 0, r.stderr
    assert "idc_sran-eth-random_walk" in r.stdout
    r = idc("rl", "compare", "idc_sran-eth-random_walk")
    assert r.returncode == 0, r.stderr
    r = idc("rl", "train", "profile=quick", "rl.resume=true", "rl.run_name=missing", "reward.social=false")
    assert r.returncode == 1 and "error:" in r.stderr and "no checkpoint" in r.stderr and "Traceback" not in r.stderr
