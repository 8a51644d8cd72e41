"""Fault injection, signals (issue 38): SIGINT and SIGTERM at start-up and mid-run of ``idc sim`` and
``idc rl train profile=quick`` end in one line, exit 130 / 143, the checkpoint kept, no traceback, nothing
half-written; a run stopped by SIGTERM resumes.

A signal at start-up is delivered at a precise point, not after a sleep: a meta-path finder (:data:`BOOT`)
raises it when the command imports its stage module, from inside a weakref callback, where Python ignores
exceptions (importlib's module-lock callback ``cb`` is one; that is where the lost Ctrl-C of issue 38 landed).
Python's own handler loses it there and the command runs on; idc's (:mod:`idc.interrupts`) raises it again.
Mid-run, the signal is sent once the run has written its first checkpoint.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from idc import io
from idc.config import load_config
from tests.conftest import DATA_SOURCE, REPO, invoke_main

pytestmark = pytest.mark.faults

#: ``python -c BOOT <SIGNAL> <module> <entry> <idc args...>``: run idc through ``entry`` (``module``:
#: ``python -m idc``, ``script``: the console script's ``from idc.cli import main``) and raise ``SIGNAL`` inside a
#: weakref callback when ``module`` is first imported. SIGINT's handler is set explicitly: a test run from a
#: background shell starts with SIGINT ignored.
BOOT = """
import runpy, signal, sys, weakref
signal.signal(signal.SIGINT, signal.default_int_handler)
SIG, TARGET, ENTRY = getattr(signal, sys.argv[1]), sys.argv[2], sys.argv[3]

class Deliver:
    fired = False

    def find_spec(self, name, path=None, target=None):
        if name == TARGET and not Deliver.fired:
            Deliver.fired = True
            class Obj: pass
            obj = Obj()
            ref = weakref.ref(obj, lambda _: signal.raise_signal(SIG))
            del obj  # the callback runs here: an exception raised in it is ignored by Python
        return None

sys.meta_path.insert(0, Deliver())
sys.argv = ["idc", *sys.argv[4:]]
if ENTRY == "module":
    runpy.run_module("idc", run_name="__main__")
else:
    from idc.cli import main
    sys.exit(main())
