"""Evaluation throughput: simulated seconds per wall second per policy kind, and the cost of ``idc eval``.

Runs one chunk of seeded episodes per policy in each scene (the evaluator's own work unit,
:func:`idc.eval.runner.run_chunk`, one process), with the episode time-out capped so that every policy
simulates about the same time: the two scripted baselines, and untrained actors of the learned policies'
architecture (MODEL.md §9, 30-D torque and 24-D point-mass) standing in for trained ones — a forward pass
costs the same whatever the weights. Prints, per (scene, policy): episodes, simulated seconds, wall seconds,
simulated s per wall s, and the per-decision computation time (wall and thread CPU); then the estimated wall
time of ``idc eval --repeats 100`` for all five policies in both scenes on the available cores, assuming every
episode lasts as long as a run along the route (via scene 1's corner waypoint) at 1.2 m/s (the longest a successful episode usually is).

Then the evaluation's own overhead, measured in the same process on the same chunk (goal_pd, scene 1): the
chunk with every episode's decisions timed (the previous behaviour) against none timed (the default for every
episode after the first ``eval.timing_episodes``), and the implied wall time of 1,000 episodes without figures
on the available cores at the measured rate.

    .venv/bin/python bench/bench_eval.py [--episodes 25] [--t-max 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import tempfile
import time
from pathlib import Path

import numpy as np

from idc.config import load_config
from idc.eval import parallel, policies, runner
from idc.stages.sections import eval_scene_config, eval_sections


def _checkpoints(tmp: Path) -> dict[str, str]:
    from idc.envs.observation import ADM_LAYOUT, IDC_LAYOUT
    from idc.models.policy import make_actor, make_critic, save_policy

    settings = {"yaw_mode": "project", "decision_steps": 1, "control_dt": 0.02, "adm_decision_dt": 0.4,
                "guidance": "goal"}
    out = {}
    for name, layout, act in (("mlp_idc", IDC_LAYOUT, 4), ("mlp_adm", ADM_LAYOUT, 2)):
        path = save_policy(tmp / f"{name}.pt", make_actor(layout.dim, act), make_critic(layout.dim),
                           layout=layout, mode="idc" if act == 4 else "adm", settings=settings)
        out[name] = str(path)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=25)
    ap.add_argument("--t-max", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        paths = _checkpoints(Path(tmp))
        over = [f"+eval.policy_paths.{k}={v}" for k, v in paths.items()]
        cfg = load_config(["tracking.enabled=false", f"eval.repeats={args.episodes}",
                           f"eval.batch_size={args.episodes}", f"env.t_max={args.t_max}",
                           "eval.policies=[goal_pd,social_force,mlp_idc,mlp_adm]", *over])
        specs = policies.resolve_specs(cfg)
        rate: dict[tuple[str, str], float] = {}
        print(f"{'scene':<9} {'policy':<13} {'episodes':>8} {'sim s':>8} {'wall s':>7} {'sim s/s':>8} "
              f"{'ms/dec':>7} {'cpu ms':>7}")
        for scene in cfg.eval.scenes:
            scfg = eval_scene_config(cfg, scene)
            for job in runner.plan_jobs(cfg, {scene: scfg}, specs):
                job = dataclasses.replace(job, record=frozenset())
                t0 = time.perf_counter()
                rows = [r.row for r in runner.run_chunk(job)]
                wall = time.perf_counter() - t0
                sim_s = float(sum(r["duration"] for r in rows))
                rate[(scene, job.spec.name)] = sim_s / wall
                print(f"{scene:<9} {job.spec.name:<13} {len(rows):>8} {sim_s:>8.1f} {wall:>7.2f} "
                      f"{sim_s / wall:>8.1f} {np.mean([r['decision_ms'] for r in rows]):>7.3f} "
                      f"{np.mean([r['decision_cpu_ms'] for r in rows]):>7.3f}")
        # the five policies of `idc eval`: three torque policies (IDC-SRAN, IDC, and the scripted ones use their
        # own rates) and one point mass; episode length = straight run at 1.2 m/s
        cores = parallel.available_cores()
        total = 0.0
        for scene in cfg.eval.scenes:
            sc = eval_scene_config(cfg, scene).scene
            pts = [np.array(sc.start), *map(np.array, sc.waypoints), np.array(sc.goal)]  # via the corner
            length = sum(float(np.hypot(*(b - a))) for a, b in itertools.pairwise(pts)) / 1.2
            per = {"idc_sran": "mlp_idc", "idc": "mlp_idc", "adm_rl": "mlp_adm", "goal_pd": "goal_pd",
                   "social_force": "social_force"}
            total += sum(100 * length / rate[(scene, k)] for k in per.values())
        print(f"\nestimated `idc eval --repeats 100` (5 policies x 2 scenes, every episode a full straight run): "
              f"{total:.0f} s of one core, {total / cores:.0f} s on {cores} cores (+ figures)")
        # the evaluation's own overhead: the same chunk with all episodes timed vs the default subset
        scfg = runner.scene_config(cfg, "eth", eval_sections(cfg))
        job = next(j for j in runner.plan_jobs(cfg, {"eth": scfg}, specs) if j.spec.name == "goal_pd")
        job = dataclasses.replace(job, record=frozenset())
        walls = {}
        for label, timed in (("every episode timed (before)", frozenset(job.episodes)),
                             ("no episode timed (the default beyond eval.timing_episodes)", frozenset())):
            t0 = time.perf_counter()
            rows = [r.row for r in runner.run_chunk(dataclasses.replace(job, timed=timed))]
            walls[label] = time.perf_counter() - t0
            print(f"goal_pd eth, {len(rows)} episodes, {label}: {walls[label]:.2f} s "
                  f"({len(rows) / walls[label]:.2f} episodes/s on one core)")
        a, b = walls.values()
        per_ep = b / len(job.episodes)
        print(f"overhead ratio (timed / untimed): {a / b:.2f}x; 1,000 such untimed episodes without figures: "
              f"{1000 * per_ep:.0f} s of one core, {1000 * per_ep / cores:.0f} s on {cores} cores "
              f"(target <= 60 s; timings taken on a shared machine)")


if __name__ == "__main__":
    main()
