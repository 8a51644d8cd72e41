"""``idc rl train``: train IDC-SRAN, its no-R_f ablation or the ADM-RL baseline (MODEL.md §9);
``idc rl compare RUN...``: overlay the curves of several runs.

Run name (``outputs/rl/<run name>/``), unless ``rl.run_name`` is set:
``<variant>-<scene>-<crowd>[-ppo][-<rl.tag>]`` with variant ``adm_rl`` for the point mass (``algo=adm``),
``idc_sran`` for the torque policy with R_f (``reward.force=true``) and ``idc`` without R_f; ``-ppo`` when
``algo.name=ppo``. E.g. ``idc_sran-eth-random_walk``, ``idc-eth-random_walk``, ``adm_rl-eth-random_walk``,
``idc_sran-eth-random_walk-ppo-fast``.

Outputs:

* ``policy.pt`` — :func:`idc.models.policy.save_policy` (actor, critic, optimiser, layout, mode, env
  settings, config, git commit); ``idc.models.policy.load_policy(path).act(obs)`` uses it;
* ``checkpoint.pt`` — the resume checkpoint (every ``algo.checkpoint_every`` iterations and at the end);
* ``curves.csv`` — one row per iteration: ``loss_policy``, ``loss_value``, ``entropy``, ``tar``,
  ``eval_completion``, ``eval_collision``, ``eval_timeout``, ``eval_peak_acc`` (NaN on iterations without an
  evaluation, see ``algo.eval_every``), ``fps`` (whole iteration incl. evaluation), ``train_fps``,
  ``collect_fps``, ``r_<term>`` (each weighted reward term's mean per step), training-episode rates;
* ``metrics.json``, ``config.yaml``, ``fig_losses.png`` (Fig. 8 style), ``fig_tar.png`` (Fig. 9 style);
* ``manifest.json`` — the files of this run (:func:`idc.io.stage_output`): they are written together at the
  end and swapped in at once; ``checkpoint.pt`` is updated in place during the run and carries over.

``--resume`` refuses a config that differs from the checkpoint's outside :data:`RESUME_MAY_CHANGE`, and input
files (the reward, ``rl.init_policy``, replayed tracks) whose SHA-256 differs from the checkpoint's record
(:mod:`idc.resume`).
"""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path

from idc import io
from idc.config import Config, added_at_default, changed_keys, to_dict, to_yaml
from idc.errors import IdcError
from idc.stages import StageResult, preflight

#: The config keys a resume (``--resume``) may change (docs/RESUME.md): the budget and the stopping rules, the
#: run's name, where results and runs are recorded, and the sections ``idc rl train`` does not read. Any other
#: difference from the config the checkpoint was made with is refused, naming the keys.
RESUME_MAY_CHANGE = ("rl.resume", "rl.run_name", "rl.tag", "algo.max_iterations", "algo.checkpoint_every",
                     "algo.stop_at_convergence", "rl.patience", "rl.target_completion", "profile_name",
                     "paths.*", "tracking.*", "launcher.*", "sim.episodes", "sim.batch_size", "eval.*", "irl.*",
                     "sweep.*")


def run_name(cfg: Config) -> str:
    if cfg.rl.run_name:
        return cfg.rl.run_name
    if cfg.robot.kind.value == "point_mass":
        variant = "adm_rl"
    else:
        variant = "idc_sran" if cfg.reward.force else "idc"
    parts = [variant, cfg.scene.name, cfg.crowd.kind.value]
    if cfg.algo.name.value == "ppo":
        parts.append("ppo")
    if cfg.rl.tag:
        parts.append(cfg.rl.tag)
    return "-".join(parts)


def out_dir(cfg: Config, name: str | None = None) -> Path:
    return Path(cfg.paths.outputs) / "rl" / (name or run_name(cfg))


