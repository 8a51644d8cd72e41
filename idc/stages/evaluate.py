"""``idc eval``: paired seeded evaluation of every policy in every scene — Table 1 and Figs. 10–16.

Reads the learned policies named in ``eval.policy_paths`` (and needs nothing for the scripted baselines
``goal_pd`` and ``social_force``); runs ``eval.repeats`` episodes per (scene, policy) in parallel
(:mod:`idc.eval.parallel`), all policies on the same seeds; writes under ``outputs/eval/``:

* ``<scene>/episodes.csv`` (one row per episode: outcome, time to goal, path length, accelerations and jerk
  at 0.4 s and at the native step, distances and clearances, proxemic time fractions, energy, computation
  time per decision), ``<scene>/summary.csv``, ``<scene>/table.md``;
* ``<scene>/fig_trajectories.png``, ``fig_velocities.png``, ``fig_accelerations.png``, ``fig_distances.png``,
  ``fig_torques_<policy>.png`` (torque-driven policies), ``fig_closeups_<policy>.png``,
  ``anim_<policy>.gif``;
* top level: ``episodes.csv``, ``summary.csv``, ``table.md`` (Table 1 per scene with 95% CIs, the
  IDC-SRAN/ADM-RL peak-acceleration ratio, the paired completion comparison, every metric), ``paired.csv``
  (episode-by-episode completion against IDC-SRAN with exact McNemar p-values), ``metrics.json`` (for
  ``dvc metrics show``),
  ``fig_acc_bars.png`` (Fig. 13) and ``config.yaml``.

One MLflow run holds the summary as metrics (``eval/<scene>/<policy>/<metric>``) and the files as artifacts.
Everything is computed before anything is written, and the files are written as one unit (a temp folder with a
``manifest.json``, swapped in at the end: :func:`idc.io.stage_output`). A learned policy whose run folder holds
another run's files is refused before any episode (:func:`idc.io.verify_unit`).
"""

from __future__ import annotations

import time
from pathlib import Path

from idc import io
from idc.config import Config, to_yaml
from idc.errors import ConfigError
from idc.stages import StageResult, preflight


def out_dir(cfg: Config) -> Path:
    return Path(cfg.paths.outputs) / "eval"


def _validate(cfg: Config) -> None:
    e = cfg.eval
    if e.repeats < 1:
        raise ConfigError("eval.repeats must be >= 1")
    if e.batch_size < 1:
        raise ConfigError("eval.batch_size must be >= 1")
    if not e.scenes:
        raise ConfigError("eval.scenes is empty")
    if len(set(e.scenes)) != len(e.scenes):
        raise ConfigError(f"eval.scenes lists a scene twice: {e.scenes}")
    if not 0 <= e.figure_episode < e.repeats:
        raise ConfigError(f"eval.figure_episode={e.figure_episode} is not an episode index (repeats={e.repeats})")
    if e.dt_log <= 0 or e.gif_dt <= 0 or e.gif_fps < 1 or e.timing_period < 0:
        raise ConfigError("eval.dt_log and eval.gif_dt must be > 0, eval.gif_fps >= 1, eval.timing_period >= 0")


