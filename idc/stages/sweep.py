"""``idc rl sweep``: one ``idc rl train`` run per (arm, seed) on the configured launcher, then rliable
aggregates over the seeds of each arm, Figs. 8-9 with 95 % bands and, with ``sweep.eval=true``, one paired
evaluation of every run's policy.

Arms (``sweep.arms``, e.g. ``sweep=rf_ablation``: ``reward.force`` on and off): a list of ``{name, overrides}``.
Each arm's config is composed (:func:`idc.config.load_config`, so validation and group choices apply) from the
command's overrides followed by the arm's own, which replace a command-line override of the same key; a bad one
is a one-line error before anything runs. Without arms (``null``) the one arm is the composed config, named
``default``.

Each run is exactly the single run :func:`idc.stages.rl.run` makes for its arm's config with ``seed`` set and
``rl.run_name = <name>-s<seed>`` (no arms) or ``<name>-<arm>-s<seed>`` (``<name>``: ``sweep.name``, default the
config's own run name, e.g. ``idc_sran-eth-random_walk``), so its ``outputs/rl/<run name>/`` is what
``idc rl train <arm overrides> seed=<seed> rl.run_name=<run name>`` writes, bit for bit (curves, policy
weights), wherever it ran:

* ``launcher=local``: the runs one after the other in this process;
* ``launcher=ray``: the runs as parallel Ray tasks (:mod:`idc.launch.ray_backend`), one CPU each, paths made
  absolute first. Every task sends its run folder back (a few hundred kB), and this process writes any file
  it does not already see with the same bytes, so the outputs land here whether or not the cluster shares a
  filesystem with the driver.

Outputs in ``outputs/rl/sweep-<name>/``, written as one unit (:mod:`idc.stages.sweep_report` computes them):

* ``summary.csv``: one row per run: arm, seed, run, iterations, frames, stop reason, final and best
  completion, final TAR, collision and time-out rates of the last evaluation (MODEL.md §9), the run's training
  wall time and the task's wall time including set-up [s], the host it ran on;
* ``metrics.json``: per arm (``arms.<arm>``) the mean and standard deviation over seeds, and the IQM with its
  95 % stratified-bootstrap CI (rliable, ``sweep.bootstrap_reps`` resamples seeded with
  ``sweep.bootstrap_seed``: the same numbers run to run) of the final completion, best completion and final
  TAR; the sweep's wall time (training and evaluation), the training wall time and the sum of the run times;
* ``fig8_reward.png`` (TAR) and ``fig9_completion.png`` (evaluation completion) against frames: per arm the
  IQM over seeds at every evaluated frame count with its 95 % CI band; ``curves_iqm.csv`` holds the numbers
  (arm, frames, metric, iqm, lo, hi). Seeds that stopped at different iterations are aligned on their
  common prefix, which the title says;
* with ``sweep.eval=true``: ``eval/`` (:func:`idc.stages.evaluate.run` once, with ``eval.policy_paths`` =
  {``<arm>-s<seed>``: that run's policy.pt} and ``eval.policies`` = those names, so every policy faces the
  same paired seeded episodes; its own files, as ``idc eval`` writes them), and ``paired.md`` /
  ``paired.csv``: per cell and arm the completion IQM over seeds with its CI and, with two arms, the exact
  McNemar p of their episodes paired by (seed index, episode). The eval config is checked before training;
* ``config.yaml``.

One MLflow run ``sweep-<name>`` holds the aggregate metrics (``sweep/<arm>/<key>``); every run is its own MLflow
run as usual, and so is the evaluation. On Ray the sweep's run is opened before the tasks start (so the store
exists before parallel workers would race to create it, a real failure with the SQLite store) and the runs and
the evaluation nest under it; the workers get the driver's tracking URI in ``tracking.uri``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from idc import io
from idc.config import Config, to_yaml
from idc.errors import ConfigError, IdcError
from idc.stages import StageResult, preflight
from idc.stages import sweep_report as report

PARENT_VAR = "IDC_PARENT_RUN_ID"  # read by idc.tracking.start_run
COLUMNS = ("arm", "seed", "run", "iterations", "frames", "stop_reason", "final_completion", "best_completion",
           "final_tar", "final_collision", "final_timeout", "converged_iteration", "wall_time_s",
           "task_wall_s", "host")
DEFAULT_ARM = "default"  # the one arm of a sweep without sweep.arms: the composed config
#: what the sweep itself sets for every run: an arm may not override it
SWEEP_OWNS = ("seed", "rl.run_name", "sweep", "paths", "launcher", "tracking")


def sweep_name(cfg: Config) -> str:
    from idc.stages import rl as rl_stage

    return cfg.sweep.name or rl_stage.run_name(cfg)


def out_dir(cfg: Config) -> Path:
    return Path(cfg.paths.outputs) / "rl" / f"sweep-{sweep_name(cfg)}"


def _override_key(ov: str) -> str:
    return ov.split("=", 1)[0].lstrip("+~")


def _check_seeds(cfg: Config) -> list[int]:
    seeds = [int(s) for s in cfg.sweep.seeds]
    if not seeds:
        raise ConfigError("sweep.seeds is empty (e.g. sweep.seeds=[0,1,2,3])")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"sweep.seeds lists a seed twice: {seeds}")
    return seeds


def arm_configs(cfg: Config, overrides: list[str] | None = None) -> dict[str, Config]:
    """{arm name: its config}. Without ``sweep.arms``: ``{"default": cfg}``. With them, each arm's config is
    composed (:func:`idc.config.load_config`) from ``overrides`` (those ``cfg`` was composed from) followed by
    the arm's own, which replace a command-line override of the same key; a bad arm override is the usual
    one-line :class:`ConfigError`, prefixed with the arm."""
    from idc.config import load_config, to_dict

    arms = cfg.sweep.arms
    if arms is None:
        return {DEFAULT_ARM: cfg}
    if not arms:
        raise ConfigError("sweep.arms is empty (null: one arm, the composed config)")
    if overrides is None or to_dict(load_config(list(overrides))) != to_dict(cfg):
        raise IdcError("idc rl sweep with sweep.arms needs the overrides its config was composed from "
                       "(idc.stages.sweep.run(cfg, overrides))")
    out: dict[str, Config] = {}
    for i, arm in enumerate(arms):
        where = f"sweep.arms[{i}]" + (f" ({arm.name})" if arm.name else "")
        if not re.fullmatch(r"[A-Za-z0-9_]+", arm.name or ""):
            raise ConfigError(f"{where}: name must be a word of letters, digits and _ (it is part of the run "
                              f"names), got {arm.name!r}")
        if arm.name in out:
            raise ConfigError(f"{where}: two arms are named {arm.name}")
        own = [str(o) for o in arm.overrides]
        for ov in own:
            key = _override_key(ov)
            if any(key == k or key.startswith(k + ".") for k in SWEEP_OWNS):
                raise ConfigError(f"{where}: '{ov}' sets {key}, which the sweep sets for every run (an arm may "
                                  f"not override {', '.join(SWEEP_OWNS)})")
        keys = {_override_key(o) for o in own}
        try:
            out[arm.name] = load_config([*(o for o in overrides if _override_key(o) not in keys), *own])
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return out


def plan(cfg: Config, overrides: list[str] | None = None) -> list[tuple[str, Config]]:
    """(arm, config) of every run, arm by arm and seed by seed: ``seed`` set and ``rl.run_name`` =
    ``<name>-s<seed>`` (no arms) or ``<name>-<arm>-s<seed>``."""
    seeds, name = _check_seeds(cfg), sweep_name(cfg)
    arms = arm_configs(cfg, overrides)
    out = []
    for arm, c in arms.items():
        prefix = name if cfg.sweep.arms is None else f"{name}-{arm}"
        out += [(arm, dataclasses.replace(c, seed=s, rl=dataclasses.replace(c.rl, run_name=f"{prefix}-s{s}")))
                for s in seeds]
    return out


def seed_configs(cfg: Config, overrides: list[str] | None = None) -> list[Config]:
    """The config of every run of :func:`plan`."""
    return [c for _, c in plan(cfg, overrides)]


def _absolute(cfg: Config) -> Config:
    """Paths a remote worker resolves against a different working directory, made absolute."""
    def ab(p):
        return None if p is None else str(Path(p).expanduser().resolve())

    paths = dataclasses.replace(cfg.paths, root=ab(cfg.paths.root), data=ab(cfg.paths.data),
                                outputs=ab(cfg.paths.outputs))
    reward = dataclasses.replace(cfg.reward, social_path=ab(cfg.reward.social_path))
    rl = dataclasses.replace(cfg.rl, init_policy=ab(cfg.rl.init_policy))
    return dataclasses.replace(cfg, paths=paths, reward=reward, rl=rl)


@dataclass(frozen=True)
class SeedTask:
    cfg: Config
    send_files: bool = False  # return the run folder's files (Ray tasks)
    parent_run: str | None = None  # MLflow run id the seed's run nests under (IDC_PARENT_RUN_ID)


def train_seed(task: SeedTask) -> dict:
    """Run :func:`idc.stages.rl.run` on ``task.cfg`` (a module-level function: the Ray task body)."""
    from idc.stages import rl as rl_stage

    t0 = time.perf_counter()
    old = os.environ.get(PARENT_VAR)
    if task.parent_run:
        os.environ[PARENT_VAR] = task.parent_run
    try:
        rl_stage.run(task.cfg)
    finally:  # Ray reuses worker processes
        if old is None:
            os.environ.pop(PARENT_VAR, None)
        else:
            os.environ[PARENT_VAR] = old
    wall = time.perf_counter() - t0
    dest = rl_stage.out_dir(task.cfg)
    metrics = json.loads((dest / "metrics.json").read_text())
    files = None
    if task.send_files:
        files = {p.relative_to(dest).as_posix(): p.read_bytes()
                 for p in sorted(dest.rglob("*")) if p.is_file()}
    return {"seed": task.cfg.seed, "run": dest.name, "dest": str(dest), "metrics": metrics,
            "task_wall_s": wall, "host": socket.gethostname(), "files": files}


def _land(res: dict) -> int:
    """Write the files a Ray task sent back unless this process already sees them; returns how many differed.
    If any differs, the whole set is written as one unit (:func:`idc.io.stage_output`), never file by file."""
    dest, files = Path(res["dest"]), res["files"] or {}
    differ = [rel for rel, data in files.items()
              if not ((dest / rel).is_file() and (dest / rel).read_bytes() == data)]
    if not differ:
        return 0
    sent = json.loads(files[io.MANIFEST]) if io.MANIFEST in files else {}
    unit = io.stage_output(dest, sent.get("stage", "rl"), keep=tuple(sent.get("mutable", ())))
    for rel, data in files.items():
        with io.atomic_path(unit.path / rel) as tmp:
            tmp.write_bytes(data)
    unit.commit()
    return len(differ)


def _row(res: dict, arm: str) -> dict:
    m = res["metrics"]
    row = {"arm": arm, "seed": res["seed"], "run": res["run"], "task_wall_s": res["task_wall_s"],
           "host": res["host"]}
    for k in COLUMNS:
        if k not in row:
            row[k] = m.get(k)
    return row


def _fmt(v, f: str) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, f)


def _table(rows: list[dict]) -> list[str]:
    w = max(6, *(len(r["run"]) for r in rows))
    lines = [(f"  {'seed':>6} {'run':<{w}} {'it':>5} {'completion':>10} {'TAR':>9} {'collision':>9} "
             f"{'wall s':>8}  host")]
    for r in rows:
        lines.append(f"  {r['seed']:>6} {r['run']:<{w}} {r['iterations']:>5} "
                     f"{_fmt(r['final_completion'], '.0%'):>10} "
                     f"{_fmt(r['final_tar'], '.2f'):>9} {_fmt(r['final_collision'], '.0%'):>9} "
                     f"{_fmt(r['task_wall_s'], '.1f'):>8}  {r['host']}")
    return lines


def _iqm_text(a: dict, col: str, f: str) -> str:
    return f"{_fmt(a[f'{col}_iqm'], f)} [{_fmt(a[f'{col}_ci_lo'], f)}, {_fmt(a[f'{col}_ci_hi'], f)}]"


def _aggregate_table(arms: dict[str, dict], reps: int) -> list[str]:
    w = max(4, *(len(a) for a in arms))
    lines = [f"  IQM over seeds [95% stratified-bootstrap CI, rliable, {reps} resamples]; mean (std)",
             (f"  {'arm':<{w}} {'seeds':>5}  {'final completion':<22} {'best completion':<22} "
              f"{'final TAR':<26} mean completion, TAR")]
    for arm, a in arms.items():
        lines.append(f"  {arm:<{w}} {len(a['seeds']):>5}  {_iqm_text(a, 'final_completion', '.0%'):<22} "
                     f"{_iqm_text(a, 'best_completion', '.0%'):<22} {_iqm_text(a, 'final_tar', '.2f'):<26} "
                     f"{_fmt(a['final_completion_mean'], '.0%')} ({_fmt(a['final_completion_std'], '.2f')}), "
                     f"{_fmt(a['final_tar_mean'], '.2f')} ({_fmt(a['final_tar_std'], '.2f')})")
    return lines


def _on_ray(cfg: Config, cfgs: list[Config], parent_run: str | None) -> list[dict]:
    from idc import tracking
    from idc.launch import ray_backend

    def remote_cfg(c: Config) -> Config:
        c = _absolute(c)
        if c.tracking.enabled:  # the driver's store (MLFLOW_TRACKING_URI does not reach remote workers)
            c = dataclasses.replace(c, tracking=dataclasses.replace(c.tracking, uri=tracking.tracking_uri(c)))
        return c

    tasks = [SeedTask(remote_cfg(c), send_files=True, parent_run=parent_run) for c in cfgs]
    with ray_backend.session(cfg) as ray:
        results = ray_backend.map_ordered(ray, train_seed, tasks, cfg.launcher.ray.cpus_per_task,
                                          label="rl sweep", unit="runs")
    for res in results:
        _land(res)
    return results


def _one_after_the_other(cfgs: list[Config]) -> list[dict]:
    from rich.console import Console

    console = Console(stderr=True, emoji=False)
    results = []
    for k, c in enumerate(cfgs):
        results.append(train_seed(SeedTask(c)))
        r = results[-1]
        console.print(f"rl sweep: {k + 1}/{len(cfgs)} {r['run']} done in {r['task_wall_s']:.1f} s",
                      highlight=False, markup=False)
    return results


def eval_config(cfg: Config, runs: list[tuple[str, int, Path]]) -> Config:
    """The config of the sweep's evaluation: ``cfg`` with ``eval.policy_paths`` = {``<arm>-s<seed>``: that
    run's policy.pt (absolute)} and ``eval.policies`` = those names, in the order of ``runs`` (arm, seed,
    run folder)."""
    paths = {report.policy_name(arm, s): str((Path(d) / "policy.pt").resolve()) for arm, s, d in runs}
    return dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, policies=list(paths), policy_paths=paths))


def _check_eval(cfg: Config) -> None:
    """A sweep that evaluates after training fails on a bad eval config before any training."""
    from idc.stages import evaluate

    try:
        evaluate.check(cfg)
    except ConfigError as exc:
        raise ConfigError(f"sweep.eval=true: {exc}") from None


def _evaluate(cfg: Config, runs: list[tuple[str, int, Path]], folder: Path):
    """Run :func:`idc.stages.evaluate.run` on every run's policy into ``folder``; its episodes."""
    import pandas as pd

    from idc.stages import evaluate

    evaluate.run(eval_config(cfg, runs), folder=folder)
    return pd.read_csv(folder / "episodes.csv")


