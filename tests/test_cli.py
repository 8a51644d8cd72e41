"""The real CLI, run as a user would, outputs in a temp dir.

Each command family (``--help``, ``config``, ``sim``, ``data``, ``goed``) keeps one test of ``python -m idc ...``
in a fresh interpreter (fixture ``cli``); the rest run the same entry point, :func:`idc.cli.main` (exit codes,
one-line errors), in this process (fixture ``idc`` of tests/conftest.py), which saves the interpreter's start-up and its imports
of torch, pandas, matplotlib and numba per call.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pandas as pd

from tests.conftest import REPO, invoke_main, run_cli


def _one_line_error(proc) -> str:
    """The error is the last line of stderr, alone (progress lines may precede it), with no traceback."""
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and lines[-1] == errors[0], proc.stderr
    return errors[0]


def test_help_lists_every_command_and_imports_no_torch():
    proc = run_cli("--help")
    assert proc.returncode == 0
    for cmd in ("sim", "config", "data", "goed"):
        assert cmd in proc.stdout
    probe = subprocess.run([sys.executable, "-c", "import sys, idc.cli; print('torch' in sys.modules)"],
                           capture_output=True, text=True, cwd=REPO, check=True)
    assert probe.stdout.strip() == "False"
    for sub in (["sim", "--help"], ["data", "fetch", "--help"], ["goed", "build", "--help"]):
        code, out, _ = invoke_main(*sub)
        assert code == 0 and "Usage:" in out, (sub, out)


def test_config_show_composes_overrides():
    proc = run_cli("config", "show", "scene=corridor", "reward.force=false")
    assert proc.returncode == 0
    assert "name: corridor" in proc.stdout and "force: false" in proc.stdout


def test_bad_overrides_exit_2_with_one_line(idc):
    """In-process; tests/test_reliability.py::test_bad_value_in_a_real_process checks exit 2 and the one line
    in a real process."""
    for args, fragment in [
        (("sim", "scene=atlantis"), "valid: corridor, eth"),
        (("sim", "env.yaw_mod=none"), "did you mean env.yaw_mode"),
        (("sim", "sim.episodes=many"), "sim.episodes"),
        (("goed", "build", "goed.scenes=[zara09]"), "zara09"),
    ]:
        proc = idc(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert fragment in _one_line_error(proc)
    assert not (idc.root / "outputs").exists()


def test_sim_writes_csv_figures_and_summary(idc):
    proc = idc("sim", "scene=corridor", "crowd=social_force", "--episodes", "2", "sim.batch_size=2")
    assert proc.returncode == 0, proc.stderr
    out = idc.root / "outputs" / "sim" / "corridor-fmwr-social_force-goal_pd"
    for name in ("episodes.csv", "pedestrians.csv", "summary.json", "config.yaml", "fig_trajectory_0.png",
                 "fig_velocity_0.png", "fig_torque_0.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["episodes"]) == 2
    rates = summary["completion_rate"] + summary["collision_rate"] + summary["timeout_rate"]
    assert abs(rates - 1.0) < 1e-12
    df = pd.read_csv(out / "episodes.csv")
    assert set(df["episode"]) == {0, 1}
    assert {"tau1", "Fx", "d1", "r_force", "r_collision"} <= set(df.columns)


def test_sim_point_mass(cli):
    """`idc sim` in a fresh interpreter."""
    proc = cli("sim", "robot=point_mass", "scene.n_pedestrians=0", "env.task=fixed", "--episodes", "1")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((cli.root / "outputs/sim/eth-point_mass-random_walk-goal_pd/summary.json").read_text())
    assert summary["completion_rate"] == 1.0


def test_fetch_and_goed_end_to_end(cli, idc, data_source):
    """`idc data fetch` in a fresh interpreter, then the rerun and `idc goed build` in this process."""
    proc = cli("data", "fetch", f"data.source={data_source}")
    assert proc.returncode == 0, proc.stderr
    assert idc.root == cli.root
    again = idc("data", "fetch", f"data.source={data_source}")
    assert again.returncode == 0 and "already present" in again.stdout
    proc = idc("goed", "build")
    assert proc.returncode == 0, proc.stderr
    goed = cli.root / "data" / "goed"
    df = pd.read_parquet(goed / "goed.parquet")
    summary = json.loads((goed / "summary.json").read_text())
    assert set(df["scene"]) == {"zara01", "zara02"}
    assert summary["total"]["rows"] == len(df) == 14464
    assert summary["scenes"]["zara01"]["pedestrians"] == 148
    assert (goed / "fig_goed_frame.png").stat().st_size > 0


def test_fetch_errors_are_one_line_and_leave_nothing(idc, data_source, tmp_path):
    bad = tmp_path / "corrupt"
    shutil.copytree(data_source, bad)
    target = bad / "zara01" / "crowds_zara01.txt"
    target.chmod(0o644)
    target.write_bytes(target.read_bytes().replace(b"\t", b" ", 1))
    proc = idc("data", "fetch", f"data.source={bad}")
    assert proc.returncode == 1
    assert "sha256 mismatch" in _one_line_error(proc)
    assert not (idc.root / "data" / "raw" / "eth_ucy").exists()
    proc = idc("data", "fetch", f"data.source={tmp_path / 'nowhere'}")
    assert proc.returncode == 1 and "does not exist" in _one_line_error(proc)


def test_goed_without_fetched_data_says_what_to_do(cli):
    """`idc goed build` in a fresh interpreter: exit 1, one line."""
    proc = cli("goed", "build")
    assert proc.returncode == 1
    assert "idc data fetch" in _one_line_error(proc)
    assert not (cli.root / "data" / "goed").exists()


def test_sim_logs_its_run_to_the_local_mlflow_store(idc):
    proc = idc("sim", "scene=corridor", "scene.n_pedestrians=0", "env.task=fixed", "--episodes", "1",
               tracking=True)
    assert proc.returncode == 0, proc.stderr
    db = idc.root / "mlflow.db"
    assert db.exists()
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{db}")
    exp = client.get_experiment_by_name("idc")
    runs = client.search_runs([exp.experiment_id])
    assert len(runs) == 1
    run = runs[0]
    assert run.data.metrics["sim/completion_rate"] == 1.0
    assert run.data.params["scene.name"] == "corridor"
    assert run.data.tags["idc.stage"] == "sim"
    arts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert "summary.json" in arts and "fig_trajectory_0.png" in arts


def test_tracking_failure_does_not_lose_results(idc):
    proc = idc("sim", "scene=corridor", "scene.n_pedestrians=0", "env.task=fixed", "--episodes", "1",
               "tracking.uri=http://127.0.0.1:9", tracking=True, env={"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0"})
    assert proc.returncode == 0, proc.stderr
    assert "tracking failed" in proc.stderr
    assert (idc.root / "outputs/sim/corridor-fmwr-random_walk-goal_pd/summary.json").exists()