def _clean(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _summary(tr, stop: str, wall: float) -> dict:
    """metrics.json's training figures. With ``algo.max_iterations=0`` (a warm start only) there are no
    iterations: the per-iteration figures are null and the warm start's evaluation (``warm_*``) says it all."""
    import pandas as pd

    df = pd.DataFrame(tr.curves)
    ev = df.dropna(subset=["tar"]) if "tar" in df else df
    last = ev.iloc[-1] if len(ev) else None
    tail = ev.tail(10)

    def col_mean(name):  # an empty frame (no iterations) has no columns
        return _clean(float(df[name].mean())) if name in df else None

    def col_last(name):
        return _clean(float(df[name].iloc[-1])) if name in df else None

    def at_last(name):
        return _clean(float(last[name])) if last is not None else None

    m = {
        "iterations": int(tr.iteration), "frames": int(tr.frames), "stop_reason": stop,
        "converged_iteration": tr.converged_at, "wall_time_s": wall,
        "fps_mean": col_mean("fps"), "train_fps_mean": col_mean("train_fps"),
        "collect_fps_mean": col_mean("collect_fps"),
        "final_tar": at_last("tar"), "final_completion": at_last("eval_completion"),
        "final_collision": at_last("eval_collision"), "final_timeout": at_last("eval_timeout"),
        "final_peak_acc": at_last("eval_peak_acc"),
        "best_completion": _clean(float(ev["eval_completion"].max())) if len(ev) else None,
        "tar_std_last10": _clean(float(tail["tar"].std())) if len(tail) > 1 else None,
        "final_loss_policy": col_last("loss_policy"),
        "final_loss_value": col_last("loss_value"),
    }
    return m


def _figures(dest: Path, curves: list[dict], label: str) -> dict[str, Path]:
    return {"fig_losses": losses_figure(dest / "fig_losses.png", {label: curves}),
            "fig_tar": tar_figure(dest / "fig_tar.png", {label: curves})}


def _two_panels(path: Path, runs: dict[str, list[dict]], panels, keep=None, ylims=(None, None),
                yscales=(None, None)) -> Path:
    """One line per run in each of two panels; ``panels`` = ((column, title), (column, title))."""
    from idc.io import save_figure
    from idc.report.plots import curve_marker
    from idc.report.plots import pyplot as _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, rows in runs.items():
        rows = [r for r in rows if keep is None or keep(r)]
        it = [r["iteration"] for r in rows]
        for ax, (col, _) in zip(axes, panels):
            # a short curve (one evaluation on the quick profile) shows its points: a lone point draws no line
            ax.plot(it, [r[col] for r in rows], lw=1.2, label=name, marker=curve_marker(len(it)), ms=4)
    for ax, (_, title), ylim, yscale in zip(axes, panels, ylims, yscales):
        ax.set_title(title)
        if ylim is not None:
            ax.set_ylim(*ylim)
        if yscale is not None:
            ax.set_yscale(yscale, linthresh=1.0)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def losses_figure(path: Path, runs: dict[str, list[dict]]) -> Path:
    """Fig. 8 style: policy loss and value loss per iteration (one line per run)."""
    return _two_panels(path, runs, (("loss_policy", "policy loss $L_\\pi$"), ("loss_value", "value loss $L_V$")),
                       yscales=(None, "symlog"))


def tar_figure(path: Path, runs: dict[str, list[dict]]) -> Path:
    """Fig. 9 style: total average reward (TAR) of the deterministic evaluation episodes per iteration."""
    return _two_panels(path, runs, (("tar", "TAR (mean return, mean action)"),
                                    ("eval_completion", "evaluation completion rate")),
                       keep=lambda r: r.get("tar") is not None and math.isfinite(float(r["tar"])),
                       ylims=(None, (-0.02, 1.02)))


def inputs(cfg) -> dict[str, Path | None]:
    """The input files ``idc rl train`` reads with ``cfg`` (``None``: not read): the learned reward, a
    warm-start policy (``rl.init_policy``), the tracks a ``zara_replay`` crowd replays."""
    from idc import resume
    from idc.stages import rl_setup

    learned = cfg.reward.social and cfg.rl.constant_social is None
    files: dict[str, Path | None] = {"reward": rl_setup.social_path(cfg) if learned else None,
                                     "init_policy": Path(cfg.rl.init_policy) if cfg.rl.init_policy else None}
    if cfg.crowd.kind.value == "zara_replay" and cfg.scene.data_scene:
        split = cfg.crowd.replay_split in ("train", "val")  # the split is drawn over every GOED scene
        files.update(resume.data_files(cfg, [cfg.scene.data_scene, *(cfg.goed.scenes if split else ())]))
    return files


def check_resume(ckpt: Path, cfg: Config) -> None:
    """Refuse to resume ``ckpt`` with a config that differs from the one it was made with, except in the keys
    of :data:`RESUME_MAY_CHANGE`, or with input files (:func:`inputs`) other than those it recorded; one
    :class:`idc.resume.ResumeRefusedError` line (a wrong-kind file is refused by
    :func:`idc.algos.rl.trainer.read_checkpoint`)."""
    from rich.console import Console

    from idc import resume
    from idc.algos.rl.trainer import read_checkpoint

    p = read_checkpoint(ckpt)
    if "config" not in p:  # a checkpoint of an idc that did not record it
        Console(stderr=True, emoji=False, highlight=False).print(
            f"rl: {ckpt} records no config (an older idc); resuming without checking it", markup=False)
        return
    saved, now = json.loads(p["config"]), to_dict(cfg)
    added = added_at_default(saved, now)
    if added:
        Console(stderr=True, emoji=False, highlight=False).print(
            f"rl: {ckpt} predates the config key(s) {', '.join(added)}; resuming with their defaults", markup=False,
            soft_wrap=True)
    diff = changed_keys(saved, now, RESUME_MAY_CHANGE)
    files = resume.changed_inputs(p["inputs"], resume.input_record(inputs(cfg))) \
        if "inputs" in p else []  # checkpoints before the input record: not checked
    resume.check(ckpt, config_changes=resume.describe_keys(diff, saved, now), input_changes=files,
                 may_change="the budget, the stopping rules and bookkeeping keys such as algo.max_iterations")


#: the config sections that determine a policy (the RL stages' params in dvc.yaml): what policy.pt records
POLICY_CONFIG_KEYS = ("seed", "rl", "algo", "reward", "env", "robot", "scene", "crowd")


def policy_config(cfg: Config) -> dict:
    """The part of the resolved config that determines the policy (:data:`POLICY_CONFIG_KEYS`): no paths,
    no evaluation or IRL keys, no profile name, and neither ``rl.resume`` nor ``algo.checkpoint_every`` (how a
    run was called, not what it computed: a resumed run's file is the uninterrupted run's), so that the same
    settings give the same file."""
    d = to_dict(cfg)
    out = {k: d[k] for k in POLICY_CONFIG_KEYS}
    out["rl"] = {k: v for k, v in out["rl"].items() if k != "resume"}
    out["algo"] = {k: v for k, v in out["algo"].items() if k != "checkpoint_every"}
    return out


def _write_curves(dest: Path, curves: list[dict]) -> None:
    """``curves.csv`` (what each iteration computed) and its sidecar ``timings.csv`` (frames/s, seconds)."""
    import pandas as pd

    df = pd.DataFrame(curves)
    timing_cols = [c for c in df.columns if io.is_timing(c)]
    io.write_csv(dest / "curves.csv", df.drop(columns=timing_cols))
    io.write_csv(dest / "timings.csv", df[[c for c in ("iteration", *timing_cols) if c in df]])


HEADLINE = ("iterations", "final_tar", "final_completion")


def _write_outputs(cfg: Config, tr, dest: Path, stop: str, wall: float,
                   name: str | None = None) -> tuple[dict, dict, dict]:
    """Write the run's files into ``dest`` (the unit's temp folder); ``name`` is the run's name (the final
    folder's name)."""
    name = name or dest.name
    _write_curves(dest, tr.curves)
    metrics = _summary(tr, stop, wall)
    if tr.bc_stats:
        metrics.update(tr.bc_stats)
    metrics.update({"run": name, "mode": tr.mode, "algo": cfg.algo.name.value,
                    "reward_force": cfg.reward.force, "reward_social": cfg.reward.social})
    tr.save_policy(dest / "policy.pt", config=policy_config(cfg), which="best" if cfg.rl.keep_best else "last")
    if cfg.rl.keep_best:
        tr.save_policy(dest / "last.pt", config=policy_config(cfg))
        if tr.best is not None:
            metrics.update({"selected_iteration": tr.best["iteration"],
                            "selected_eval_completion": tr.best["completion"], "selected_tar": tr.best["tar"]})
    content, timings = io.split_timings(metrics)  # the timings go to run.json
    io.write_json(dest / "metrics.json", content)
    io.write_json(dest / "headline.json", {k: content.get(k) for k in HEADLINE})
    io.write_text(dest / "config.yaml", to_yaml(cfg))
    outputs = {"policy": dest / "policy.pt", "curves": dest / "curves.csv", "metrics": dest / "metrics.json",
               "checkpoint": dest / "checkpoint.pt", **_figures(dest, tr.curves, name)}
    return metrics, timings, outputs


#: curve columns of the deterministic evaluation episodes (logged as rl/eval/<name without eval_>)
_EVAL_COLUMNS = ("tar", "eval_completion", "eval_collision", "eval_timeout", "eval_peak_acc")


def mlflow_curve_name(column: str) -> str:
    """MLflow name of a curves.csv column: ``rl/eval/…`` (evaluation), ``rl/time/…`` (speed), ``rl/train/…``."""
    if column in _EVAL_COLUMNS:
        return f"rl/eval/{column.removeprefix('eval_')}"
    return f"rl/time/{column}" if io.is_timing(column) else f"rl/train/{column}"


def mlflow_run_name(cfg: Config) -> str:
    """``rl-<variant>-<robot>-<algorithm>``, e.g. ``rl-adm_rl-point_mass-ppo`` (the folder names of the
    labelled-deviation recipe end in ``ppo-fast`` for all three variants; the run name says what ran)."""
    return f"rl-{variant(cfg)}-{cfg.robot.kind.value}-{cfg.algo.name.value}"


def variant(cfg: Config) -> str:
    """The policy variant, e.g. ``idc_sran``: the MLflow model is ``policy-<variant>``."""
    return cfg.rl.run_name or run_name(cfg).split("-")[0]


def run(cfg: Config) -> StageResult:
    """Train, with one MLflow run open for the whole stage (warm start included)."""
    from idc import tracking

    with tracking.start_run(cfg, "rl", run_name=mlflow_run_name(cfg), system_metrics=True) as mlrun:
        return _run(cfg, mlrun)


def _run(cfg: Config, mlrun) -> StageResult:
    import numpy as np
    from rich.markup import escape
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from idc import tracking
    from idc.algos.rl import trainer as rl
    from idc.models.policy import mean_net
    from idc.stages import rl_setup
    from idc.stages.sections import train_scenes

    dest = out_dir(cfg)
    scenes = train_scenes(cfg)
    ckpt = dest / "checkpoint.pt"
    if cfg.rl.resume and not ckpt.is_file():
        raise IdcError(f"{ckpt}: rl.resume=true but there is no checkpoint to resume from")
    if cfg.rl.resume:
        check_resume(ckpt, cfg)
    preflight(dest, "rl", cfg)
    social_fn = rl_setup.make_social_fn(cfg)
    if social_fn is not None and cfg.rl.constant_social is None:  # lineage: the reward file and its run
        mlrun.set_tags(tracking.lineage_tags("idc.reward", rl_setup.social_path(cfg)))
        mlrun.input_model(rl_setup.social_path(cfg))  # the reward model, as this run's input
    from idc import resume

    # in every checkpoint, for the resume check: the config and the input files' SHA-256
    record = {"config": json.dumps(to_dict(cfg)), "inputs": resume.input_record(inputs(cfg))}

    def checkpoint() -> None:
        tr.checkpoint(ckpt, extra=record)
        io.note_kept(f"{ckpt} (iteration {tr.iteration}; continue with --resume)")
    warm = rl_setup.imitates(cfg) and not cfg.rl.resume
    t_stage = time.perf_counter()
    with Progress(TextColumn("[bold]rl[/bold] warm start ({task.fields[teacher]} DAgger)"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} rounds"), TextColumn("{task.fields[stats]}"),
                  TimeElapsedColumn(), transient=True, disable=not warm) as progress:
        task = progress.add_task("bc", total=max(1, cfg.rl.bc_rounds), teacher=cfg.rl.bc_teacher, stats="")

        def bc_progress(rnd, rate, mse):
            progress.update(task, completed=rnd + 1, stats=f"rollout success {rate:4.0%}  action mse {mse:.4f}")

        tr = rl_setup.make_trainer(cfg, social_fn, bc_progress=bc_progress, warm_start=not cfg.rl.resume, scenes=scenes)
        if tr.bc_stats is not None:
            tr.evaluate_warm_start()
    if cfg.rl.resume:
        tr.load_checkpoint(ckpt)
    warm_seconds = time.perf_counter() - t_stage
    a = cfg.algo
    t_start = time.perf_counter()
    stop = None
    with Progress(TextColumn("[bold]rl[/bold] {task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} it"), TextColumn("{task.fields[stats]}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), transient=True) as progress:
        task = progress.add_task(escape(dest.name), total=a.max_iterations, completed=tr.iteration, stats="")
        stop = tr.should_stop()
        try:
            while stop is None:
                row = tr.iterate()
                if tr.iteration % max(1, a.checkpoint_every) == 0:
                    checkpoint()
                last_tar = next((r["tar"] for r in reversed(tr.curves) if math.isfinite(r["tar"])), float("nan"))
                last_c = next((r["eval_completion"] for r in reversed(tr.curves)
                               if math.isfinite(r["eval_completion"])), float("nan"))
                progress.update(task, completed=tr.iteration,
                                stats=f"{row['fps']:,.0f} frames/s  TAR {last_tar:8.2f}  success {last_c:4.0%}")
                mlrun.log_metrics({mlflow_curve_name(k): v for k, v in row.items()
                                   if isinstance(v, (int, float)) and math.isfinite(float(v)) and k != "iteration"},
                                  step=tr.iteration)
                stop = tr.should_stop()
        except rl.NonFiniteLossError:
            import pandas as pd

            # the diverged run's curves, beside (not in) the folder's last complete unit
            io.write_csv(dest / "curves-diverged.csv", pd.DataFrame(tr.curves))
            tr.close()
            raise
        finally:
            tr.close()
    checkpoint()
    wall = time.perf_counter() - t_start
    unit = io.stage_output(dest, "rl", keep=("checkpoint.pt",))  # the resume state carries over as is
    metrics, timings, files = _write_outputs(cfg, tr, unit.path, stop, wall, name=dest.name)
    unit.commit()
    outputs = {k: dest / p.relative_to(unit.path) for k, p in files.items()}
    # the model is the iterate policy.pt holds, logged at its iteration (MLflow links that step's metrics)
    actor, step = tr.nets.actor, int(metrics.get("selected_iteration", tr.iteration))
    if cfg.rl.keep_best and tr.best is not None:
        actor = copy.deepcopy(actor)
        actor.load_state_dict(tr.best["actor"])
    mlrun.log_model(mean_net(actor), f"policy-{variant(cfg)}", np.zeros((2, tr.layout.dim), np.float32),
                    kind="policy", step=step)
    mlrun.log_metrics({f"summary/rl/{k}": v for k, v in metrics.items()}, step=step, model="policy")
    tracking.write_run_record(dest, mlrun, "rl", policy_sha256=tracking.file_sha256(dest / "policy.pt"),
                              timings={**timings, "warm_start_s": warm_seconds})
    mlrun.log_artifacts(dest)
    fmt = lambda v, f: "n/a" if v is None else format(v, f)
    names = ("completion", "collision", "timeout", "peak_acc")
    if tr.iteration == 0 and "warm_tar" in metrics:  # a warm start only: its evaluation is the result
        label, ev = "warm-start", {"tar": metrics["warm_tar"], **{k: metrics[f"warm_eval_{k}"] for k in names}}
    else:
        label, ev = "final", {k: metrics[f"final_{k}"] for k in ("tar", *names)}
    msg = (f"idc rl train: {dest.name}: {tr.iteration} iterations, {tr.frames:,} frames in {wall:.1f} s "
           f"({fmt(metrics['fps_mean'], ',.0f')} frames/s), stopped: {stop}"
           f"{'' if tr.converged_at is None else f' (criterion met at iteration {tr.converged_at})'}\n"
           f"  {label} evaluation ({a.eval_episodes} episodes, mean action): TAR {fmt(ev['tar'], '.2f')}, "
           f"completion {fmt(ev['completion'], '.0%')}, collision {fmt(ev['collision'], '.0%')}, "
           f"time-out {fmt(ev['timeout'], '.0%')}, peak |a| {fmt(ev['peak_acc'], '.2f')} m/s²")
    return StageResult("rl", outputs, {f"rl/{k}": v for k, v in metrics.items()
                                       if isinstance(v, (int, float)) and not isinstance(v, bool)}, msg)


def compare(cfg: Config, runs: list[str]) -> StageResult:
    """Overlay the loss and TAR curves of ``runs`` (names under ``outputs/rl/`` or paths to run folders) in
    ``outputs/rl/compare-<run1>+<run2>.../``; print one line of final metrics per run."""
    import pandas as pd

    if not runs:
        raise IdcError("idc rl compare needs at least one run name")
    curves, lines, table = {}, [], []
    for r in runs:
        d = Path(r) if Path(r).is_dir() else out_dir(cfg, r)
        f = d / "curves.csv"
        if not f.is_file():
            raise IdcError(f"{f}: no such run (train it with `idc rl train`, or pass its folder)")
        try:
            df = pd.read_csv(f)
        except Exception as exc:  # noqa: BLE001 - pandas raises many types for a bad file
            raise IdcError(f"{f}: unreadable curves file ({' '.join(str(exc).split())[:200]})") from None
        need = {"iteration", "loss_policy", "loss_value", "tar", "eval_completion"}
        if not need <= set(df.columns):
            raise IdcError(f"{f}: not an idc rl curves file (missing {sorted(need - set(df.columns))})")
        curves[d.name] = df.to_dict("records")
        ev = df.dropna(subset=["tar"])
        crit = 0.5 * (df["loss_policy"].abs() + df["loss_value"])
        bar = crit.rolling(cfg.algo.convergence_window).mean()
        conv = df["iteration"][bar < cfg.algo.convergence_threshold]
        row = {"run": d.name, "iterations": int(df["iteration"].iloc[-1]),
               "converged_iteration": int(conv.iloc[0]) if len(conv) else None,
               "final_tar": float(ev["tar"].iloc[-1]) if len(ev) else None,
               "tar_std_last10": float(ev["tar"].tail(10).std()) if len(ev) > 1 else None,
               "final_completion": float(ev["eval_completion"].iloc[-1]) if len(ev) else None}
        table.append(row)
        lines.append(f"  {row['run']:<40} it {row['iterations']:>5}  converged@ {row['converged_iteration']!s:>5}  "
                     f"TAR {row['final_tar'] if row['final_tar'] is None else round(row['final_tar'], 2)!s:>8}  "
                     f"TAR std(last 10) {row['tar_std_last10'] if row['tar_std_last10'] is None else round(row['tar_std_last10'], 2)!s:>7}  "
                     f"completion {row['final_completion']!s:>5}")
    dest = Path(cfg.paths.outputs) / "rl" / ("compare-" + "+".join(curves))
    preflight(dest, "rl compare", cfg)
    unit = io.stage_output(dest, "rl_compare")
    losses_figure(unit.path / "fig_losses.png", curves)
    tar_figure(unit.path / "fig_tar.png", curves)
    io.write_csv(unit.path / "compare.csv", pd.DataFrame(table))
    unit.commit()
    outputs = {"fig_losses": dest / "fig_losses.png", "fig_tar": dest / "fig_tar.png", "table": dest / "compare.csv"}
    msg = "\n".join([f"idc rl compare: {len(curves)} run(s)", *lines])
    return StageResult("rl_compare", outputs, {}, msg)
