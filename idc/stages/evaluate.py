"""``idc eval``: paired, fair, seeded evaluation of every policy in every condition and scene.

Conditions (:mod:`idc.eval.conditions`): ``reactive`` (social-force pedestrians who see the robot), ``blind``
(the same pedestrians ignoring it) and ``replay`` (recorded ETH/UCY people), e.g. ``--conditions
reactive,blind,replay``; ``--replay FILE`` replays any ETH/UCY file. Every episode is fair
(:mod:`idc.eval.fairness`). In the blind and replay cells an oracle that knows the crowd's future
(:mod:`idc.controllers.oracle`) bounds which episodes can be solved. Reads the learned policies named in
``eval.policy_paths`` (the scripted baselines ``goal_pd``, ``social_force``, ``orca``, ``orca_pm`` need
nothing); runs ``eval.repeats`` episodes per (cell, policy) in parallel (:mod:`idc.eval.parallel`), all
policies on the same episodes; writes under ``outputs/eval/``:

* ``<condition>/<scene>/episodes.csv`` (one row per episode: outcome, time to goal, path length,
  accelerations and jerk, distances and clearances, proxemic time fractions, energy, computation time per
  decision), ``summary.csv``, ``table.md``, and the figures ``fig_trajectories.png``, ``fig_velocities.png``,
  ``fig_accelerations.png``, ``fig_distances.png``, ``fig_torques_<policy>.png``,
  ``fig_closeups_<policy>.png``, ``anim_<policy>.gif``;
* top level: ``table.md`` (the one table: completion per policy × condition × scene with 95% CIs, the oracle
  row, completion as a fraction of the oracle's, the filtered-episode counts; the paired tests against the
  SF robot; Table 1 and every metric per cell), ``episodes.csv``, ``summary.csv``, ``paired.csv`` (exact
  McNemar against the SF robot), ``oracle.csv`` (per episode), ``fairness.csv`` (candidates filtered, by
  reason), ``metrics.json`` (for ``dvc metrics show``), ``fig_acc_bars.png`` (Fig. 13),
  ``fig_density.png`` (with ``eval.density``: completion against the number of pedestrians, 95% bands) and
  ``config.yaml``.

One MLflow run holds the summary as metrics (``eval/<condition>/<scene>/<policy>/<metric>``) and the files as
artifacts. Everything is computed before anything is written, and the files are written as one unit (a temp
folder with a ``manifest.json``, swapped in at the end: :func:`idc.io.stage_output`). A learned policy whose run
folder holds another run's files is refused before any episode (:func:`idc.io.verify_unit`).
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
    if e.fair_margin < 0 or e.fair_horizon < 0 or e.fair_attempts < 1 or e.timing_episodes < 0:
        raise ConfigError("eval.fair_margin and eval.fair_horizon must be >= 0, eval.fair_attempts >= 1, "
                          "eval.timing_episodes >= 0")
    if not (e.replay_min_length > 0 and e.replay_speed > 0):
        raise ConfigError("eval.replay_min_length and eval.replay_speed must be > 0")


def check(cfg: Config) -> None:
    """The checks :func:`run` makes of the config before any episode, short of loading the policies: a
    caller that evaluates later (``idc rl sweep sweep.eval=true``, after training) fails here first."""
    from idc.eval import conditions
    from idc.stages.sections import eval_sections

    _validate(cfg)
    conditions.check_overrides(cfg, eval_sections(cfg))


def run(cfg: Config, folder: Path | None = None) -> StageResult:
    """Evaluate, with one MLflow run open for the whole stage. ``folder``: the output folder instead of
    ``<paths.outputs>/eval`` (``idc rl sweep`` puts its evaluation inside its own output unit)."""
    from idc import tracking

    with tracking.start_run(cfg, "eval", system_metrics=True) as run_:
        return _run(cfg, run_, folder)


def _timing_columns(df) -> list[str]:
    from idc.io import is_timing

    return [c for c in df.columns if is_timing(c)]


def _write_frame(path: Path, df, keys: list[str]) -> None:
    """``path`` without its timing columns (computation time per decision: it differs between two runs of the
    same config), and those columns, with ``keys``, in ``timing_<name>`` beside it."""
    timing = _timing_columns(df)
    io.write_csv(path, df.drop(columns=timing))
    io.write_csv(path.with_name(f"timing_{path.name}"), df[[*keys, *timing]])


def _finite_or_none(x):
    import math

    return float(x) if isinstance(x, (int, float)) and math.isfinite(float(x)) else None


def headline_metrics(summary, learned: list[str], ratio: dict | None) -> dict:
    """What ``dvc metrics show`` prints for the evaluation, kept narrow: the completion rate of each learned
    policy per condition, pooled over the condition's scenes (``completion.<condition>.<policy>``), and the
    IDC-SRAN / ADM-RL peak-acceleration ratio per condition, averaged over its scenes
    (``peak_acc_ratio.<condition>``). Per scene, and everything else, is in metrics.json and summary.csv."""
    out: dict = {"completion": {}}
    sub = summary[summary["policy"].isin(learned) & ~summary["scene"].astype(str).str.contains("@")]  # no density
    for (cond, pol), g in sub.groupby(["condition", "policy"], sort=False):
        out["completion"].setdefault(cond, {})[pol] = _finite_or_none(
            float((g["completion_rate"] * g["n"]).sum() / g["n"].sum()))
    if ratio:
        per: dict[str, list[float]] = {}
        for key, v in ratio.items():
            if "@" in key:  # a density cell
                continue
            per.setdefault(key.split("/", 1)[0], []).append(v)
        out["peak_acc_ratio"] = {c: _finite_or_none(sum(v) / len(v)) for c, v in per.items()}
    return out


def _run(cfg: Config, run_, folder: Path | None = None) -> StageResult:
    import pandas as pd

    from idc import tracking
    from idc.eval import conditions, parallel, policies, runner
    from idc.report import tables
    from idc.stages.sections import eval_sections

    _validate(cfg)
    sections = eval_sections(cfg)  # the crowd and scene sections of every cell, composed here
    conditions.check_overrides(cfg, sections)
    e = cfg.eval
    specs = policies.resolve_specs(cfg)  # every learned file checked before any work
    models: dict[str, str] = {}  # policy -> the MLflow model of the run that trained it (this run's inputs)
    for spec in specs:  # a policy.pt beside another run's files (a killed or mixed run folder) is refused
        if spec.path:
            io.verify_unit(Path(spec.path).parent, need=[Path(spec.path).name])
            run_.set_tags(tracking.lineage_tags(f"idc.policy.{spec.name}", spec.path))  # lineage: file, hash, run
            if (model_id := run_.input_model(spec.path)) is not None:
                models[spec.name] = model_id
    if e.replay_file and "replay" in e.conditions:  # a bad --replay file: one line (file:line), no folder made
        conditions._read_file(e.replay_file, e.replay_dt)
    final = out_dir(cfg) if folder is None else Path(folder)
    preflight(final, "eval", cfg)
    t_plan = time.perf_counter()
    cells = conditions.plan_cells(cfg, sections)  # fair episodes of every (condition, scene)
    plan_wall = time.perf_counter() - t_plan
    runner.check_learned(cells, specs)  # a policy that does not fit its env fails here, not mid-run
    names = [s.name for s in specs]
    keys = [c.key for c in cells]
    jobs = runner.plan_jobs(cfg, cells, specs)
    t0 = time.perf_counter()
    results = parallel.run_jobs(jobs, e.workers, label="eval", launcher=cfg.launcher)
    sim_wall = time.perf_counter() - t0
    t_or = time.perf_counter()
    oracle_df = _run_oracle(cfg, cells) if e.oracle else None
    oracle_wall = time.perf_counter() - t_or
    rows = [r.row for res in results for r in res]
    traces: dict[tuple[str, str], dict[int, dict]] = {}
    for res in results:
        for r in res:
            if r.trace is not None:
                traces.setdefault((f"{r.row['condition']}/{r.row['scene']}", r.row["policy"]), {})[
                    r.row["episode"]] = r.trace
    df = tables.episodes_frame(rows, keys, names)
    summary = tables.summary_frame(df, keys, names, seed=e.seed, n_boot=e.n_boot)
    ratio = tables.peak_ratio(summary)
    paired = tables.paired_outcomes(df, keys, names)
    fair = pd.DataFrame([{"condition": c.condition, "scene": c.scene, **c.counts.as_dict()} for c in cells])
    oracle_sum = tables.oracle_summary(oracle_df) if oracle_df is not None and len(oracle_df) else None
    rel = tables.relative_to_oracle(df, oracle_df) if oracle_sum is not None else None
    results_md = tables.results_markdown(summary, keys, names, oracle_sum, rel, fair)
    if oracle_sum is not None:
        un = [f"* {r['condition']} · {r['scene']}: {r['n'] - r['solved']} of {r['n']}"
              + (f" (episodes {r['unsolved']})" if r["unsolved"] else "") for _, r in oracle_sum.iterrows()]
        results_md += ("\nEpisodes the oracle cannot solve (no plan within 1.5 m/s and the acceleration limit "
                       "found; the beam search is not complete, so this bounds the unsolvable ones from above):"
                       "\n\n" + "\n".join(un) + "\n")
    robots = {s.name: ("FMWR" if s.mode == "idc" else "point mass") for s in specs}
    info = {"repeats": e.repeats, "task": e.task.value, "robots": robots, "fair_horizon": e.fair_horizon,
            "clearance": conditions.clearance(cfg)}

    unit = io.stage_output(final, "eval")  # tables, figures and GIFs go in together (commit below)
    dest = unit.path
    outputs: dict[str, Path] = {}
    ep_keys, sum_keys = ["condition", "scene", "policy", "episode"], ["condition", "scene", "policy"]
    for c in cells:
        d = dest / c.condition / c.scene
        sel = (df["condition"] == c.condition) & (df["scene"] == c.scene)
        _write_frame(d / "episodes.csv", df[sel], ep_keys)
        sub = summary[(summary["condition"] == c.condition) & (summary["scene"] == c.scene)]
        _write_frame(d / "summary.csv", sub, sum_keys)
        psub = paired[(paired["condition"] == c.condition) & (paired["scene"] == c.scene)] if len(paired) else None
        io.write_text(d / "table.md", tables.table_markdown(
            sub, info, {c.key: ratio[c.key]} if ratio and c.key in ratio else None, psub))
    _write_frame(dest / "episodes.csv", df, ep_keys)
    _write_frame(dest / "summary.csv", summary, sum_keys)
    io.write_csv(dest / "paired.csv", paired)
    io.write_csv(dest / "fairness.csv", fair)
    if oracle_df is not None:
        io.write_csv(dest / "oracle.csv", oracle_df)
    table = tables.table_markdown(summary, info, ratio, paired, results_md)
    io.write_text(dest / "table.md", table)
    mj = tables.metrics_json(summary, ratio, oracle_sum)
    io.write_json(dest / "metrics.json", _without_timings(mj))
    io.write_json(dest / "headline.json", headline_metrics(summary, [s.name for s in specs if s.path], ratio))
    io.write_text(dest / "config.yaml", to_yaml(cfg))
    outputs.update({"table": final / "table.md", "summary": final / "summary.csv",
                    "episodes": final / "episodes.csv", "metrics": final / "metrics.json"})

    t1 = time.perf_counter()
    calls = _figure_calls(cfg, dest, summary, traces, names, specs, cells) if (e.figures or e.gif) else []
    if e.figures and e.density:
        from idc.report import figures

        calls.append((figures.density, dest / "fig_density.png", summary, e.density_scene, names))
    n_fig = len(parallel.run_calls(calls, e.workers, label="figures")) if calls else 0
    if calls:
        outputs["figures"] = final
    fig_wall = time.perf_counter() - t1
    unit.commit()
    dest = final

    flat = tables.mlflow_metrics(summary, ratio, oracle_sum)
    flat["eval/wall_time_s"] = sim_wall
    rest, per_policy = tracking.split_by_policy(flat, names)
    run_.log_metrics(rest)
    for name, m in per_policy.items():  # each policy's results linked to its model: its page shows them
        run_.log_metrics(m, model=models.get(name))
    tracking.write_run_record(dest, run_, "eval", timings={"simulation_s": sim_wall, "figures_s": fig_wall},
                              policies={s.name: tracking.lineage_tags("policy", s.path) for s in specs if s.path})
    run_.log_artifacts(dest)
    n_ep = len(df)
    msg = "\n".join([
        (f"idc eval: {n_ep} episodes ({e.repeats} per policy and cell; {', '.join(names)} in "
         f"{', '.join(keys)}) in {sim_wall:.1f} s on {parallel.describe(cfg.launcher, e.workers, len(jobs))}; "
         f"fair episodes planned in {plan_wall:.1f} s, oracle in {oracle_wall:.1f} s, {n_fig} figures in "
         f"{fig_wall:.1f} s"),
        *_short_table(summary, oracle_sum), f"results in {dest}"])
    headline = {k: v for k, v in flat.items() if k.endswith(("completion_rate", "collision_rate"))}
    return StageResult("eval", outputs, headline, msg)


def _without_timings(d):
    """A nested dict less its timing keys (:func:`idc.io.is_timing`)."""
    if isinstance(d, dict):
        return {k: _without_timings(v) for k, v in d.items() if not io.is_timing(k)}
    return d


def _run_oracle(cfg: Config, cells):
    """Oracle rows for every blind and replay cell, chunked like the episodes and run in parallel."""
    import pandas as pd

    from idc.eval import conditions, oracle, parallel

    e = cfg.eval
    calls, meta = [], []
    for c in cells:
        if c.condition not in conditions.OPEN_LOOP:
            continue
        n = len(c.seeds)
        for a in range(0, n, e.batch_size):
            ks = tuple(range(a, min(a + e.batch_size, n)))
            calls.append((oracle.solve_chunk, c.cfg, ks, tuple(c.seeds[k] for k in ks), c.replay_data(ks), c.box,
                          dict(e.oracle_params)))
            meta.append(c)
    if not calls:
        return None
    out = parallel.run_calls(calls, e.workers, label="oracle")
    rows = [{"condition": c.condition, "scene": c.scene, **r} for c, res in zip(meta, out) for r in res]
    return pd.DataFrame(rows)


def _short_table(summary, oracle_sum=None) -> list[str]:
    lines = [(f"  {'condition':<9} {'scene':<9} {'policy':<13} {'completion':>10} {'collision':>10} "
              f"{'time-out':>9} {'ms/decision':>12} {'max|a| 0.4s':>12}")]
    for _, r in summary.iterrows():
        lines.append(f"  {r['condition']:<9} {r['scene']:<9} {r['policy']:<13} {r['completion_rate']:>10.2f} "
                     f"{r['collision_rate']:>10.2f} {r['timeout_rate']:>9.2f} {r['comp_time_ms_mean']:>12.3f} "
                     f"{r['acc_max_log_mean']:>12.2f}")
    for _, r in (oracle_sum.iterrows() if oracle_sum is not None else []):
        lines.append(f"  {r['condition']:<9} {r['scene']:<9} {'oracle':<13} {r['completion_rate']:>10.2f}")
    return lines


def _figure_calls(cfg: Config, dest: Path, summary, traces, names, specs, cells) -> list[tuple]:
    """(function, *args) for every figure and GIF, to render in parallel."""
    from idc.report import figures
    from idc.report.tables import SCENE_LABELS

    e = cfg.eval
    calls: list[tuple] = []
    if e.figures:
        for cond in dict.fromkeys(c.condition for c in cells):
            sub = summary[(summary["condition"] == cond) & ~summary["scene"].str.contains("@")]
            if sub.empty:
                continue
            scenes = list(dict.fromkeys(sub["scene"]))
            path = dest / ("fig_acc_bars.png" if cond == cells[0].condition else f"fig_acc_bars_{cond}.png")
            calls.append((figures.acceleration_bars, path, sub, scenes, SCENE_LABELS))
    modes = {s.name: s.mode for s in specs}
    for c in cells:
        if c.n_pedestrians is not None and "@" in c.scene:
            continue  # density cells: their figure is fig_density.png
        d = dest / c.condition / c.scene
        label = f"{c.condition}, {SCENE_LABELS.get(c.scene, c.scene)}"
        main = [traces[(c.key, p)][e.figure_episode] for p in names]
        if e.figures:
            calls += [(figures.trajectories, d / "fig_trajectories.png", main, label),
                      (figures.velocities, d / "fig_velocities.png", main, label),
                      (figures.accelerations, d / "fig_accelerations.png", main, label, e.dt_log),
                      (figures.distances, d / "fig_distances.png", main, label)]
            for p, tr in zip(names, main):
                if modes[p] == "idc":
                    calls.append((figures.torques, d / f"fig_torques_{p}.png", tr, label))
                eps = sorted(traces[(c.key, p)])[: max(1, e.closeups)]
                calls.append((figures.closeups, d / f"fig_closeups_{p}.png",
                              [traces[(c.key, p)][k] for k in eps], label))
        if e.gif:
            for p, tr in zip(names, main):
                calls.append((figures.animation, d / f"anim_{p}.gif", tr, label, e.gif_dt, e.gif_fps))
    return calls
