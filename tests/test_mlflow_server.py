"""A real ``mlflow server`` on a loopback port (temp SQLite backend, temp artifact store served by the server):
a stage run with ``MLFLOW_TRACKING_URI`` pointing at it is read back through the REST client (params,
metrics, tags, artifacts). And with nothing listening on the port, the stage still writes its outputs, says
that tracking failed and exits 0. CI is a clean clone: the test starts everything itself."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from idc import tracking
from tests.conftest import run_cli

pytestmark = pytest.mark.slow

MLFLOW = Path(sys.executable).with_name("mlflow")
START_TIMEOUT = 240.0  # s; the server needs a few seconds idle, much longer on a loaded 2-core machine


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """``http://127.0.0.1:<port>`` of a running server; the whole process group is killed afterwards."""
    root = tmp_path_factory.mktemp("mlflow_server")
    port = _free_port()
    log = open(root / "server.log", "w")  # noqa: SIM115 - closed in the finally below
    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}  # no job-runner processes
    env.pop("MLFLOW_TRACKING_URI", None)
    proc = subprocess.Popen(
        [str(MLFLOW), "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
         "--backend-store-uri", f"sqlite:///{root / 'mlflow.db'}", "--artifacts-destination", str(root / "artifacts")],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while True:
            if proc.poll() is not None:
                log_tail = (root / "server.log").read_text()[-2000:]
                pytest.fail(f"mlflow server exited with {proc.returncode}:\n{log_tail}")
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"mlflow server not healthy after {START_TIMEOUT:.0f} s:\n"
                            f"{(root / 'server.log').read_text()[-2000:]}")
            time.sleep(0.5)
        yield url
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=30)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        log.close()


def _stage_env(uri: str) -> dict:
    return {"MLFLOW_TRACKING_URI": uri, "IDC_PARENT_RUN_ID": "", "DVC_STAGE": "", "IDC_PIPELINE_STAGE": ""}


def _fetch(tmp_path: Path, data_source: Path) -> None:
    """The fetched data the goed stage reads: set-up, so in process (the real CLI entry point; fetch logs no
    run), not a second interpreter start-up per test."""
    from typer.testing import CliRunner

    from idc import cli

    res = CliRunner().invoke(cli.app, ["data", "fetch", f"paths.root={tmp_path}", f"data.source={data_source}"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "data/raw/eth_ucy/README.md").is_file()


def test_a_stage_logs_to_a_real_tracking_server(server, tmp_path, data_source):
    from mlflow.tracking import MlflowClient

    _fetch(tmp_path, data_source)
    proc = run_cli("goed", "build", f"paths.root={tmp_path}", "goed.seed=3", env=_stage_env(server))
    assert proc.returncode == 0, proc.stderr
    assert "tracking failed" not in proc.stderr
    summary = json.loads((tmp_path / "data/goed/summary.json").read_text())

    client = MlflowClient(tracking_uri=server)  # REST
    exp = client.get_experiment_by_name("idc")
    (run,) = client.search_runs([exp.experiment_id])
    assert run.info.status == "FINISHED" and run.info.run_name.startswith("goed-default-")
    assert run.data.params["goed.seed"] == "3" and run.data.params["paths.root"] == str(tmp_path)
    assert run.data.metrics["goed/rows"] == summary["total"]["rows"]
    assert run.data.metrics["goed/pedestrians"] == summary["total"]["pedestrians"]
    tags = run.data.tags
    assert tags["idc.stage"] == "goed" and tags["idc.runner"] == "cli"
    assert "idc.dvc_stage" not in tags  # run by hand: no DVC stage
    assert tags["mlflow.source.git.commit"] and tags["mlflow.source.name"] == "idc goed build"
    assert tags["idc.output.goed.sha256"] == tracking.file_sha256(tmp_path / "data/goed/goed.parquet")
    # artifacts went through the server's artifact proxy
    assert run.info.artifact_uri.startswith("mlflow-artifacts:")
    assert {a.path for a in client.list_artifacts(run.info.run_id)} >= {"goed.parquet", "summary.json",
                                                                       "fig_goed_frame.png", "config.yaml",
                                                                       "headline.json"}
    assert {d.dataset.name for d in run.inputs.dataset_inputs} == {"eth_ucy.zara01", "eth_ucy.zara02"}
    got = client.download_artifacts(run.info.run_id, "summary.json", str(tmp_path))
    assert json.loads(Path(got).read_text()) == summary


def test_a_dead_server_costs_a_warning_not_the_results(tmp_path, data_source):
    _fetch(tmp_path, data_source)
    dead = f"http://127.0.0.1:{_free_port()}"  # nothing listens there
    proc = run_cli("goed", "build", f"paths.root={tmp_path}", env=_stage_env(dead))
    assert proc.returncode == 0, proc.stderr
    assert "tracking failed" in " ".join(proc.stderr.split())
    for name in ("goed.parquet", "summary.json", "fig_goed_frame.png", "config.yaml"):
        assert (tmp_path / "data/goed" / name).stat().st_size > 0
    assert json.loads((tmp_path / "data/goed/summary.json").read_text())["total"]["rows"] > 0
    assert "idc goed build:" in proc.stdout
