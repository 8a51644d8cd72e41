"""The ``idc`` command line: parse, compose the config, call one stage, print where results went.

Every command takes Hydra-style ``key=value`` overrides after its name, e.g.
``idc sim scene=corridor crowd=social_force seed=3``. Options such as ``--episodes 3`` are sugar for the
matching override (``sim.episodes=3``), so the saved config is the single truth.

Start-up is fast: no torch, torchrl or mlflow import happens before a command runs. Ctrl-C and SIGTERM are
handled from this module's first lines on (:mod:`idc.interrupts`), so one that arrives during the imports is
not lost.
"""

from __future__ import annotations

import os
import sys

from idc import interrupts

if os.path.basename(sys.argv[0] if sys.argv else "") == "idc":  # the console script, before its imports
    interrupts.install()

import errno
from typing import List, Optional

import typer
from rich.console import Console
from rich.markup import escape

from idc.errors import IdcError

app = typer.Typer(
    help="idc: integrated decision-control for social robot navigation (IDC-SRAN), as a staged pipeline.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
config_app = typer.Typer(help="Inspect the composed configuration.", no_args_is_help=True)
data_app = typer.Typer(help="Get the ETH/UCY trajectories (checksummed).", no_args_is_help=True)
goed_app = typer.Typer(help="Goal-oriented expert demonstrations (GOED) from ZARA.", no_args_is_help=True)
app.add_typer(config_app, name="config")
app.add_typer(data_app, name="data")
app.add_typer(goed_app, name="goed")
irl_app = typer.Typer(help="Learn the social reward R_theta (MaxEnt deep IRL / CIIRL) from GOED.",
                      no_args_is_help=True)
app.add_typer(irl_app, name="irl")
rl_app = typer.Typer(help="Train and compare navigation policies (A2C / PPO on torchrl).", no_args_is_help=True)
app.add_typer(rl_app, name="rl")

# emoji=False: a file name or message such as "crowds_zara01.txt:100: bad row" is printed as written, never as
# an emoji; messages are printed with markup=False (a "[...]" in them is text, not a style)
out = Console(soft_wrap=True, emoji=False)
err = Console(stderr=True, soft_wrap=True, emoji=False)

OVERRIDES = typer.Argument(None, help="Config overrides, key=value (e.g. scene=corridor reward.force=false).")


def _overrides(overrides: Optional[List[str]], **sugar) -> list[str]:
    ovs = list(overrides or [])
    for key, value in sugar.items():
        if value is not None:
            ovs.append(f"{key}={value}")
    return ovs


def _load(overrides: list[str]):
    from idc.config import load_config

    return load_config(overrides)


def _report(result) -> None:
    if result.message:
        out.print(result.message, markup=False, highlight=False)
    for name, path in result.outputs.items():
        out.print(f"  {name:<14} {path}", markup=False, highlight=False)


@config_app.command("show")
def config_show(
    overrides: Optional[List[str]] = OVERRIDES,
    groups: bool = typer.Option(False, "--groups", help="List the config groups and their choices instead."),
) -> None:
    """Print the composed, resolved config (YAML)."""
    from idc.config import config_groups, group_choices, to_yaml

    if groups:
        for g in config_groups():
            out.print(f"{g}: {', '.join(group_choices(g))}")
        return
    print(to_yaml(_load(_overrides(overrides))), end="")


@app.command()
def sim(
    overrides: Optional[List[str]] = OVERRIDES,
    episodes: Optional[int] = typer.Option(None, help="Number of seeded episodes (sim.episodes)."),
    controller: Optional[str] = typer.Option(None, help="goal_pd | random | zero (sim.controller)."),
) -> None:
    """Run seeded episodes with a scripted controller; write a trajectory plot, curves and a CSV."""
    cfg = _load(_overrides(overrides, **{"sim.episodes": episodes, "sim.controller": controller}))
    from idc.stages import sim as stage

    _report(stage.run(cfg))


@data_app.command("fetch")
def data_fetch(
    overrides: Optional[List[str]] = OVERRIDES,
    source: Optional[str] = typer.Option(None, help="Local directory or http(s) URL base (data.source)."),
) -> None:
    """Copy or download the ETH/UCY files into data/raw/eth_ucy/, verified against committed checksums."""
    cfg = _load(_overrides(overrides, **{"data.source": source}))
    from idc.stages import fetch as stage

    _report(stage.run(cfg))


@goed_app.command("build")
def goed_build(overrides: Optional[List[str]] = OVERRIDES) -> None:
    """Build data/goed/goed.parquet (24-D social features + expert actions) from the fetched ZARA tracks."""
    cfg = _load(_overrides(overrides))
    from idc.stages import goed as stage

    _report(stage.run(cfg))


@irl_app.command("train")
def irl_train(
    overrides: Optional[List[str]] = OVERRIDES,
    rounds: Optional[int] = typer.Option(None, help="IRL rounds (irl.rounds)."),
    resume: Optional[bool] = typer.Option(None, "--resume/--no-resume",
                                          help="Continue from outputs/irl/<scene>/checkpoint.pt (irl.resume)."),
) -> None:
    """Learn R_theta: outputs/irl/<scene>/reward.pt, curves.csv, metrics.json, fig_reward_loss.png."""
    cfg = _load(_overrides(overrides, **{"irl.rounds": rounds,
                                         "irl.resume": None if resume is None else str(resume).lower()}))
    from idc.stages import irl as stage

    _report(stage.run(cfg))


@irl_app.command("score")
def irl_score(
    path: str = typer.Argument(..., help="ETH/UCY trajectory file: 4 columns (frame, ped, x, y) or the 8 of "
                                         "obsmat.txt (frame, ped, x, z, y, vx, vz, vy)."),
    overrides: Optional[List[str]] = OVERRIDES,
    reward: Optional[str] = typer.Option(None, help="Reward checkpoint (irl.reward_path), or 'shipped' for "
                                                    "models/irl/<scene>/reward.pt; default "
                                                    "outputs/irl/<scene>/reward.pt, else the shipped one."),
    dt: Optional[float] = typer.Option(None, help="Seconds per frame step (irl.score_dt; default: data.dt of "
                                                  "the scene named in the path)."),
) -> None:
    """Paired AUC of a saved reward on a trajectory file (real next step vs its rotations / speed changes),
    beside the two no-learning heuristics and the margin over the better one."""
    cfg = _load(_overrides(overrides, **{"irl.reward_path": reward, "irl.score_dt": dt}))
    from idc.stages import irl as stage

    _report(stage.score(cfg, path))


@rl_app.command("train")
def rl_train(
    overrides: Optional[List[str]] = OVERRIDES,
    resume: bool = typer.Option(False, "--resume", help="Continue the stopped run from its checkpoint (rl.resume)."),
) -> None:
    """Train IDC-SRAN (default), the no-R_f ablation (reward.force=false), ADM-RL (algo=adm) or PPO (algo=ppo);
    writes outputs/rl/<run name>/ (policy.pt, curves.csv, metrics.json, Fig. 8/9 plots)."""
    cfg = _load(_overrides(overrides, **{"rl.resume": "true" if resume else None}))
    from idc.stages import rl as stage

    _report(stage.run(cfg))


@rl_app.command("sweep")
def rl_sweep(
    overrides: Optional[List[str]] = OVERRIDES,
    seeds: Optional[str] = typer.Option(None, help="Comma-separated seeds, e.g. 0,1,2,3 (sweep.seeds)."),
) -> None:
    """Train one run per seed (`seeds=[0,1,2,3]`) and arm (sweep.arms, e.g. sweep=rf_ablation), launcher=local:
    one after the other, launcher=ray: in parallel; runs in outputs/rl/<name>[-<arm>]-s<seed>/; rliable IQMs,
    Figs. 8-9 and (sweep.eval=true) a paired evaluation in outputs/rl/sweep-<name>/."""
    ovs = [f"sweep.{o}" if o.startswith("seeds=") else o for o in (overrides or [])]  # seeds= is sugar
    if seeds is not None:
        ovs.append("sweep.seeds=[" + ",".join(v.strip() for v in seeds.split(",") if v.strip()) + "]")
    cfg = _load(ovs)
    from idc.stages import sweep as stage

    _report(stage.run(cfg, ovs))  # the arms' configs are composed from the same overrides


@rl_app.command("compare")
def rl_compare(
    args: List[str] = typer.Argument(..., help="RUN names under outputs/rl/ (or run folders), then key=value."),
) -> None:
    """Overlay the loss and TAR curves of several runs (e.g. with and without R_f)."""
    runs = [a for a in args if "=" not in a]
    cfg = _load([a for a in args if "=" in a])
    from idc.stages import rl as stage

    _report(stage.compare(cfg, runs))


@app.command("eval")
def eval_(
    overrides: Optional[List[str]] = OVERRIDES,
    repeats: Optional[int] = typer.Option(None, help="Seeded episodes per policy and scene (eval.repeats)."),
    policies: Optional[str] = typer.Option(
        None, help="Comma-separated subset, e.g. goal_pd,social_force (eval.policies)."),
    scenes: Optional[str] = typer.Option(None, help="Comma-separated scenes, e.g. eth,corridor (eval.scenes)."),
    workers: Optional[int] = typer.Option(None, help="Worker processes, 0 = all cores (eval.workers)."),
    conditions: Optional[str] = typer.Option(
        None, help="Comma-separated conditions: reactive, blind, replay (eval.conditions)."),
    replay: Optional[str] = typer.Option(
        None, "--replay", help="An ETH/UCY trajectory file (4 or 8 columns) as the replay scene (eval.replay_file; "
                               "adds the replay condition)."),
    replay_dt: Optional[float] = typer.Option(
        None, "--replay-dt", help="Seconds per frame step of the --replay file (eval.replay_dt; default: known "
                                  "from the file name, e.g. eth 0.667)."),
    density: Optional[str] = typer.Option(
        None, help="Density stress test: comma-separated pedestrian counts, e.g. 5,10,15,25 (eval.density)."),
) -> None:
    """Evaluate policies on paired, fair, seeded episodes per condition and scene: the completion table with
    95% CIs, the oracle bound, paired tests, every metric, Figs. 10-16, GIFs."""

    def as_list(value: Optional[str]) -> Optional[str]:
        if value is None:
            return None
        return "[" + ",".join(v.strip() for v in value.split(",") if v.strip()) + "]"

    conds = as_list(conditions)
    if replay is not None and conditions is None:
        conds = "[replay]"
    if replay is not None and "replay" not in (conds or ""):
        from idc.errors import ConfigError

        raise ConfigError(f"--replay {replay} cannot take effect: --conditions {conditions} lacks replay")
    path = None if replay is None else "'" + replay.replace("'", "\\'") + "'"
    cfg = _load(_overrides(overrides, **{"eval.repeats": repeats, "eval.policies": as_list(policies),
                                         "eval.scenes": as_list(scenes), "eval.workers": workers,
                                         "eval.conditions": conds, "eval.replay_file": path,
                                         "eval.replay_dt": replay_dt, "eval.density": as_list(density)}))
    from idc.eval.conditions import check_command_line

    check_command_line(overrides, cfg)
    from idc.stages import evaluate as stage

    _report(stage.run(cfg))


@app.command()
def pipeline(overrides: Optional[List[str]] = OVERRIDES) -> None:
    """Run every stage (fetch, goed, irl, the 3 rl variants, eval) under one MLflow parent run, e.g.
    `idc pipeline profile=quick`; overrides go to every stage. `dvc repro` runs the same, skipping what is
    up to date (docs/PIPELINE.md)."""
    ovs = _overrides(overrides)
    cfg = _load(ovs)
    from idc.stages import pipeline as stage

    _report(stage.run(cfg, ovs))


#: OSError numbers that are the user's environment, not a bug: one line, exit 1
_ENV_ERRNOS = {errno.ENOSPC, errno.EACCES, errno.EPERM, errno.EROFS, errno.EDQUOT, errno.ENOENT, errno.EIO}


def _interrupted(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM (:class:`idc.interrupts.Interrupted`) in ``exc``'s chain, if any (typer turns a
    KeyboardInterrupt into a silent exit 130)."""
    seen = 0
    while exc is not None and seen < 10:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return None


def _interrupt_line() -> str:
    """One line saying what Ctrl-C or SIGTERM kept: the last checkpoint a stage wrote, the output folders
    left as they were (this run's unfinished files removed)."""
    from idc import io

    kept, untouched = io.kept(), io.discard_pending()
    parts = [f"kept {kept}"] if kept else []
    parts += [f"{d} left as it was" for d in untouched]
    what = "terminated" if interrupts.exit_code() == 143 else "interrupted"
    return f"{what}: " + ("; ".join(parts) if parts else "nothing was written")


def _stop(exc: BaseException) -> None:
    """The end of an interrupted command: the one line, exit 130 (SIGINT) or 143 (SIGTERM)."""
    interrupts.seen()
    err.print(_interrupt_line(), markup=False, highlight=False)
    sys.exit(interrupts.exit_code(exc))


def main() -> None:
    """Console entry point: user errors become one line on stderr and a non-zero exit, no traceback; Ctrl-C
    and SIGTERM one line and exit 130 / 143 (:mod:`idc.interrupts`)."""
    here = interrupts.install()  # a no-op in the console script; in-process callers get theirs back below
    try:
        _main()
    finally:
        if here:
            interrupts.restore()


def _main() -> None:
    import rich

    rich.reconfigure(emoji=False)  # the progress bars' console
    try:
        app(standalone_mode=True)
    except IdcError as exc:
        _discard()
        err.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt as exc:
        _stop(exc)
    except SystemExit as exc:
        if exc.code == 130 and _interrupted(exc):
            _stop(_interrupted(exc))
        raise
    except OSError as exc:
        if exc.errno not in _ENV_ERRNOS:
            raise
        _discard()
        where = f"{exc.filename}: " if exc.filename else ""
        err.print(f"[red]error:[/red] {escape(where + (exc.strerror or str(exc)))}", highlight=False)
        sys.exit(1)
    except Exception as exc:
        # Ctrl-C inside an extension module's import (matplotlib's ft2font on a stage's first figure) comes out
        # as "ImportError: initialization failed" raised from the KeyboardInterrupt
        if not _interrupted(exc):
            raise
        _stop(_interrupted(exc))


def _discard() -> None:
    from idc import io

    io.discard_pending()


if __name__ == "__main__":
    main()