"""

#: ``python -c IDC <idc args...>``: ``python -m idc`` with SIGINT as a terminal leaves it (a test run from a
#: background shell starts with SIGINT ignored, which idc keeps)
IDC = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
       "sys.argv = ['idc', *sys.argv[1:]]; runpy.run_module('idc', run_name='__main__')")
RL_ARGS = ["tracking.enabled=false", "profile=quick", "reward.social=false", "rl.bc_frames=0",
           "algo.eval_episodes=1", "env.t_max=4", "algo.checkpoint_every=1", "algo.stop_at_convergence=false"]
EXIT = {"SIGINT": 130, "SIGTERM": 143}
WORD = {"SIGINT": "interrupted", "SIGTERM": "terminated"}


def _env() -> dict:
    return {**os.environ, "MPLBACKEND": "Agg", "IDC_DATA_SOURCE": str(DATA_SOURCE)}


def _last_line(err: str, sig: str) -> str:
    assert "Traceback" not in err and "Exception ignored" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines and lines[-1].startswith(f"{WORD[sig]}: "), err
    assert sum(ln.startswith(("interrupted: ", "terminated: ")) for ln in lines) == 1, err
    return lines[-1]


def _leftovers(root: Path) -> list[str]:
    """Unfinished files: temp folders of units and temp files of atomic writes."""
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.name.startswith(".") or ".tmp" in p.name)


@pytest.mark.parametrize(("sig", "module", "entry", "command"), [
    ("SIGINT", "idc.stages.sim", "module", ["sim", "sim.episodes=500"]),
    ("SIGTERM", "idc.stages.rl", "script", ["rl", "train", "algo.max_iterations=200", *RL_ARGS]),
])
def test_a_signal_during_start_up_is_not_lost(tmp_path, sig, module, entry, command):
    cmd = [sys.executable, "-c", BOOT, sig, module, entry, *command, f"paths.root={tmp_path}",
           "tracking.enabled=false"]
    proc = subprocess.run(cmd, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == EXIT[sig], proc.stderr
    assert _last_line(proc.stderr, sig) == f"{WORD[sig]}: nothing was written"
    assert not (tmp_path / "outputs").exists() or not any((tmp_path / "outputs").rglob("*.*"))


def _start_and_signal(cmd: list[str], sig: str, ready) -> subprocess.CompletedProcess:
    """Start ``cmd``, send ``sig`` once ``ready()`` holds (polled; the run is mid-way then), wait for its end."""
    proc = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not ready() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, "the run ended before it could be signalled"
        proc.send_signal(getattr(signal, sig))
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def test_sigterm_mid_sim_is_one_line_and_writes_nothing_half(tmp_path):
    sim_root = tmp_path / "outputs" / "sim"
    cmd = [sys.executable, "-c", IDC, "sim", "sim.episodes=500", "sim.batch_size=1", f"paths.root={tmp_path}",
           "tracking.enabled=false"]
    proc = _start_and_signal(cmd, "SIGTERM", lambda: sim_root.is_dir() and any(sim_root.iterdir()))
    assert proc.returncode == 143, proc.stderr
    assert "left as it was" in _last_line(proc.stderr, "SIGTERM")
    assert not list(sim_root.iterdir())  # the unfinished unit is gone


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_mid_rl_keeps_the_checkpoint_and_the_run_resumes(tmp_path, monkeypatch, sig):
    monkeypatch.setenv("IDC_DATA_SOURCE", str(DATA_SOURCE))  # the config of the signalled process (_env)
    args = [f"paths.root={tmp_path}", *RL_ARGS]
    from idc.stages import rl as stage

    dest = stage.out_dir(load_config([*args, "algo.max_iterations=200"]))
    ckpt = dest / "checkpoint.pt"
    cmd = [sys.executable, "-c", IDC, "rl", "train", *args, "algo.max_iterations=200"]
    proc = _start_and_signal(cmd, sig, ckpt.is_file)
    assert proc.returncode == EXIT[sig], proc.stderr
    line = _last_line(proc.stderr, sig)
    m = re.fullmatch(rf"{WORD[sig]}: kept {re.escape(str(ckpt))} \(iteration (\d+); continue with --resume\)", line)
    assert m, line
    assert sorted(p.name for p in dest.iterdir()) == ["checkpoint.pt"] and not _leftovers(tmp_path)
    if sig == "SIGINT":
        return
    done = int(m.group(1)) + 1  # one iteration more than the checkpoint holds
    code, _, err = invoke_main("rl", "train", "--resume", *args, f"algo.max_iterations={done}")
    assert code == 0, err
    io.verify_unit(dest, need=["policy.pt", "metrics.json"])
    curves = (dest / "curves.csv").read_text().splitlines()
    iteration = curves[0].split(",").index("iteration")
    assert [int(float(r.split(",")[iteration])) for r in curves[1:]] == list(range(1, done + 1))
    assert not _leftovers(tmp_path)


#: a stage's process for :func:`test_idc_pipeline_passes_sigterm_on_to_the_stage_and_waits_for_it`: stops
#: like an idc command, after a clean-up that takes a while. It says ``ready`` once the pipeline waits for it
#: (the pipeline's ``Popen`` returned long before: the stage is an interpreter starting up)
STAGE = """
import sys, time
from idc import interrupts
interrupts.install()
print("ready", flush=True)
try:
    time.sleep(300)
except KeyboardInterrupt as exc:
    time.sleep(1)  # the checkpoint being written
    print(f"stage stopped by {exc}", flush=True)
    sys.exit(interrupts.exit_code(exc))
"""
PIPELINE = """
import sys
from idc import interrupts
from idc.stages.pipeline import run_stage
interrupts.install()
try:
    run_stage([sys.executable, "-c", sys.argv[1]], None)
except KeyboardInterrupt as exc:
    print("pipeline stopped", flush=True)
    sys.exit(interrupts.exit_code(exc))
"""


def test_idc_pipeline_passes_sigterm_on_to_the_stage_and_waits_for_it():
    proc = subprocess.Popen([sys.executable, "-c", PIPELINE, STAGE], cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGTERM)  # to the pipeline only, as `kill <pid>` does
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143
    assert out.split("\n")[:2] == ["stage stopped by SIGTERM", "pipeline stopped"]  # not killed (-9) mid-way
