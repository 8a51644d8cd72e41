"""Evaluation throughput on launcher=ray against the local launchers, in one process.

Plans the evaluator's own work units (:func:`idc.eval.runner.plan_jobs`: chunks of ``--batch`` seeded
episodes of the two scripted policies in both scenes, episode time-out ``--t-max``) and runs the same jobs
three ways, each timed around :func:`idc.eval.parallel.run_jobs` only:

* ``local x1``: one process (the baseline, ratio 1.00);
* ``local pool``: the forkserver process pool on all available cores (``launcher=local eval.workers=0``);
* ``ray``: Ray tasks on a local Ray cluster with all available cores (``launcher=ray``), started once and
  warmed up by a first pass, so the rate is the steady state of a long-lived cluster;
* ``ray, cold``: ``ray.init`` plus that first pass (worker processes start and import idc, numpy and torch),
  what a single ``idc eval launcher=ray`` on a fresh local cluster pays.

Prints episodes, wall seconds, episodes per second and the ratio to the baseline, checks that the three
runs return the same rows, and reports Ray's start-up and warm-up time. Decision timing is off
(``eval.timing_period=0``) so the rows compare exactly.

    .venv/bin/python bench/bench_ray.py [--repeats 8] [--batch 2] [--t-max 20]
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import pandas as pd

from idc.config import load_config
from idc.eval import parallel, policies, runner
from idc.stages.sections import eval_scene_config


def _rows(results) -> list[dict]:
    return [r.row for res in results for r in res]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=8)
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--t-max", type=float, default=20.0)
    args = ap.parse_args()
    base = ["tracking.enabled=false", f"eval.repeats={args.repeats}", f"eval.batch_size={args.batch}",
            f"env.t_max={args.t_max}", "eval.policies=[goal_pd,social_force]", "eval.timing_period=0"]
    cfg = load_config(base)
    specs = policies.resolve_specs(cfg)
    jobs = runner.plan_jobs(cfg, {s: eval_scene_config(cfg, s) for s in cfg.eval.scenes}, specs)
    n_ep = sum(len(j.episodes) for j in jobs)
    cores = parallel.available_cores()
    local = load_config([*base, "launcher=local"]).launcher
    ray_launcher = load_config([*base, "launcher=ray", f"launcher.ray.num_cpus={cores}"]).launcher
    print(f"{len(jobs)} jobs, {n_ep} episodes, {cores} available core(s)")

    timings: dict[str, float] = {}
    rows = {}
    for name, workers in (("local x1", 1), ("local pool", 0)):
        t0 = time.perf_counter()
        rows[name] = _rows(parallel.run_jobs(jobs, workers, show_progress=False, launcher=local))
        timings[name] = time.perf_counter() - t0

    from idc.launch import ray_backend

    t0 = time.perf_counter()
    with ray_backend.session(SimpleNamespace(launcher=ray_launcher)):  # later run_jobs calls reuse it
        t_init = time.perf_counter() - t0
        t0 = time.perf_counter()
        parallel.run_jobs(jobs, show_progress=False, launcher=ray_launcher)  # warm-up: workers start, import
        t_warm = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows["ray"] = _rows(parallel.run_jobs(jobs, show_progress=False, launcher=ray_launcher))
        timings["ray"] = time.perf_counter() - t0
    timings["ray, cold"] = t_init + t_warm  # what one `idc eval launcher=ray` on a new local cluster pays

    ref = timings["local x1"]
    print(f"{'launcher':<12} {'episodes':>8} {'wall s':>8} {'episodes/s':>11} {'vs local x1':>12}")
    for name, wall in timings.items():
        print(f"{name:<12} {n_ep:>8} {wall:>8.2f} {n_ep / wall:>11.2f} {ref / wall:>11.2f}x")
    same = all(pd.DataFrame(rows[k]).equals(pd.DataFrame(rows["local x1"])) for k in rows)  # NaN == NaN
    print(f"rows identical across launchers: {same}")
    print(f"ray, cold = ray.init (local cluster, {cores} CPUs) {t_init:.1f} s + first pass {t_warm:.1f} s")


if __name__ == "__main__":
    main()