def run(cfg: Config) -> StageResult:
    from idc import tracking
    from idc.eval import parallel, policies, report, runner

    _validate(cfg)
    e = cfg.eval
    specs = policies.resolve_specs(cfg)  # every learned file checked before any work
    for s in specs:  # a policy.pt beside another run's files (a killed or mixed run folder) is refused
        if s.path:
            io.verify_unit(Path(s.path).parent, need=[Path(s.path).name])
    scene_cfgs = {s: runner.scene_config(cfg, s) for s in e.scenes}
    runner.check_learned(scene_cfgs, specs)  # a policy that does not fit its env fails here, not mid-run
    names = [s.name for s in specs]
    jobs = runner.plan_jobs(cfg, scene_cfgs, specs)
    final = out_dir(cfg)
    preflight(final, "eval")
    t0 = time.perf_counter()
    results = parallel.run_jobs(jobs, e.workers, label="eval", launcher=cfg.launcher)
    sim_wall = time.perf_counter() - t0
    rows = [r.row for res in results for r in res]
    traces: dict[tuple[str, str], dict[int, dict]] = {}
    for res in results:
        for r in res:
            if r.trace is not None:
                traces.setdefault((r.row["scene"], r.row["policy"]), {})[r.row["episode"]] = r.trace
    df = report.episodes_frame(rows, e.scenes, names)
    summary = report.summary_frame(df, e.scenes, names, seed=e.seed, n_boot=e.n_boot)
    ratio = report.peak_ratio(summary)
    paired = report.paired_outcomes(df, e.scenes, names)
    robots = {s.name: ("FMWR" if s.mode == "idc" else "point mass") for s in specs}
    visible = any(c.crowd.robot_visible for c in scene_cfgs.values())
    info = {"repeats": e.repeats, "crowd": e.crowd.value, "task": e.task.value, "robots": robots,
            "robot_visible": visible}

    unit = io.stage_output(final, "eval")  # tables, figures and GIFs go in together (commit below)
    dest = unit.path
    outputs: dict[str, Path] = {}
    for scene in e.scenes:
        d = dest / scene
        io.write_csv(d / "episodes.csv", df[df["scene"] == scene])
        sub = summary[summary["scene"] == scene]
        io.write_csv(d / "summary.csv", sub)
        scene_ratio = {scene: ratio[scene]} if ratio and scene in ratio else None
        io.write_text(d / "table.md", report.table_markdown(sub, info, scene_ratio,
                                                          paired[paired["scene"] == scene] if len(paired) else None))
    io.write_csv(dest / "episodes.csv", df)
    io.write_csv(dest / "summary.csv", summary)
    table = report.table_markdown(summary, info, ratio, paired)
    io.write_csv(dest / "paired.csv", paired)
    io.write_text(dest / "table.md", table)
    mj = report.metrics_json(summary, ratio)
    io.write_json(dest / "metrics.json", mj)
    io.write_text(dest / "config.yaml", to_yaml(cfg))
    outputs.update({"table": final / "table.md", "summary": final / "summary.csv",
                    "episodes": final / "episodes.csv", "metrics": final / "metrics.json"})

    t1 = time.perf_counter()
    if e.figures or e.gif:
        calls = _figure_calls(cfg, dest, summary, traces, names, specs)
        paths = parallel.run_calls(calls, e.workers, label="figures")
        outputs["figures"] = final
        n_fig = len(paths)
    else:
        n_fig = 0
    fig_wall = time.perf_counter() - t1
    unit.commit()
    dest = final

    flat = report.mlflow_metrics(summary, ratio)
    flat["eval/wall_time_s"] = sim_wall
    with tracking.start_run(cfg, "eval") as run_:
        run_.log_metrics(flat)
        run_.log_artifacts(dest)
    n_ep = len(df)
    msg = "\n".join([
        (f"idc eval: {n_ep} episodes ({e.repeats} per policy and scene; {', '.join(names)} in "
        f"{', '.join(e.scenes)}) in {sim_wall:.1f} s on {parallel.describe(cfg.launcher, e.workers, len(jobs))}, "
        f"{n_fig} figures in {fig_wall:.1f} s"),
        *_short_table(summary), f"results in {dest}"])
    headline = {k: v for k, v in flat.items() if k.endswith(("completion_rate", "collision_rate"))}
    return StageResult("eval", outputs, headline, msg)


def _short_table(summary) -> list[str]:
    lines = [(f"  {'scene':<9} {'policy':<13} {'completion':>10} {'collision':>10} {'time-out':>9} "
             f"{'ms/decision':>12} {'max|a| 0.4s':>12}")]
    for _, r in summary.iterrows():
        lines.append(f"  {r['scene']:<9} {r['policy']:<13} {r['completion_rate']:>10.2f} "
                     f"{r['collision_rate']:>10.2f} {r['timeout_rate']:>9.2f} {r['comp_time_ms_mean']:>12.3f} "
                     f"{r['acc_max_log_mean']:>12.2f}")
    return lines


def _figure_calls(cfg: Config, dest: Path, summary, traces, names, specs) -> list[tuple]:
    """(function, *args) for every figure and GIF, to render in parallel."""
    from idc.eval import figures
    from idc.eval.report import SCENE_LABELS

    e = cfg.eval
    calls: list[tuple] = []
    if e.figures:
        calls.append((figures.acceleration_bars, dest / "fig_acc_bars.png", summary, list(e.scenes),
                      SCENE_LABELS))
    modes = {s.name: s.mode for s in specs}
    for scene in e.scenes:
        d = dest / scene
        label = SCENE_LABELS.get(scene, scene)
        main = [traces[(scene, p)][e.figure_episode] for p in names]
        if e.figures:
            calls += [(figures.trajectories, d / "fig_trajectories.png", main, label),
                      (figures.velocities, d / "fig_velocities.png", main, label),
                      (figures.accelerations, d / "fig_accelerations.png", main, label, e.dt_log),
                      (figures.distances, d / "fig_distances.png", main, label)]
            for p, tr in zip(names, main):
                if modes[p] == "idc":
                    calls.append((figures.torques, d / f"fig_torques_{p}.png", tr, label))
                eps = sorted(traces[(scene, p)])[: max(1, e.closeups)]
                calls.append((figures.closeups, d / f"fig_closeups_{p}.png",
                              [traces[(scene, p)][k] for k in eps], label))
        if e.gif:
            for p, tr in zip(names, main):
                calls.append((figures.animation, d / f"anim_{p}.gif", tr, label, e.gif_dt, e.gif_fps))
    return calls
