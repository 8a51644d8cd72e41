"""``idc goed build``: goal-oriented expert demonstrations from the real ZARA tracks (MODEL.md §8.6).

For every scene in ``goed.scenes`` (default zara01, zara02) the tracks are read strictly from the fetched
data, the walkable box is fitted to the annotated positions (padded by ``goed.box_pad``), and each
pedestrian with enough frames and displacement becomes a goal-oriented episode: goal = last position, one row
per step with the 24-D social features σ (the same ``observation.social_features`` the env uses for the
robot, with boundary distances ray-cast in the box scene) and the expert action (velocity to the next step).

Outputs under ``data/goed/``: ``goed.parquet``, ``summary.json`` (counts, speeds, boxes, split seed),
``fig_goed_frame.png`` (the paper's Fig. 4 view) and ``config.yaml``. Train/validation split by pedestrian
with ``goed.seed``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idc import io
from idc.config import Config, to_yaml
from idc.errors import IdcError
from idc.stages import StageResult, preflight


def goed_dir(cfg: Config) -> Path:
    return Path(cfg.paths.data) / "goed"


def load_tracks(cfg: Config, scene: str):
    """Read one scene's tracks from the fetched, verified data (a clear error if not fetched)."""
    from idc.data.tracks import load_tracks as load
    from idc.stages.fetch import raw_dir

    return load(raw_dir(cfg), scene, cfg.data.dt)


def run(cfg: Config) -> StageResult:
    """Build, with one MLflow run open for the whole stage."""
    from idc import tracking

    with tracking.start_run(cfg, "goed") as run_:
        return _run(cfg, run_)


def _run(cfg: Config, run_) -> StageResult:
    import pandas as pd

    from idc import tracking
    from idc.data.ethucy import SCENE_FILES
    from idc.data.goed import build_goed, fit_walkable_box, goed_summary, plot_goed_frame, split_by_pedestrian
    from idc.sim.scene import make_box_scene
    from idc.stages.fetch import raw_dir

    g = cfg.goed
    dest = goed_dir(cfg)
    preflight(dest, "goed", cfg)
    parts, tracks_by_scene, boxes = [], {}, {}
    for scene in g.scenes:
        tracks = load_tracks(cfg, scene)
        run_.log_dataset(f"eth_ucy.{scene}", raw_dir(cfg) / SCENE_FILES[scene], "source")
        box = fit_walkable_box(tracks, g.box_pad)
        box_scene = make_box_scene(*box, name=scene)
        parts.append(build_goed(tracks, scene, cfg.data.dt[scene], box_scene.ray_distances,
                                g.min_frames, g.min_displacement))
        tracks_by_scene[scene], boxes[scene] = tracks, box
    df = pd.concat(parts, ignore_index=True)
    if df.empty:
        raise IdcError("GOED is empty: no pedestrian passes goed.min_frames / goed.min_displacement")
    df = split_by_pedestrian(df, g.val_fraction, g.seed)
    summary = goed_summary(df)
    summary["boxes"] = {s: list(b) for s, b in boxes.items()}
    summary["split"] = {"by": "pedestrian", "val_fraction": g.val_fraction, "seed": g.seed}
    summary["dt"] = {s: cfg.data.dt[s] for s in g.scenes}

    unit = io.stage_output(dest, "goed")  # every file of this run, swapped in at once by commit()
    with io.atomic_path(unit.path / "goed.parquet") as tmp:
        df.to_parquet(tmp, index=False)
    io.write_json(unit.path / "summary.json", summary)
    io.write_json(unit.path / "headline.json", {"rows": summary["total"]["rows"],
                                                "pedestrians": summary["total"]["pedestrians"]})
    io.write_text(unit.path / "config.yaml", to_yaml(cfg))
    scene0 = g.scenes[0]
    episode, frame = _busiest_step(df[df["scene"] == scene0])
    plot_goed_frame(tracks_by_scene[scene0], df, scene0, episode, frame, unit.path / "fig_goed_frame.png",
                    box=boxes[scene0])
    unit.commit()
    fig = dest / "fig_goed_frame.png"

    metrics = {"goed/rows": len(df), "goed/pedestrians": summary["total"]["pedestrians"]}
    run_.log_metrics(metrics)
    run_.set_tags({"idc.output.goed.sha256": tracking.file_sha256(dest / "goed.parquet"),  # IRL finds it by this
                   "idc.output.goed.path": str(dest / "goed.parquet")})
    run_.log_artifacts(dest)
    per = ", ".join(f"{s}: {summary['scenes'][s]['pedestrians']} pedestrians / {summary['scenes'][s]['rows']} steps"
                    for s in g.scenes)
    msg = f"idc goed build: {len(df)} expert steps ({per}); split seed {g.seed}"
    return StageResult("goed", {"goed": dest / "goed.parquet", "summary": dest / "summary.json",
                                "figure": fig}, metrics, msg)


def _busiest_step(df) -> tuple[int, int]:
    """The (episode, frame) whose 4 neighbour slots are all filled and nearest on average (a lively Fig. 4)."""
    cols = [f"f{6 + 4 * k:02d}" for k in range(4)], [f"f{7 + 4 * k:02d}" for k in range(4)]
    d = np.hypot(df[cols[0]].to_numpy(), df[cols[1]].to_numpy()).mean(axis=1)
    i = int(np.argmin(d))
    return int(df["episode"].iloc[i]), int(df["frame"].iloc[i])