def _curves(results: list[dict], arms: list[str]) -> dict[str, dict[int, object]]:
    import pandas as pd

    out: dict[str, dict[int, object]] = {}
    for res, arm in zip(results, arms):
        out.setdefault(arm, {})[int(res["seed"])] = pd.read_csv(Path(res["dest"]) / "curves.csv")
    return out


def run(cfg: Config, overrides: list[str] | None = None) -> StageResult:
    """Train every (arm, seed) of :func:`plan`, then aggregate, plot and (``sweep.eval``) evaluate. ``overrides``:
    those ``cfg`` was composed from (needed with ``sweep.arms``, whose configs are composed from them)."""
    import pandas as pd

    from idc import launch, tracking

    planned = plan(cfg, overrides)
    cfgs = [c for _, c in planned]
    labels = [a for a, _ in planned]
    if cfg.sweep.eval:
        _check_eval(cfg)
    on_ray = launch.uses_ray(cfg)
    if on_ray:
        from idc.launch import ray_backend

        ray_backend.require_ray()
    from idc.stages.rl_setup import make_social_fn

    for arm in dict.fromkeys(labels):  # a missing or bad reward file fails here, before any run starts
        make_social_fn(cfgs[labels.index(arm)])
    name, dest = sweep_name(cfg), out_dir(cfg)
    preflight(dest, "sweep", cfg)
    s = cfg.sweep
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if on_ray:
            # the sweep's MLflow run is opened first: it creates the store before parallel workers race to,
            # and the seeds' runs (and the evaluation's) nest under it
            mlrun = stack.enter_context(tracking.start_run(cfg, "sweep", run_name=f"sweep-{name}"))
            results = _on_ray(cfg, cfgs, mlrun.run_id if mlrun.active else None)
        else:  # runs in this process: MLflow allows one active run, so the sweep's run comes after them
            results = _one_after_the_other(cfgs)
        train_wall = time.perf_counter() - t0
        rows = [_row(r, arm) for r, arm in zip(results, labels)]
        df = pd.DataFrame(rows, columns=list(COLUMNS))
        arms = report.arm_aggregates(df, s.bootstrap_reps, s.bootstrap_seed)
        aligned = {arm: report.align(arm, c) for arm, c in _curves(results, labels).items()}
        curves = report.curves_iqm(aligned, s.bootstrap_reps, s.bootstrap_seed)
        unit = io.stage_output(dest, "sweep")
        paired = None
        if s.eval:  # the evaluation's own unit lands in eval/ of this one: the sweep's files go in together
            runs = [(arm, int(r["seed"]), Path(r["dest"])) for r, arm in zip(results, labels)]
            episodes = _evaluate(cfg, runs, unit.path / "eval")
            paired = report.paired_table(episodes, list(arms), [int(x) for x in s.seeds], s.bootstrap_reps,
                                         s.bootstrap_seed)
            paired_md = report.paired_markdown(paired, list(arms), [int(x) for x in s.seeds], s.bootstrap_reps)
            io.write_csv(unit.path / "paired.csv", paired)
            io.write_text(unit.path / "paired.md", paired_md)
        if not on_ray:
            mlrun = stack.enter_context(tracking.start_run(cfg, "sweep", run_name=f"sweep-{name}"))
        wall = time.perf_counter() - t0
        serial = float(df["task_wall_s"].sum())
        agg = {"arms": arms, "seeds": [int(x) for x in s.seeds], "launcher": cfg.launcher.name,
               "bootstrap": {"reps": s.bootstrap_reps, "seed": s.bootstrap_seed, "ci": 0.95,
                             "method": "rliable stratified bootstrap, percentile interval of the IQM"},
               "sweep_wall_s": wall, "train_wall_s": train_wall, "sum_task_wall_s": serial,
               "speedup_vs_serial_tasks": serial / max(train_wall, 1e-9)}
        io.write_csv(unit.path / "summary.csv", df)
        io.write_csv(unit.path / "curves_iqm.csv", curves)
        figs = report.figures(unit.path, curves, aligned, s.bootstrap_reps)
        io.write_json(unit.path / "metrics.json", agg)
        io.write_text(unit.path / "config.yaml", to_yaml(cfg))
        unit.commit()
        flat = {f"sweep/{k}": v for k, v in agg.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)}
        flat.update({f"sweep/{arm}/{k}": v for arm, a in arms.items() for k, v in a.items()
                     if isinstance(v, (int, float)) and not isinstance(v, bool)})
        mlrun.log_metrics(flat)
        mlrun.log_artifacts(dest)
    outputs = {"summary": dest / "summary.csv", "metrics": dest / "metrics.json",
               "curves_iqm": dest / "curves_iqm.csv", **{k: dest / p.name for k, p in figs.items()}}
    if paired is not None:
        outputs.update({"paired": dest / "paired.md", "eval": dest / "eval"})
    outputs.update({f"run_{r['run']}": Path(r["dest"]) for r in results})
    where = "on Ray" if on_ray else "one after the other"
    n_arms = len(arms)
    msg = [(f"idc rl sweep: {len(rows)} run(s) of {name} ({n_arms} arm(s) x {len(s.seeds)} seed(s)) {where} in "
            f"{train_wall:.1f} s (sum of run times {serial:.1f} s)")]
    for arm in arms:
        if n_arms > 1 or cfg.sweep.arms is not None:
            msg.append(f"  arm {arm}:")
        msg += _table([r for r in rows if r["arm"] == arm])
    msg += _aggregate_table(arms, s.bootstrap_reps)
    if paired is not None:
        msg += ["", *paired_md.rstrip().splitlines(), "", f"evaluation in {dest / 'eval'}"]
    msg.append(f"summary in {dest / 'summary.csv'}, figures {dest / 'fig8_reward.png'}, "
               f"{dest / 'fig9_completion.png'}")
    headline = {k: v for k, v in flat.items() if k.endswith(("completion_iqm", "tar_iqm"))}
    return StageResult("sweep", outputs, headline, "\n".join(msg))
