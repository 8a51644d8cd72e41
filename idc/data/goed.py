"""Goal-oriented expert demonstrations (GOED) from ZARA tracks, MODEL.md §8.6.

For every pedestrian with at least ``min_frames`` rows and a net displacement of at least
``min_displacement`` metres (the "target agents"), each annotated step t becomes one expert row:

* goal g = the last annotated position p_T [Q];
* velocity v_t = (p_t − p_{t−1}) / dt, forward difference (p_1 − p_0) / dt at t = 0 — the same rule for
  the target and for every neighbour (a neighbour with a single row gets velocity 0);
* σ_t = :func:`idc.envs.observation.social_features` (24-D, raw metres and m/s), with the neighbours being
  all other pedestrians present at the same frame, whether or not they are target agents;
* expert action a_t = (p_{t+1} − p_t) / dt, the velocity that reaches the next annotated position.

**The last frame T of every track is dropped**: it has no action, and the goal is absorbing with zero reward
in the CIIRL loop (§8.7), so it is never a decision state. A track of n rows gives n − 1 rows, steps
0 … n − 2, and p_{t+1} = p_t + a_t·dt holds on every row (the terminal state is (goal_x, goal_y)).

Rows carry ``split = "train"`` until :func:`split_by_pedestrian` assigns ``"val"`` to a seeded subset of
pedestrians.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from idc.envs.observation import EPISODE_STRIDE, SOCIAL_LAYOUT, nearest_k, social_features

FEATURE_COLUMNS = tuple(f"f{i:02d}" for i in range(SOCIAL_LAYOUT.dim))
GOED_COLUMNS = ("scene", "ped", "episode", "step", "frame", "t", "x", "y", "goal_x", "goal_y",
                *FEATURE_COLUMNS, "action_vx", "action_vy", "split")
#: scene → integer code; ``episode = code * EPISODE_STRIDE + ped`` is unique over scenes.
SCENE_CODES = {"eth": 1, "eth_train": 2, "eth_val": 3, "zara01": 4, "zara01_train": 5, "zara01_val": 6,
               "zara02": 7, "zara02_train": 8, "zara02_val": 9, "zara03": 10, "hotel": 11, "univ": 12}

BoundaryFn = Callable[[np.ndarray], np.ndarray]


def fit_walkable_box(tracks: pd.DataFrame, pad: float = 0.2) -> tuple[float, float, float, float]:
    """Walkable box (xmin, ymin, xmax, ymax) in m: min/max of all annotated positions ± ``pad`` (§8.6)."""
    x, y = tracks["x"].to_numpy(), tracks["y"].to_numpy()
    if x.size == 0:
        raise ValueError("fit_walkable_box: no positions")
    return (float(x.min() - pad), float(y.min() - pad), float(x.max() + pad), float(y.max() + pad))


def box_boundary(box: tuple[float, float, float, float]) -> BoundaryFn:
    """A ``boundary_fn`` for an axis-aligned box: pos (M, 2) → (d₊X, d₋X, d₊Y, d₋Y) (M, 4) in m, ≥ 0."""
    xmin, ymin, xmax, ymax = map(float, box)

    def fn(pos: np.ndarray) -> np.ndarray:
        pos = np.asarray(pos, dtype=np.float64)
        d = np.stack([xmax - pos[:, 0], pos[:, 0] - xmin, ymax - pos[:, 1], pos[:, 1] - ymin], axis=1)
        return np.maximum(d, 0.0)

    return fn


def _frame_step(tracks: pd.DataFrame) -> int:
    step = tracks.attrs.get("frame_step")
    if step:
        return int(step)
    tr = tracks.sort_values(["ped", "frame"], kind="stable")
    d = np.diff(tr["frame"].to_numpy())[tr["ped"].to_numpy()[1:] == tr["ped"].to_numpy()[:-1]]
    if d.size == 0:
        raise ValueError("cannot infer the frame step: no pedestrian has two rows")
    vals, cnt = np.unique(d, return_counts=True)
    return int(vals[np.argmax(cnt)])


def build_goed(tracks: pd.DataFrame, scene: str, dt: float, boundary_fn: BoundaryFn, min_frames: int = 8,
               min_displacement: float = 2.0, scene_code: int | None = None) -> pd.DataFrame:
    """Expert rows of one scene, columns :data:`GOED_COLUMNS` (see the module docstring).

    Args:
        tracks: one scene's tracks as from :func:`idc.data.ethucy.read_trajectories` (frame, ped, x, y);
            every track must be contiguous (one frame step between consecutive rows).
        scene: scene name, stored in column ``scene``; selects ``scene_code`` from :data:`SCENE_CODES`.
        dt: seconds per frame step (0.4 s for ZARA).
        boundary_fn: pos (M, 2) → (M, 4) distances [m] along +X, −X, +Y, −Y (e.g. :func:`box_boundary`).
        min_frames: minimum number of rows of a target agent; min_displacement: minimum ‖p_T − p_0‖ [m].
        scene_code: episode-id prefix, required for scenes not in :data:`SCENE_CODES`.
    Returns:
        One row per (target agent, step t < T): ids, ``t = frame / frame_step · dt`` [s], position and goal
        [m], raw σ in ``f00``–``f23`` (:data:`idc.envs.observation.SOCIAL_LAYOUT` order) and the expert
        action [m/s]; ``split`` is ``"train"``. Sorted by (ped, step).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive, got {dt!r}")
    if scene_code is None:
        if scene not in SCENE_CODES:
            raise ValueError(f"no episode code for scene {scene!r}; pass scene_code")
        scene_code = SCENE_CODES[scene]
    missing = {"frame", "ped", "x", "y"} - set(tracks.columns)
    if missing:
        raise ValueError(f"tracks lack columns {sorted(missing)}")
    step = _frame_step(tracks)
    tr = tracks.sort_values(["ped", "frame"], kind="stable")
    ped = tr["ped"].to_numpy(np.int64)
    frame = tr["frame"].to_numpy(np.int64)
    pos = tr[["x", "y"]].to_numpy(np.float64)
    n = ped.size
    if n == 0:
        raise ValueError("tracks are empty")
    if ped.max() >= EPISODE_STRIDE or ped.min() < 0:
        raise ValueError(f"pedestrian ids must lie in [0, {EPISODE_STRIDE})")
    first = np.r_[True, ped[1:] != ped[:-1]]
    last = np.r_[ped[1:] != ped[:-1], True]
    bad = np.flatnonzero(~first[1:] & (np.diff(frame) != step))
    if bad.size:
        i = bad[0] + 1
        raise ValueError(f"track of pedestrian {ped[i]} is not contiguous: frame {frame[i - 1]} to "
                         f"{frame[i]} (step {step})")

    # per-row velocity: backward difference, forward difference on each track's first row
    vel = np.zeros_like(pos)
    vel[1:] = (pos[1:] - pos[:-1]) / dt
    fwd = first & ~last
    vel[fwd] = (pos[np.flatnonzero(fwd) + 1] - pos[fwd]) / dt
    vel[first & last] = 0.0

    # per-track start, length, goal
    starts = np.flatnonzero(first)
    ends = np.flatnonzero(last)
    lengths = ends - starts + 1
    track_of_row = np.cumsum(first) - 1
    disp = np.hypot(*(pos[ends] - pos[starts]).T)
    keep_track = (lengths >= min_frames) & (disp >= min_displacement)
    rows = np.flatnonzero(keep_track[track_of_row] & ~last)  # expert rows: kept tracks, not the last frame

    # neighbours: a (frames, slots) table of everyone present per frame
    uframes, fidx = np.unique(frame, return_inverse=True)
    by_frame = np.lexsort((ped, fidx))
    counts = np.bincount(fidx, minlength=uframes.size)
    kmax = int(counts.max())
    slot = np.empty(n, dtype=np.int64)
    slot[by_frame] = np.arange(n) - np.repeat(np.cumsum(counts) - counts, counts)
    s_pos = np.full((uframes.size, kmax, 2), np.nan)
    s_vel = np.full((uframes.size, kmax, 2), np.nan)
    s_ped = np.full((uframes.size, kmax), -1, dtype=np.int64)
    s_pos[fidx, slot], s_vel[fidx, slot], s_ped[fidx, slot] = pos, vel, ped

    f = fidx[rows]
    others_mask = (s_ped[f] >= 0) & (s_ped[f] != ped[rows, None])
    goal = pos[ends[track_of_row[rows]]]
    p = pos[rows]
    sigma = social_features(p, vel[rows], goal, np.asarray(boundary_fn(p), dtype=np.float64),
                            s_pos[f], s_vel[f], others_mask)
    action = (pos[rows + 1] - p) / dt

    out = pd.DataFrame({
        "scene": pd.Series([scene] * rows.size, dtype="str"),
        "ped": ped[rows], "episode": scene_code * EPISODE_STRIDE + ped[rows],
        "step": rows - starts[track_of_row[rows]], "frame": frame[rows], "t": frame[rows] / step * dt,
        "x": p[:, 0], "y": p[:, 1], "goal_x": goal[:, 0], "goal_y": goal[:, 1],
        **{c: sigma[:, j] for j, c in enumerate(FEATURE_COLUMNS)},
        "action_vx": action[:, 0], "action_vy": action[:, 1],
        "split": pd.Series(["train"] * rows.size, dtype="str"),
    })
    out = out.astype({"ped": np.int64, "episode": np.int64, "step": np.int64, "frame": np.int64})
    out.attrs.update(dt=float(dt), frame_step=step, feature_layout=SOCIAL_LAYOUT.version)
    return out


