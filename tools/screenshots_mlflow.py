"""Screenshots of the MLflow UI over a pipeline's store, for the README's tracking section (docs/img/).

    python tools/screenshots_mlflow.py --store mlflow.db --out docs/img

Run it after ``make demo`` (or ``idc pipeline profile=quick``). It starts ``mlflow ui`` on the loopback
interface over the store, opens four pages in a headless Chromium and writes:

* ``mlflow_runs.png``: the experiment's Runs page (what ``mlflow ui`` opens for the experiment);
* ``mlflow_rl_run.png``: the ``rl@idc_sran`` run: its source, commit, inputs (the reward model) and model;
* ``mlflow_model.png``: the ``policy-idc_sran`` model page with its metrics, the eval run's Table 1 results;
* ``mlflow_irl_curves.png``: the IRL run's metric charts (the per-round curves).

It needs what the project does not install: the Python package ``playwright`` (``pip install playwright``)
and a Chromium, by default Debian's (``apt-get install chromium``: ``/usr/bin/chromium``; ``--chromium`` for
another). No browser is downloaded. PNGs over ``--max-kb`` are reduced to a 256-colour palette.
"""

from __future__ import annotations

import argparse
import contextlib
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def mlflow_ui(store: Path, port: int, timeout: float = 180.0):
    """``mlflow ui`` over ``store`` on 127.0.0.1:``port``, until the block ends; yields its base URL."""
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", f"sqlite:///{store.resolve()}",
           "--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        try:
            t0 = time.monotonic()
            while not _healthy(base):
                if proc.poll() is not None or time.monotonic() - t0 > timeout:
                    log.seek(0)
                    sys.exit(f"mlflow ui did not start:\n{log.read().decode(errors='replace')[-2000:]}")
                time.sleep(1)
            yield base
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def _healthy(base: str) -> bool:
    try:
        with urllib.request.urlopen(f"{base}/health", timeout=5) as r:
            return r.status == 200
    except OSError:
        return False


def targets(store: Path, experiment: str, variant: str) -> dict:
    """The ids the pages need, from the latest ``idc pipeline`` (or ``dvc repro``) run of the store."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{store.resolve()}")
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        sys.exit(f"{store}: no experiment {experiment!r} (run `make demo` first)")
    parents = client.search_runs([exp.experiment_id], "tags.`idc.stage` = 'pipeline'",
                                 order_by=["attributes.start_time DESC"], max_results=1)
    if not parents:
        sys.exit(f"{store}: no pipeline run in experiment {experiment!r}")
    children = {r.data.tags.get("idc.dvc_stage"): r for r in client.search_runs(
        [exp.experiment_id], f"tags.mlflow.parentRunId = '{parents[0].info.run_id}'")}
    rl, irl = children.get(f"rl@{variant}"), children.get("irl")
    if rl is None or irl is None or not rl.outputs.model_outputs:
        sys.exit(f"{store}: the latest pipeline run has no rl@{variant} run with a model, or no irl run")
    return {"exp": exp.experiment_id, "rl": rl.info.run_id, "irl": irl.info.run_id,
            "model": rl.outputs.model_outputs[0].model_id, "rl_name": rl.info.run_name}


def shrink(path: Path, max_kb: int) -> None:
    """Reduce ``path`` to a 256-colour palette if it is over ``max_kb``."""
    if path.stat().st_size <= max_kb * 1024:
        return
    from PIL import Image

    img = Image.open(path).convert("RGB")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


#: MLflow 3's UI opens an experiment on its GenAI pages unless told the workflow (the sidebar's toggle)
ML = "workflowType=machine_learning"


def _pages(ids: dict) -> list[tuple[str, str, str, str | None]]:
    """(file, route, text to wait for, text to type in the page's search box) of each screenshot."""
    e = ids["exp"]
    return [("mlflow_runs.png", f"#/experiments/{e}/runs?{ML}", "pipeline-", None),
            ("mlflow_rl_run.png", f"#/experiments/{e}/runs/{ids['rl']}?{ML}", "Logged models", None),
            ("mlflow_model.png", f"#/experiments/{e}/models/{ids['model']}?{ML}", "Metrics", "completion_rate"),
            ("mlflow_irl_curves.png", f"#/experiments/{e}/runs/{ids['irl']}/model-metrics?{ML}", "irl", "loss")]


def shoot(base: str, ids: dict, out: Path, chromium: str, width: int, height: int, max_kb: int) -> list[Path]:
    from playwright.sync_api import sync_playwright

    written = []
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=chromium, headless=True, args=ARGS,
                                                   viewport={"width": width, "height": height})
        try:
            page = ctx.new_page()
            for name, route, text, search in _pages(ids):
                page.goto(f"{base}/{route}")
                page.get_by_text(text).first.wait_for(timeout=180_000)  # a loaded machine takes a while
                with contextlib.suppress(Exception):  # the assistant side panel, open on a first visit
                    page.get_by_role("button", name="Close").first.click(timeout=3_000)
                clip = None
                if name == "mlflow_runs.png":  # the pipeline's run, expanded to show its stage runs
                    page.locator(".ag-row").filter(has_text="pipeline-").first.locator("button").first.click()
                    page.get_by_text("rl-idc_sran").first.wait_for(timeout=120_000)
                    clip = {"x": 0, "y": 0, "width": width, "height": min(height, 520)}
                if search:
                    box = page.get_by_placeholder("Search metric").first
                    box.scroll_into_view_if_needed()
                    box.fill(search)
                time.sleep(4)  # tables and charts draw after their data arrives
                page.screenshot(path=str(out / name), clip=clip)
                shrink(out / name, max_kb)
                written.append(out / name)
        finally:
            ctx.close()
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--store", type=Path, default=Path("mlflow.db"), help="the SQLite store (default mlflow.db)")
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--experiment", default="idc")
    ap.add_argument("--variant", default="idc_sran", help="the policy whose run and model are shown")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--port", type=int, default=0, help="default: a free port")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--max-kb", type=int, default=290)
    a = ap.parse_args()
    if not a.store.is_file():
        sys.exit(f"{a.store}: no such store (run `make demo` first, or pass --store)")
    if not Path(a.chromium).is_file():
        sys.exit(f"{a.chromium}: no Chromium there (apt-get install chromium, or pass --chromium)")
    ids = targets(a.store, a.experiment, a.variant)
    with mlflow_ui(a.store, a.port or _free_port()) as base:
        for path in shoot(base, ids, a.out, a.chromium, a.width, a.height, a.max_kb):
            print(f"{path} ({path.stat().st_size // 1024} kB)")


if __name__ == "__main__":
    main()
