"""The launcher config, sweep planning and the no-Ray errors (fast: no Ray cluster is started)."""

from __future__ import annotations

import sys

import pytest

from idc import launch
from idc.config import load_config
from idc.errors import ConfigError, IdcError
from idc.eval import parallel, policies, runner
from idc.launch import ray_backend
from idc.stages import sweep
from idc.stages.sections import eval_scene_config


def test_launcher_group_and_keys():
    c = load_config([])
    assert c.launcher.name == "local" and not launch.uses_ray(c)
    r = load_config(["launcher=ray", "launcher.ray.address=10.0.0.1:6379", "launcher.ray.num_cpus=3"])
    assert launch.uses_ray(r)
    assert (r.launcher.ray.address, r.launcher.ray.num_cpus) == ("10.0.0.1:6379", 3)
    assert parallel.describe(r.launcher, 0, 4) == "Ray (10.0.0.1:6379)"
    assert parallel.describe(c.launcher, 1, 4) == "1 worker(s)"
    with pytest.raises(ConfigError, match="valid: local, ray"):
        load_config(["launcher=slurm"])
    with pytest.raises(ConfigError, match="launcher.name='slurm'"):
        launch.uses_ray(load_config(["launcher.name=slurm"]))


@pytest.fixture
def no_ray(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError


def test_missing_ray_is_a_one_line_error(no_ray):
    with pytest.raises(ray_backend.RayNotInstalledError, match=r"pip install 'idc\[ray\]'") as exc:
        ray_backend.require_ray()
    assert "\n" not in str(exc.value) and isinstance(exc.value, IdcError)


def test_eval_jobs_on_ray_without_ray(no_ray):
    cfg = load_config(["tracking.enabled=false", "profile=quick", "launcher=ray", "eval.scenes=[corridor]",
                       "eval.repeats=1", "eval.policies=[goal_pd]", "eval.timing_period=0"])
    scenes = {"corridor": eval_scene_config(cfg, "corridor")}
    jobs = runner.plan_jobs(cfg, scenes, policies.resolve_specs(cfg))
    assert jobs and jobs[0].cfg.launcher.name == "ray"  # the launcher travels with the jobs
    with pytest.raises(ray_backend.RayNotInstalledError):
        parallel.run_jobs(jobs, workers=1, show_progress=False)
    local = load_config(["launcher=local"]).launcher
    res = parallel.run_jobs(jobs, workers=1, show_progress=False, launcher=local)  # explicit launcher wins
    assert len(res) == 1 and res[0][0].row["policy"] == "goal_pd"


def test_sweep_on_ray_without_ray_writes_nothing(tmp_path, no_ray):
    cfg = load_config([f"paths.root={tmp_path}", "tracking.enabled=false", "launcher=ray",
                       "reward.social=false"])
    with pytest.raises(ray_backend.RayNotInstalledError):
        sweep.run(cfg)
    assert not (tmp_path / "outputs").exists()


def test_seed_configs_and_names(tmp_path):
    cfg = load_config([f"paths.root={tmp_path}", "sweep.seeds=[3,7]", "reward.force=false"])
    cs = sweep.seed_configs(cfg)
    assert [c.seed for c in cs] == [3, 7]
    assert [c.rl.run_name for c in cs] == ["idc-eth-random_walk-s3", "idc-eth-random_walk-s7"]
    assert cs[0].algo == cfg.algo and cs[0].reward == cfg.reward  # nothing else changes
    assert sweep.out_dir(cfg) == tmp_path / "outputs" / "rl" / "sweep-idc-eth-random_walk"
    named = load_config(["sweep.name=abl", "sweep.seeds=[1]"])
    assert sweep.seed_configs(named)[0].rl.run_name == "abl-s1"
    with pytest.raises(ConfigError, match="sweep.seeds is empty"):
        sweep.seed_configs(load_config(["sweep.seeds=[]"]))
    with pytest.raises(ConfigError, match="twice"):
        sweep.seed_configs(load_config(["sweep.seeds=[1,1]"]))


def test_absolute_paths_for_remote_workers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = load_config(["paths.root=proj", "reward.social_path=r/reward.pt"])
    ab = sweep._absolute(cfg)
    assert ab.paths.outputs == str(tmp_path / "proj" / "outputs")
    assert ab.reward.social_path == str(tmp_path / "r" / "reward.pt") and ab.rl.init_policy is None


def test_files_sent_back_by_a_ray_task_land_once(tmp_path):
    dest = tmp_path / "outputs" / "rl" / "x-s0"
    res = {"dest": str(dest), "files": {"curves.csv": b"iteration\n1\n", "sub/a.bin": b"\x00\x01"}}
    assert sweep._land(res) == 2  # a driver that does not share the workers' filesystem
    assert (dest / "curves.csv").read_bytes() == b"iteration\n1\n" and (dest / "sub" / "a.bin").is_file()
    assert sweep._land(res) == 0  # a shared filesystem: already there with the same bytes
    (dest / "curves.csv").write_bytes(b"stale")
    assert sweep._land(res) == 1 and (dest / "curves.csv").read_bytes() == b"iteration\n1\n"


def test_cli_sweep_seeds_sugar(cli, tmp_path):
    """``seeds=`` and ``--seeds`` reach sweep.seeds: the first through the CLI's commands in process (the
    error is the config's, exit code 2), the second through the real entry point (one line on stderr)."""
    from typer.testing import CliRunner

    from idc import cli as idc_cli

    res = CliRunner().invoke(idc_cli.app, ["rl", "sweep", "seeds=[]", f"paths.root={tmp_path}",
                                           "tracking.enabled=false"])
    assert isinstance(res.exception, ConfigError) and res.exception.exit_code == 2, res.output
    assert "sweep.seeds is empty" in str(res.exception) and "\n" not in str(res.exception)
    r = cli("rl", "sweep", "--seeds", "2,2")
    assert r.returncode == 2 and "twice" in r.stderr


def test_unreachable_cluster_fails_fast_with_one_line():
    import socket

    pytest.importorskip("ray")
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = load_config(["launcher=ray", f"launcher.ray.address=127.0.0.1:{port}"])
    with (pytest.raises(ray_backend.RayLaunchError, match="nothing answers at launcher.ray.address") as exc,
          ray_backend.session(cfg)):
        pass
    assert "\n" not in str(exc.value)