def split_by_pedestrian(df: pd.DataFrame, val_fraction: float, seed: int) -> pd.DataFrame:
    """Copy of ``df`` with ``split`` = ``"val"`` for a seeded ``round(val_fraction · n)`` of its n
    (scene, ped) pairs and ``"train"`` for the rest; every row of one pedestrian gets the same split.

    Deterministic for a given seed and set of pedestrians (pairs are sorted before drawing with
    ``np.random.default_rng(seed)``).
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    pairs = df[["scene", "ped"]].drop_duplicates().sort_values(["scene", "ped"]).reset_index(drop=True)
    n_val = round(val_fraction * len(pairs))
    chosen = np.random.default_rng(seed).choice(len(pairs), size=n_val, replace=False)
    val = pairs.iloc[np.sort(chosen)]
    key = pd.MultiIndex.from_frame(df[["scene", "ped"]])
    is_val = key.isin(pd.MultiIndex.from_frame(val))
    out = df.copy()
    out["split"] = pd.Series(np.where(is_val, "val", "train"), index=out.index, dtype="str")
    return out


def _speed_stats(v: np.ndarray) -> dict[str, float]:
    if v.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def goed_summary(df: pd.DataFrame) -> dict:
    """Counts per scene and in total, and expert speed ‖a‖ statistics [m/s]; JSON-serialisable."""
    speed = np.hypot(df["action_vx"].to_numpy(), df["action_vy"].to_numpy())

    def block(mask: np.ndarray) -> dict:
        sub = df[mask]
        return {"pedestrians": int(sub[["scene", "ped"]].drop_duplicates().shape[0]),
                "rows": len(sub),
                "val_pedestrians": int(sub.loc[sub["split"] == "val", ["scene", "ped"]]
                                       .drop_duplicates().shape[0]),
                "val_rows": int((sub["split"] == "val").sum()),
                "speed": _speed_stats(speed[mask])}

    scenes = {str(s): block((df["scene"] == s).to_numpy()) for s in sorted(df["scene"].unique())}
    return {"scenes": scenes, "total": block(np.ones(len(df), dtype=bool))}


def plot_goed_frame(tracks: pd.DataFrame, df: pd.DataFrame, scene: str, episode: int, frame: int,
                    path: str | Path, box: tuple[float, float, float, float] | None = None) -> Path:
    """Draw one GOED frame like the paper's Fig. 4 and save it to ``path`` (PNG, Agg); return the path.

    Shows the target agent of ``episode`` at ``frame`` with its track, goal and the four boundary rays of
    σ, its 4 nearest neighbours (as σ sees them) with their tracks and goals (last positions), everyone
    else present as grey dots, and the walkable box (``box``, default :func:`fit_walkable_box`).
    ``tracks`` is that scene's track table.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    sel = df[(df["scene"] == scene) & (df["episode"] == episode) & (df["frame"] == frame)]
    if len(sel) != 1:
        raise ValueError(f"no GOED row for scene {scene!r}, episode {episode}, frame {frame}")
    row = sel.iloc[0]
    me = int(row["ped"])
    box = fit_walkable_box(tracks) if box is None else box
    now = tracks[(tracks["frame"] == frame) & (tracks["ped"] != me)]
    p = np.array([[row["x"], row["y"]]])
    idx, dist = nearest_k(p, now[["x", "y"]].to_numpy()[None], np.ones((1, len(now)), bool))
    nbrs = [int(now["ped"].iloc[i]) for i in idx[0] if i >= 0]

    fig = Figure(figsize=(7, 6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.add_patch(Rectangle(box[:2], box[2] - box[0], box[3] - box[1], fill=False, ec="tab:cyan", lw=2,
                           label="walkable box"))
    ax.scatter(now["x"], now["y"], s=12, c="0.7", label="other pedestrians")
    colours = ["tab:orange", "tab:green", "tab:purple", "tab:brown"]
    for k, (q, c) in enumerate(zip(nbrs, colours)):
        tq = tracks[tracks["ped"] == q].sort_values("frame")
        cur = tq[tq["frame"] == frame]
        ax.plot(tq["x"], tq["y"], "-", c=c, lw=1, alpha=0.7)
        ax.plot(cur["x"], cur["y"], "o", c=c, label=f"neighbour {k + 1} (ped {q}, {dist[0, k]:.2f} m)")
        ax.plot(tq["x"].iloc[-1], tq["y"].iloc[-1], "x", c=c, ms=8)
    tm = tracks[tracks["ped"] == me].sort_values("frame")
    ax.plot(tm["x"], tm["y"], "-", c="tab:red", lw=1.5)
    ax.plot(row["x"], row["y"], "o", c="tab:red", ms=9, label=f"target (ped {me})")
    ax.plot(row["goal_x"], row["goal_y"], "*", c="tab:red", ms=14, label="target goal")
    x, y = row["x"], row["y"]
    for (dx, dy), col in zip([(1, 0), (-1, 0), (0, 1), (0, -1)], FEATURE_COLUMNS[2:6]):
        ax.plot([x, x + dx * row[col]], [y, y + dy * row[col]], ":", c="tab:cyan", lw=1)
    ax.arrow(x, y, row["action_vx"], row["action_vy"], color="tab:red", width=0.03,
             length_includes_head=True)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"GOED {scene}, episode {episode}, frame {frame} (t = {row['t']:.1f} s)")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    return path
