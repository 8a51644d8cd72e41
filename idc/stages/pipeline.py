"""``idc pipeline``: the whole pipeline in one command, grouped under one MLflow parent run.

Runs the stages of ``dvc.yaml`` in its order, each as its own ``idc`` process (exactly the command DVC runs,
so the two ways of running the pipeline give the same files): fetch, GOED, IRL, the three RL variants
(IDC-SRAN, the no-R_f "IDC" ablation, ADM-RL; the labelled-deviation recipe ``algo=ppo_fast`` /
``algo=adm_fast`` whose runs ``idc eval`` reads) and evaluation. The user's overrides (e.g. ``profile=quick``,
``paths.root=...``, ``seed=3``) are passed to every stage.

MLflow: one parent run ``pipeline-<profile>-<config hash>-<time>`` holds the flattened resolved config as params, the seconds of
every stage as metrics (``pipeline/seconds/<stage>``, ``rl.idc`` for ``rl@idc``) and the evaluation table
as an artifact; each stage's own run is nested under it (``IDC_PARENT_RUN_ID``, read by
:func:`idc.tracking.start_run`) and tagged with its DVC stage name (``IDC_PIPELINE_STAGE``, the same name
DVC passes as ``DVC_STAGE`` under ``dvc repro``).
The parent ends FINISHED when every stage succeeded, FAILED otherwise. Unlike ``dvc repro``, this command
does not skip stages whose inputs did not change: it always runs all of them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from idc.config import Config
from idc.errors import IdcError
from idc.stages import StageResult


@dataclass(frozen=True)
class PipelineStage:
    name: str  # the DVC stage address (dvc.yaml), e.g. "rl@idc_sran"
    args: tuple[str, ...]  # the idc command and its stage-specific overrides
    profiled: bool = True  # takes the profile (fetch and goed do not: no profile changes them)


#: The stages of dvc.yaml, in order (tests/test_dvc_pipeline.py checks that both lists agree).
STAGES: tuple[PipelineStage, ...] = (
    PipelineStage("fetch", ("data", "fetch"), profiled=False),
    PipelineStage("goed", ("goed", "build"), profiled=False),
    PipelineStage("irl", ("irl", "train", "scene=eth")),
    PipelineStage("rl@idc_sran", ("rl", "train", "algo=ppo_fast", "reward.force=true")),
    PipelineStage("rl@idc", ("rl", "train", "algo=ppo_fast", "reward.force=false")),
    PipelineStage("rl@adm_rl", ("rl", "train", "algo=adm_fast", "reward.force=true")),
    PipelineStage("eval", ("eval",)),
)


class PipelineError(IdcError):
    """A stage of the pipeline exited with an error (its own message is printed above)."""


def split_profile(overrides: list[str]) -> tuple[str, list[str]]:
    """``(profile, the other overrides)``: the last ``profile=`` among ``overrides`` (``default`` if none, as in
    conf/config.yaml). It is taken out because Hydra refuses two values for one group."""
    profile, rest = "default", []
    for o in overrides:
        if o.split("=", 1)[0].lstrip("+~") == "profile" and "=" in o:
            profile = o.split("=", 1)[1]
        else:
            rest.append(o)
    return profile, rest


def stage_command(stage: PipelineStage, profile: str, overrides: list[str]) -> list[str]:
    """The ``idc`` arguments of one stage: what dvc.yaml runs (with ``profile=<profile>`` for profiled
    stages), then ``overrides`` (no ``profile=`` among them, see :func:`split_profile`)."""
    return [*stage.args, *([f"profile={profile}"] if stage.profiled else []), *overrides]


def _metric(stage_name: str) -> str:
    """MLflow metric name of a stage's seconds (MLflow refuses '@': ``rl@idc`` -> ``pipeline/seconds/rl.idc``)."""
    return f"pipeline/seconds/{stage_name.replace('@', '.')}"


def _child_env(parent_run_id: str | None, stage: PipelineStage, profile: str = "default") -> dict[str, str]:
    import idc

    env = dict(os.environ)
    # The children import the same idc as this process (a source checkout), whatever the working directory
    # holds; an installed idc is found the same way by the same interpreter anyway.
    pkg_root = Path(idc.__file__).resolve().parent.parent
    if (pkg_root / "pyproject.toml").is_file():
        env["PYTHONPATH"] = os.pathsep.join([str(pkg_root), *filter(None, [env.get("PYTHONPATH")])])
    env["IDC_PIPELINE_STAGE"] = stage.name
    env["IDC_PIPELINE_PROFILE"] = profile  # the idc.profile tag of every stage, fetch and goed included
    env.pop("DVC_STAGE", None)  # not run by DVC, even when `idc pipeline` itself is a DVC command
    if parent_run_id:
        env["IDC_PARENT_RUN_ID"] = parent_run_id
    else:
        env.pop("IDC_PARENT_RUN_ID", None)
    return env


