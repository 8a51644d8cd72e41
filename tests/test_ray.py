"""launcher=ray on a real local Ray cluster (one per module): eval rows and sweep runs equal the local
ones."""

from __future__ import annotations

import dataclasses

import pandas as pd
import pytest
import torch

from idc import checkpoint
from idc.config import load_config
from idc.stages import evaluate, sweep
from idc.stages import rl as rl_stage

ray = pytest.importorskip("ray")

#: episodes time out after 4 s: the rows are as seed-dependent as after 10 s, and each one-episode Ray task
#: steps 200 decisions instead of 500 (~1.5 s less per episode, on Ray and in the local run alike)
EVAL = ["profile=quick", "tracking.enabled=false", "eval.policies=[goal_pd,social_force]", "eval.repeats=2",
        "eval.batch_size=1", "eval.figures=false", "eval.gif=false", "eval.timing_period=0", "env.t_max=4",
        "eval.scenes=[eth]"]
RL = ["profile=quick", "tracking.enabled=false", "reward.social=false", "env.t_max=4",
      "algo.frames_per_batch=120", "algo.eval_episodes=1", "algo.max_iterations=2", "sweep.seeds=[0,1]"]


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module, started by the launcher's own session (address null: a new local
    cluster even when RAY_ADDRESS names another one); later sessions reuse it and leave it running."""
    import os
    import socket

    from idc.launch import ray_backend

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        dead = f"127.0.0.1:{s.getsockname()[1]}"
    cfg = load_config(["launcher=ray", "launcher.ray.num_cpus=2"])
    old = os.environ.get("RAY_ADDRESS")
    os.environ["RAY_ADDRESS"] = dead  # ray.init() without address="local" would try to join it, for minutes
    try:
        ctx = ray_backend.session(cfg)
        started = ctx.__enter__()
    finally:
        if old is None:
            os.environ.pop("RAY_ADDRESS")
        else:
            os.environ["RAY_ADDRESS"] = old
    assert started.is_initialized() and ray_backend.cluster_cpus(started) == 2
    yield started
    ctx.__exit__(None, None, None)
    assert not ray.is_initialized()


@pytest.mark.slow
def test_eval_on_ray_gives_the_local_rows(tmp_path, local_ray):
    local = load_config([f"paths.root={tmp_path / 'local'}", *EVAL])
    on_ray = load_config([f"paths.root={tmp_path / 'ray'}", *EVAL, "launcher=ray"])
    assert on_ray.launcher.name == "ray"
    evaluate.run(local)
    evaluate.run(on_ray)
    a = (tmp_path / "local" / "outputs" / "eval" / "episodes.csv").read_text()
    b = (tmp_path / "ray" / "outputs" / "eval" / "episodes.csv").read_text()
    assert a == b
    rows = pd.read_csv(tmp_path / "ray" / "outputs" / "eval" / "episodes.csv")
    assert len(rows) == 2 * 2  # policies x repeats, from 4 Ray tasks of one episode each
    assert sorted(set(rows["policy"])) == ["goal_pd", "social_force"]


def _run_files(root, run):
    d = root / "outputs" / "rl" / run
    curves = pd.read_csv(d / "curves.csv")
    pol = checkpoint.load(d / "policy.pt", "policy").tensors
    return curves, pol


@pytest.mark.slow
def test_sweep_on_ray_equals_the_sequential_runs(tmp_path, local_ray):
    seq = load_config([f"paths.root={tmp_path / 'seq'}", *RL])
    par = load_config([f"paths.root={tmp_path / 'ray'}", *RL, "launcher=ray"])
    # the sequential fallback trains exactly what `idc rl train seed=<s> rl.run_name=<name>-s<s>` trains
    for c in sweep.seed_configs(seq):
        plain = load_config([f"paths.root={tmp_path / 'seq'}", *RL, f"seed={c.seed}",
                             f"rl.run_name=idc_sran-eth-random_walk-s{c.seed}"])
        assert dataclasses.asdict(c) == dataclasses.asdict(plain)
    res_seq = sweep.run(seq)
    res_ray = sweep.run(par)
    assert "on Ray" in res_ray.message and "one after the other" in res_seq.message
    curves = {}
    for s in (0, 1):
        run = f"idc_sran-eth-random_walk-s{s}"
        ca, pa = _run_files(tmp_path / "seq", run)
        cb, pb = _run_files(tmp_path / "ray", run)
        assert list(ca["iteration"]) == [1, 2]
        # curves.csv holds no wall-clock columns (fps, wall_s: timings.csv), so the two are equal as they are
        assert not [c for c in ca.columns if c.endswith(("fps", "_s"))]
        pd.testing.assert_frame_equal(ca, cb)
        for net in ("actor", "critic"):
            assert pa[net].keys() == pb[net].keys()
            for k in pa[net]:
                assert torch.equal(pa[net][k], pb[net][k]), (run, net, k)
        curves[s] = ca
    # the seed matters: the two runs differ (so the equality above is not vacuous)
    assert not curves[0]["loss_policy"].equals(curves[1]["loss_policy"])
    for root in ("seq", "ray"):
        summary = pd.read_csv(tmp_path / root / "outputs" / "rl" / "sweep-idc_sran-eth-random_walk" /
                              "summary.csv")
        assert list(summary["seed"]) == [0, 1]
        assert list(summary["run"]) == ["idc_sran-eth-random_walk-s0", "idc_sran-eth-random_walk-s1"]
        assert (summary["iterations"] == 2).all() and (summary["task_wall_s"] > 0).all()
    a = pd.read_csv(tmp_path / "seq" / "outputs" / "rl" / "sweep-idc_sran-eth-random_walk" / "summary.csv")
    b = pd.read_csv(tmp_path / "ray" / "outputs" / "rl" / "sweep-idc_sran-eth-random_walk" / "summary.csv")
    same = ["seed", "run", "iterations", "frames", "final_completion", "final_tar", "final_collision"]
    pd.testing.assert_frame_equal(a[same], b[same])
    assert rl_stage.out_dir(sweep.seed_configs(par)[1]).name == "idc_sran-eth-random_walk-s1"


@pytest.mark.slow
def test_eval_on_ray_finds_a_learned_policy_given_by_relative_path(tmp_path, local_ray, monkeypatch):
    """Ray workers run in another directory: the policy file must reach them as an absolute path."""
    from idc.envs.observation import ADM_LAYOUT
    from idc.models.policy import make_actor, make_critic, save_policy

    settings = {"yaw_mode": "project", "decision_steps": 1, "control_dt": 0.02, "adm_decision_dt": 0.4,
                "guidance": "goal"}
    save_policy(tmp_path / "mlp.pt", make_actor(ADM_LAYOUT.dim, 2), make_critic(ADM_LAYOUT.dim),
                layout=ADM_LAYOUT, mode="adm", settings=settings)
    monkeypatch.chdir(tmp_path)  # the local Ray's workers keep the directory they started in
    over = [*EVAL, "eval.policies=[mlp]", "+eval.policy_paths.mlp=mlp.pt", "eval.scenes=[corridor]"]
    evaluate.run(load_config(["paths.root=local", *over]))
    evaluate.run(load_config(["paths.root=ray", *over, "launcher=ray"]))
    a = (tmp_path / "local" / "outputs" / "eval" / "episodes.csv").read_text()
    assert a == (tmp_path / "ray" / "outputs" / "eval" / "episodes.csv").read_text()
    assert len(pd.read_csv(tmp_path / "ray" / "outputs" / "eval" / "episodes.csv")) == 2
