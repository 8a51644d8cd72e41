"""``idc sim``: seeded episodes with a scripted controller — the first visible result.

Writes under ``outputs/sim/<scene>-<robot>-<crowd>-<controller>/``:

* ``episodes.csv`` — one row per decision of every episode: pose, velocity, acceleration, torques, driving
  force, distances to the 4 nearest pedestrians, reward and every weighted reward term;
  ``pedestrians.csv`` — the pedestrians' positions at the same instants;
* ``summary.json`` — per-episode outcome, duration, path length and return;
* ``fig_trajectory_<k>.png`` (robot and pedestrians, time as colour), ``fig_velocity_<k>.png``,
  ``fig_torque_<k>.png`` (wheel torques and driving force, FMWR only) for the first episode(s);
* ``config.yaml`` — the resolved config.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idc import io
from idc.config import Config, to_yaml
from idc.envs.task import Outcome
from idc.stages import StageResult, preflight

MAX_FIGURES = 2


def out_dir(cfg: Config) -> Path:
    name = f"{cfg.scene.name}-{cfg.robot.kind.value}-{cfg.crowd.kind.value}-{cfg.sim.controller.value}"
    return Path(cfg.paths.outputs) / "sim" / name


def run(cfg: Config) -> StageResult:
    import pandas as pd
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from idc import tracking
    from idc.controllers.goal_pd import scripted
    from idc.params import make_sim

    dest = out_dir(cfg)
    B = min(cfg.sim.batch_size, cfg.sim.episodes)
    sim = make_sim(cfg, batch_size=B)  # bad simulator parameters fail here, before anything is written
    preflight(dest, "sim", cfg)
    unit = io.stage_output(dest, "sim")  # figures are drawn into it as episodes end; committed at the end
    rng = np.random.default_rng([cfg.seed, 7])
    rows, ped_rows, episodes = [], [], []
    ep_seeds = [cfg.seed * 100_003 + k for k in range(cfg.sim.episodes)]
    figures: dict[str, Path] = {}
    with Progress(TextColumn("[bold]sim[/bold] {task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} episodes"), TimeElapsedColumn(),
                  transient=True) as progress:
        task = progress.add_task(f"{cfg.scene.name} / {cfg.sim.controller.value}", total=cfg.sim.episodes)
        for first in range(0, cfg.sim.episodes, B):
            seeds = ep_seeds[first:first + B]
            n = len(seeds)
            sim.reset(np.arange(n), seeds=seeds)
            if n < B:
                sim.done[n:] = True
            traj = {i: [] for i in range(n)}
            log0 = sim.log()
            ped0, _, mask0 = sim.pedestrians()
            for i in range(n):
                traj[i].append((log0, ped0[i].copy(), mask0[i].copy(), 0.0, {}, i))
            while not sim.done[:n].all():
                running = ~sim.done
                out = sim.step(scripted(sim, cfg.sim.controller.value, cfg.sim.kp, cfg.sim.kv,
                                        cfg.sim.v_pref, rng))
                ped, _, mask = sim.pedestrians()
                for i in np.flatnonzero(running[:n]):
                    traj[i].append((out["log"], ped[i].copy(), mask[i].copy(), float(out["reward"][i]),
                                    {k: float(v[i]) for k, v in out["terms"].items()}, i))
            for i in range(n):
                k = first + i
                ep_rows, ep_peds = _rows(k, seeds[i], traj[i])
                rows.extend(ep_rows)
                ped_rows.extend(ep_peds)
                xy = np.array([[r["x"], r["y"]] for r in ep_rows])
                episodes.append({
                    "episode": k, "seed": seeds[i], "outcome": Outcome.label_of(sim.outcome[i]),
                    "duration_s": ep_rows[-1]["t"], "path_length_m": float(np.sum(np.hypot(*np.diff(xy, axis=0).T))),
                    "return": float(sum(r["reward"] for r in ep_rows)),
                    "start": sim.start[i].tolist(), "goal": sim.goal[i].tolist(),
                })
                if k < MAX_FIGURES:
                    figures.update(_figures(unit.path, k, cfg, sim, ep_rows, traj[i]))
                progress.advance(task)

    df = pd.DataFrame(rows)
    io.write_csv(unit.path / "episodes.csv", df)
    io.write_csv(unit.path / "pedestrians.csv", pd.DataFrame(ped_rows))
    outcomes = [e["outcome"] for e in episodes]
    summary = {
        "episodes": episodes,
        "completion_rate": outcomes.count("goal") / len(outcomes),
        "collision_rate": outcomes.count("collision") / len(outcomes),
        "timeout_rate": outcomes.count("timeout") / len(outcomes),
    }
    io.write_json(unit.path / "summary.json", summary)
    io.write_text(unit.path / "config.yaml", to_yaml(cfg))
    unit.commit()
    figures = {k: dest / p.relative_to(unit.path) for k, p in figures.items()}
    metrics = {f"sim/{k}": v for k, v in summary.items() if k.endswith("_rate")}
    with tracking.start_run(cfg, "sim") as run_:
        run_.log_metrics(metrics)
        run_.log_artifacts(dest)
    lines = [f"{e['episode']:>3}  seed {e['seed']:<8} {e['outcome']:<9} {e['duration_s']:6.2f} s  "
             f"path {e['path_length_m']:6.2f} m  return {e['return']:8.2f}" for e in episodes]
    head = (f"idc sim: {len(episodes)} episode(s) in {cfg.scene.name} with {cfg.sim.controller.value} "
            f"({cfg.robot.kind.value}, {cfg.crowd.kind.value} crowd)")
    msg = "\n".join([head, *lines])
    return StageResult("sim", {"episodes": dest / "episodes.csv", "summary": dest / "summary.json",
                               **figures}, metrics, msg)


def _rows(k: int, seed: int, traj: list) -> tuple[list[dict], list[dict]]:
    rows, peds = [], []
    for log, ped, mask, reward, terms, i in traj:
        pose, vel, acc = log["pose"][i], log["velocity"][i], log["acceleration"][i]
        tau, F, d = log["torque"][i], log["driving_force"][i], log["ped_dist"][i]
        t = float(log["time"][i, 0])
        row = {"episode": k, "seed": seed, "t": t, "x": pose[0], "y": pose[1], "phi": pose[2],
               "vx": vel[0], "vy": vel[1], "omega": vel[2], "ax": acc[0], "ay": acc[1],
               **{f"tau{j + 1}": tau[j] for j in range(4)}, "Fx": F[0], "Fy": F[1], "Mz": F[2],
               **{f"d{j + 1}": d[j] for j in range(4)}, "reward": reward,
               **{f"r_{name}": v for name, v in terms.items()}}
        rows.append(row)
        for j in np.flatnonzero(mask):
            peds.append({"episode": k, "t": t, "ped": int(j), "x": ped[j, 0], "y": ped[j, 1]})
    return rows, peds


def _figures(dest: Path, k: int, cfg: Config, sim, rows: list[dict], traj: list) -> dict[str, Path]:
    from idc.report import plots

    t = np.array([r["t"] for r in rows])
    xy = np.array([[r["x"], r["y"]] for r in rows])
    ped = np.stack([p for _, p, _, _, _, _ in traj])
    mask = np.stack([m for _, _, m, _, _, _ in traj])
    i = traj[0][5]
    out = {f"trajectory_{k}": plots.trajectory_figure(
        dest / f"fig_trajectory_{k}.png", sim.scene.walls, xy, t, ped, mask, sim.start[i], sim.goal[i],
        title=f"{cfg.scene.name}: {cfg.sim.controller.value}, episode {k}", robot_radius=cfg.robot.radius)}
    out[f"velocity_{k}"] = plots.curves_figure(
        dest / f"fig_velocity_{k}.png", t, {"v_X": np.array([r["vx"] for r in rows]),
                                             "v_Y": np.array([r["vy"] for r in rows])},
        "velocity [m/s]", f"robot velocity, episode {k}")
    if sim.s.mode == "idc":
        out[f"torque_{k}"] = plots.curves_figure(
            dest / f"fig_torque_{k}.png", t,
            {name: np.array([r[f"tau{j + 1}"] for r in rows]) for j, name in enumerate(["FL", "FR", "RL", "RR"])},
            "wheel torque [N·m]", f"wheel torques, episode {k}",
            hlines={"+τ_max": cfg.robot.tau_max, "-τ_max": -cfg.robot.tau_max})
    return out