def _where(cfg: Config, run) -> list[str]:
    from idc import tracking

    out = Path(cfg.paths.outputs)
    lines = [f"results   {out / 'eval' / 'table.md'} (Table 1), {out / 'eval' / 'summary.csv'}",
             (f"figures   {out / 'eval'}/<scene>/fig_*.png, {out / 'rl'}/<run>/fig_*.png, "
              f"{out / 'irl'}/<scene>/fig_reward_loss.png")]
    if run.active and run.run_id:
        uri = tracking.tracking_uri(cfg)
        if uri.startswith("sqlite:"):
            lines.append(f"MLflow    parent run {run.run_id}; browse: mlflow ui --backend-store-uri {uri}, then "
                         f"http://127.0.0.1:5000/{tracking.runs_page(run.experiment_id)}")
        else:
            lines.append(f"MLflow    {uri.rstrip('/')}/#/experiments/{run.experiment_id}/runs/{run.run_id}"
                         f"?{tracking.ML_WORKFLOW}")
    elif not cfg.tracking.enabled:
        lines.append("MLflow    off (tracking.enabled=false)")
    return lines


def run_stage(cmd: list[str], env: dict[str, str] | None) -> int:
    """Run a stage's process; its exit code. On Ctrl-C or SIGTERM the signal is passed on to it (a terminal's
    Ctrl-C has reached it already; it ignores the repeat) and it is waited for, so that it keeps its checkpoint
    and prints its line (``subprocess.call`` would kill it)."""
    child = None
    try:
        child = subprocess.Popen(cmd, env=env)
        return child.wait()
    except KeyboardInterrupt as exc:
        import signal

        if child is not None and child.poll() is None:
            child.send_signal(getattr(exc, "signum", signal.SIGINT))
            child.wait()
        raise


def run(cfg: Config, overrides: list[str]) -> StageResult:
    """Run every stage of :data:`STAGES` with ``overrides``; stop at the first failing stage."""
    from rich.console import Console
    from rich.markup import escape

    from idc import tracking

    profile, rest = split_profile(overrides)
    console = Console(stderr=True, highlight=False, emoji=False)
    seconds: dict[str, float] = {}
    t_all = time.perf_counter()
    with tracking.start_run(cfg, "pipeline") as parent:
        for i, stage in enumerate(STAGES, 1):
            args = stage_command(stage, profile, rest)
            console.rule(f"[bold]\\[{i}/{len(STAGES)}] {stage.name}[/bold]: {escape('idc ' + ' '.join(args))}",
                         align="left")
            t0 = time.perf_counter()
            code = run_stage([sys.executable, "-m", "idc", *args],
                             _child_env(parent.run_id if parent.active else None, stage, profile))
            seconds[stage.name] = time.perf_counter() - t0
            tracking.end_child_runs_at(parent, stage.name, int(time.time() * 1000))
            parent.log_metrics({_metric(stage.name): seconds[stage.name]}, step=i)
            if code != 0:
                console.print(f"[red]x {stage.name} failed (exit {code}) after {seconds[stage.name]:.1f} s")
                raise PipelineError(f"stage {stage.name} failed (exit {code}): `idc {' '.join(args)}`; "
                                    f"its error is above")
            console.print(f"[green]ok[/green] {stage.name} in {seconds[stage.name]:.1f} s")
        total = time.perf_counter() - t_all
        parent.log_metrics({"pipeline/seconds/total": total})
        eval_dir = Path(cfg.paths.outputs) / "eval"
        for name in ("table.md", "metrics.json"):
            parent.log_artifact(eval_dir / name)
        where = _where(cfg, parent)
    msg = "\n".join([f"idc pipeline: {len(STAGES)} stages (profile {profile}) in {total:.0f} s", *where])
    return StageResult("pipeline", {"table": eval_dir / "table.md", "outputs": Path(cfg.paths.outputs)},
                       {_metric(k): v for k, v in seconds.items()}, msg)
