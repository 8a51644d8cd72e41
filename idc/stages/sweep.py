"""``idc rl sweep``: one ``idc rl train`` run per seed of ``sweep.seeds``, on the configured launcher.

Each seed's run is exactly the single run :func:`idc.stages.rl.run` makes for that config with ``seed`` set
and ``rl.run_name = <name>-s<seed>`` (``<name>``: ``sweep.name``, default the config's own run name, e.g.
``idc_sran-eth-random_walk``), so its ``outputs/rl/<name>-s<seed>/`` is what
``idc rl train seed=<seed> rl.run_name=<name>-s<seed>`` writes, bit for bit (curves, policy weights), wherever
it ran:

* ``launcher=local``: the seeds one after the other in this process;
* ``launcher=ray``: the seeds as parallel Ray tasks (:mod:`idc.launch.ray_backend`), one CPU each, paths made
  absolute first. Every task sends its run folder back (a few hundred kB), and this process writes any file
  it does not already see with the same bytes, so the outputs land here whether or not the cluster shares a
  filesystem with the driver.

Outputs in ``outputs/rl/sweep-<name>/``: ``summary.csv`` (one row per seed: iterations, frames, stop reason,
final and best completion, final TAR, collision and time-out rates of the last evaluation (MODEL.md §9),
the run's training wall time and the task's wall time including set-up [s], the host it ran on),
``metrics.json`` (mean and standard deviation over seeds, sweep wall time) and ``config.yaml``. One MLflow
run ``sweep-<name>`` holds the aggregate metrics; every seed's run is its own MLflow run as usual. On Ray the
sweep's run is opened before the tasks start (so the store exists before parallel workers would race to
create it, a real failure with the SQLite store) and the seeds' runs nest under it; the workers get the
driver's tracking URI in ``tracking.uri``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from idc import io
from idc.config import Config, to_yaml
from idc.errors import ConfigError
from idc.stages import StageResult, preflight

PARENT_VAR = "IDC_PARENT_RUN_ID"  # read by idc.tracking.start_run
COLUMNS = ("seed", "run", "iterations", "frames", "stop_reason", "final_completion", "best_completion",
           "final_tar", "final_collision", "final_timeout", "converged_iteration", "wall_time_s",
           "task_wall_s", "host")


def sweep_name(cfg: Config) -> str:
    from idc.stages import rl as rl_stage

    return cfg.sweep.name or rl_stage.run_name(cfg)


def out_dir(cfg: Config) -> Path:
    return Path(cfg.paths.outputs) / "rl" / f"sweep-{sweep_name(cfg)}"


def seed_configs(cfg: Config) -> list[Config]:
    """The config of every seed's run: ``seed`` set, ``rl.run_name = <name>-s<seed>``."""
    seeds = list(cfg.sweep.seeds)
    if not seeds:
        raise ConfigError("sweep.seeds is empty (e.g. sweep.seeds=[0,1,2,3])")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"sweep.seeds lists a seed twice: {seeds}")
    name = sweep_name(cfg)
    return [dataclasses.replace(cfg, seed=int(s), rl=dataclasses.replace(cfg.rl, run_name=f"{name}-s{s}"))
            for s in seeds]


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


def _row(res: dict) -> dict:
    m = res["metrics"]
    row = {"seed": res["seed"], "run": res["run"], "task_wall_s": res["task_wall_s"], "host": res["host"]}
    for k in COLUMNS:
        if k not in row:
            row[k] = m.get(k)
    return row


def _fmt(v, f: str) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, f)


def _table(rows: list[dict]) -> list[str]:
    lines = [(f"  {'seed':>6} {'run':<36} {'it':>5} {'completion':>10} {'TAR':>9} {'collision':>9} "
             f"{'wall s':>8}  host")]
    for r in rows:
        lines.append(f"  {r['seed']:>6} {r['run']:<36} {r['iterations']:>5} "
                     f"{_fmt(r['final_completion'], '.0%'):>10} "
                     f"{_fmt(r['final_tar'], '.2f'):>9} {_fmt(r['final_collision'], '.0%'):>9} "
                     f"{_fmt(r['task_wall_s'], '.1f'):>8}  {r['host']}")
    return lines


def _aggregate(df) -> dict:
    out = {}
    for col in ("final_completion", "best_completion", "final_tar", "final_collision", "final_timeout",
                "wall_time_s", "task_wall_s"):
        vals = df[col].astype(float)
        out[f"{col}_mean"] = float(vals.mean()) if vals.notna().any() else None
        out[f"{col}_std"] = float(vals.std()) if vals.notna().sum() > 1 else None
    return out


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


def run(cfg: Config) -> StageResult:
    import pandas as pd

    from idc import launch, tracking

    cfgs = seed_configs(cfg)
    on_ray = launch.uses_ray(cfg)
    if on_ray:
        from idc.launch import ray_backend

        ray_backend.require_ray()
    from idc.stages.rl_setup import make_social_fn

    make_social_fn(cfgs[0])  # a missing or bad reward file fails here, before any run starts
    name, dest = sweep_name(cfg), out_dir(cfg)
    preflight(dest, "sweep")
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if on_ray:
            # the sweep's MLflow run is opened first: it creates the store before parallel workers race to,
            # and the seeds' runs nest under it
            mlrun = stack.enter_context(tracking.start_run(cfg, "sweep", run_name=f"sweep-{name}"))
            results = _on_ray(cfg, cfgs, mlrun.run_id if mlrun.active else None)
        else:  # runs in this process: MLflow allows one active run, so the sweep's run comes after them
            results = _one_after_the_other(cfgs)
            mlrun = stack.enter_context(tracking.start_run(cfg, "sweep", run_name=f"sweep-{name}"))
        wall = time.perf_counter() - t0
        rows = [_row(r) for r in results]
        df = pd.DataFrame(rows, columns=list(COLUMNS))
        agg = _aggregate(df)
        serial = float(df["task_wall_s"].sum())
        agg.update({"seeds": [int(s) for s in df["seed"]], "launcher": cfg.launcher.name,
                    "sweep_wall_s": wall, "sum_task_wall_s": serial,
                    "speedup_vs_serial_tasks": serial / max(wall, 1e-9)})
        unit = io.stage_output(dest, "sweep")
        io.write_csv(unit.path / "summary.csv", df)
        io.write_json(unit.path / "metrics.json", agg)
        io.write_text(unit.path / "config.yaml", to_yaml(cfg))
        unit.commit()
        flat = {f"sweep/{k}": v for k, v in agg.items()
                if isinstance(v, (int, float)) and not isinstance(v, bool)}
        mlrun.log_metrics(flat)
        mlrun.log_artifacts(dest)
    outputs = {"summary": dest / "summary.csv", "metrics": dest / "metrics.json",
               **{f"run_s{r['seed']}": Path(r["dest"]) for r in results}}
    where = "on Ray" if on_ray else "one after the other"
    msg = "\n".join([
        (f"idc rl sweep: {len(rows)} seed(s) of {name} {where} in {wall:.1f} s "
         f"(sum of run times {serial:.1f} s)"),
        *_table(rows),
        (f"  mean over seeds: completion {_fmt(agg['final_completion_mean'], '.0%')} "
         f"(std {_fmt(agg['final_completion_std'], '.2f')}), TAR {_fmt(agg['final_tar_mean'], '.2f')} "
         f"(std {_fmt(agg['final_tar_std'], '.2f')})"),
        f"summary in {dest / 'summary.csv'}"])
    headline = {k: v for k, v in flat.items() if k.endswith(("completion_mean", "tar_mean"))}
    return StageResult("sweep", outputs, headline, msg)
