"""Evaluation figures in the style of the paper's Figs. 10–16, and an animated GIF per policy and scene.

Every function takes recorded traces (dicts from :func:`idc.eval.runner.run_chunk`: ``t`` (T,), ``pose``
(T, 3), ``velocity`` (T, 3), ``torque`` (T, 4), ``driving_force`` (T, 3), ``ped_dist`` (T, 4), ``ped_pos``
(T, N, 2), ``ped_mask`` (T, N), ``walls``, ``start``, ``goal``, radii, ``mode``, ``policy``) or the summary
table, and writes one PNG atomically (:func:`idc.io.save_figure`). matplotlib (Agg) is imported lazily;
the scene drawing and the time-gradient lines are :mod:`idc.report.plots`' helpers.

* :func:`trajectories` — Figs. 10a/11a: robot and pedestrian paths, time as colour gradient.
* :func:`velocities` — Figs. 10b/11b: v_X, v_Y over time.
* :func:`accelerations` — Fig. 12: a_X, a_Y at the common 0.4 s rate and |a| at the native step.
* :func:`acceleration_bars` — Fig. 13: mean and max |a| per policy with 95% CIs.
* :func:`torques` — Fig. 14: wheel torques and driving force (torque-driven robots).
* :func:`distances` — Fig. 15: centre distances to the 4 nearest pedestrians, 1.2 m and 0.5 m lines.
* :func:`closeups` — Fig. 16: close-ups of the closest human–robot interaction of several episodes.
* :func:`animation` — a GIF of one episode (matplotlib's PillowWriter).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from idc.io import atomic_path, save_figure
from idc.report import metrics
from idc.report.plots import draw_scene as _draw_scene
from idc.report.plots import gradient_line as _gradient_line
from idc.report.plots import pyplot as _plt

ROBOT_CMAP = "plasma"
COMFORT, INTIMATE = 1.2, 0.5  # m, Hall's personal/intimate boundaries used in Fig. 15


def _ped_colours(n: int):
    import matplotlib as mpl

    cmap = mpl.colormaps["tab20"]
    return [cmap(j % 20) for j in range(n)]


def _fade_cmap(colour):
    """Light (early) → full colour (late): the pedestrian's time gradient."""
    from matplotlib.colors import LinearSegmentedColormap, to_rgb

    c = np.array(to_rgb(colour))
    return LinearSegmentedColormap.from_list("fade", [0.2 * c + 0.8, c])


def _ped_segments(xy: np.ndarray, m: np.ndarray, jump: float = 0.5):
    """Index arrays of the continuous pieces of one pedestrian's track (split at respawns and absences)."""
    step = np.r_[False, np.hypot(*np.diff(xy, axis=0).T) > jump]
    seg_id = np.cumsum(step | ~m)
    return [np.flatnonzero(m & (seg_id == k)) for k in np.unique(seg_id[m])]


def _draw_episode(ax, tr: dict, t_window: tuple[float, float] | None = None, lw_robot: float = 3.0,
                  ped_alpha: float = 0.9, colourbar: bool = True, fig=None):
    plt = _plt()
    t = tr["t"]
    sel = np.ones(t.size, bool) if t_window is None else (t >= t_window[0]) & (t <= t_window[1])
    vmin, vmax = float(t.min()), float(max(t.max(), t.min() + 1e-6))
    _draw_scene(ax, tr["walls"])
    cols = _ped_colours(tr["ped_pos"].shape[1])
    for j in range(tr["ped_pos"].shape[1]):
        xy, m = tr["ped_pos"][:, j], tr["ped_mask"][:, j] & sel
        for idx in _ped_segments(xy, m):
            _gradient_line(ax, xy[idx], t[idx], _fade_cmap(cols[j]), 1.1, ped_alpha, vmin, vmax)
    xy = tr["pose"][sel, :2]
    lc = _gradient_line(ax, xy, t[sel], ROBOT_CMAP, lw_robot, 1.0, vmin, vmax)
    ax.add_patch(plt.Circle(xy[-1], tr["robot_radius"], fc="none", ec="k", lw=1.2))
    if t_window is None and tr["outcome"] == "collision":
        ax.plot(*xy[-1], "x", color="red", ms=11, mew=2.5, label="collision")
    if t_window is None:
        ax.plot(*tr["start"], "o", color="k", ms=7, label="start")
        ax.plot(*tr["goal"], "o", color="red", ms=7, label="goal")
    ax.set_aspect("equal")
    ax.autoscale_view()
    if colourbar and lc is not None and fig is not None:
        fig.colorbar(lc, ax=ax, label="time [s]", shrink=0.75, pad=0.02)
    return lc


def _grid(n: int, ncols: int, w: float, h: float):
    plt = _plt()
    ncols = max(1, min(ncols, n))
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()[:n]


def _title(tr: dict) -> str:
    return f"{tr['policy']} — episode {tr['episode']} ({tr['outcome']}, {tr['t'][-1]:.1f} s)"


def _save(fig, path) -> Path:
    out = save_figure(fig, path)
    _plt().close(fig)
    return out


# ------------------------------------------------------------------------------------------ Figs. 10-11
def trajectories(path, traces: Sequence[dict], scene_label: str) -> Path:
    """Figs. 10a/11a: one panel per policy, robot (thick, plasma) and pedestrians (thin, fading in)."""
    fig, axes = _grid(len(traces), 3, 5.6, 4.9)
    for ax, tr in zip(axes, traces):
        _draw_episode(ax, tr, fig=fig)
        ax.set_title(_title(tr), fontsize=9)
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
    for ax in axes:
        ax.legend(loc="best", fontsize=7)
    fig.suptitle(f"Trajectories of robot and pedestrians, {scene_label} (colour: time)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _time_panel(ax, tr: dict, ylabel: str, legend_loc: str | None = None) -> None:
    """The styling every time-series panel shares: the episode title, time axis, ``ylabel``, grid, legend."""
    ax.set_title(_title(tr), fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if legend_loc is not None:
        ax.legend(fontsize=7, ncol=3, loc=legend_loc)


def velocities(path, traces: Sequence[dict], scene_label: str) -> Path:
    """Figs. 10b/11b: world-frame velocity components and speed over time, one panel per policy."""
    fig, axes = _grid(len(traces), 2, 6.0, 2.8)
    for ax, tr in zip(axes, traces):
        v = tr["velocity"]
        drawstyle = "steps-post" if tr["mode"] == "adm" else "default"
        ax.plot(tr["t"], v[:, 0], lw=1.3, label="$v_X$", drawstyle=drawstyle)
        ax.plot(tr["t"], v[:, 1], lw=1.3, label="$v_Y$", drawstyle=drawstyle)
        ax.plot(tr["t"], np.hypot(v[:, 0], v[:, 1]), lw=1.0, color="0.5", ls="--", label="|v|",
                drawstyle=drawstyle)
        _time_panel(ax, tr, "velocity [m/s]", "lower right")
    fig.suptitle(f"Robot velocities, {scene_label}", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------ Figs. 12-13
def _acc_series(tr: dict, dt_log: float):
    t, v = tr["t"], tr["velocity"][:, :2]
    dt = float(np.median(np.diff(t))) if t.size > 1 else dt_log
    vl = metrics.resample(v, dt, dt_log)
    tl = t[0] + np.arange(len(vl)) * dt_log
    al = np.diff(vl, axis=0) / dt_log  # a_k over [t_k, t_k+1]
    an = np.hypot(*(np.diff(v, axis=0) / dt).T)
    return tl[:-1], al, t[:-1], an, dt


def accelerations(path, traces: Sequence[dict], scene_label: str, dt_log: float = 0.4) -> Path:
    """Fig. 12: a_X, a_Y at the common 0.4 s rate (steps) and |a| at the native step (thin grey)."""
    fig, axes = _grid(len(traces), 2, 6.0, 2.8)
    for ax, tr in zip(axes, traces):
        tl, al, tn, an, dt = _acc_series(tr, dt_log)
        if dt < dt_log - 1e-9:
            ax.plot(tn, an, lw=0.7, color="0.6", label=f"|a| at {dt:g} s")
        if len(tl):
            ax.step(np.r_[tl, tl[-1] + dt_log], np.r_[al[:, 0], al[-1, 0]], where="post", lw=1.3,
                    label=f"$a_X$ at {dt_log:g} s")
            ax.step(np.r_[tl, tl[-1] + dt_log], np.r_[al[:, 1], al[-1, 1]], where="post", lw=1.3,
                    label=f"$a_Y$ at {dt_log:g} s")
        _time_panel(ax, tr, "acceleration [m/s²]", "upper right")
    fig.suptitle(f"Robot accelerations, {scene_label}", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def acceleration_bars(path, summary, scenes: Sequence[str], labels: dict[str, str]) -> Path:
    """Fig. 13: run-averaged mean and max |a| at 0.4 s per policy, one panel per scene, 95% CI bars."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.2 * len(scenes), 3.8), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        g = summary[summary["scene"] == scene]
        x = np.arange(len(g))
        for k, (col, name, colour) in enumerate((("acc_mean_log", "mean |a|", "tab:blue"),
                                                  ("acc_max_log", "max |a|", "tab:red"))):
            m = g[f"{col}_mean"].to_numpy(float)
            err = np.stack([m - g[f"{col}_lo"].to_numpy(float), g[f"{col}_hi"].to_numpy(float) - m])
            bars = ax.bar(x + (k - 0.5) * 0.38, m, 0.38, yerr=np.nan_to_num(err), capsize=3, color=colour,
                          alpha=0.85, label=name)
            top = np.fmax(m, g[f"{col}_hi"].to_numpy(float))
            for b, val, y in zip(bars, m, top):
                if np.isfinite(val):
                    ax.text(b.get_x() + b.get_width() / 2, y * 1.02, f"{val:.2f}", ha="center", va="bottom",
                            fontsize=7)
        ax.margins(y=0.12)
        ax.set_xticks(x, list(g["policy"]), rotation=20)
        ax.set_ylabel("acceleration [m/s²]")
        ax.set_title(labels.get(scene, scene), fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Mean and maximum |acceleration| at 0.4 s (mean over runs, 95% CI)", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------ Fig. 14
def torques(path, tr: dict, scene_label: str) -> Path:
    """Fig. 14: (a) the four wheel torques with ±τ_max, (b) the world-frame driving force B(φ)τ."""
    plt = _plt()
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.5, 5.4), sharex=True)
    t = tr["t"]
    # FL/RR and FR/RL coincide in pure translation: the second of each pair is dashed so both show
    for j, (name, ls) in enumerate((("FL", "-"), ("FR", "-"), ("RL", "--"), ("RR", "--"))):
        a.plot(t, tr["torque"][:, j], lw=1.5 if ls == "-" else 1.2, ls=ls, label=f"τ {name}")
    for s in (1, -1):
        a.axhline(s * tr["tau_max"], ls="--", lw=0.8, color="0.4")
    a.set_ylabel("wheel torque [N·m]")
    a.set_title(f"(a) wheel torques — {_title(tr)}", fontsize=9)
    a.legend(fontsize=7, ncol=4)
    a.grid(alpha=0.3)
    F = tr["driving_force"]
    b.plot(t, F[:, 0], lw=1.3, label="$F_X$")
    b.plot(t, F[:, 1], lw=1.3, label="$F_Y$")
    b.set_ylabel("driving force [N]")
    b.set_xlabel("time [s]")
    h, lab = b.get_legend_handles_labels()
    if np.abs(F[:, 2]).max() > 1e-3:  # a yaw moment worth showing (zero under the yaw-free projection)
        ax2 = b.twinx()
        ax2.plot(t, F[:, 2], lw=0.9, color="0.5", ls=":", label="$M_z$")
        ax2.set_ylabel("yaw moment [N·m]", color="0.4")
        h2, l2 = ax2.get_legend_handles_labels()
        h, lab = h + h2, lab + l2
        b.set_title("(b) driving force B(φ)τ (world frame) and yaw moment", fontsize=9)
    else:
        b.set_title("(b) driving force B(φ)τ (world frame); yaw moment M_z ≡ 0", fontsize=9)
    b.legend(h, lab, fontsize=7, ncol=3)
    b.grid(alpha=0.3)
    fig.suptitle(f"Wheel torques and driving force, {scene_label}", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------ Fig. 15
def distances(path, traces: Sequence[dict], scene_label: str) -> Path:
    """Fig. 15: centre distances to the 4 nearest pedestrians (points), comfortable 1.2 m and intimate
    0.5 m lines, and the contact distance r_R + r_P."""
    fig, axes = _grid(len(traces), 2, 6.0, 2.9)
    for ax, tr in zip(axes, traces):
        t, d = tr["t"], np.where(tr["ped_dist"] >= 99, np.nan, tr["ped_dist"])
        for j in range(d.shape[1]):
            ax.plot(t, d[:, j], ".", ms=1.8, label=f"{j + 1}{'st' if j == 0 else 'nd' if j == 1 else 'rd' if j == 2 else 'th'} nearest")
        ax.axhline(COMFORT, color="tab:blue", ls="--", lw=1.0, label="comfortable 1.2 m")
        ax.axhline(INTIMATE, color="tab:red", ls="--", lw=1.0, label="intimate 0.5 m")
        ax.axhline(tr["robot_radius"] + tr["ped_radius"], color="k", ls=":", lw=0.9, label="contact r_R + r_P")
        ax.set_ylim(0, min(8.0, np.nanmax(d) + 0.5) if np.isfinite(np.nanmax(d)) else 8.0)
        _time_panel(ax, tr, "centre distance [m]")
    h, lab = axes[0].get_legend_handles_labels()
    fig.suptitle(f"Distances to the four nearest pedestrians, {scene_label}", fontsize=11)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.legend(h, lab, loc="lower center", ncol=7, fontsize=7.5, markerscale=5, frameon=False)
    return _save(fig, path)


# ------------------------------------------------------------------------------------------ Fig. 16
def closeups(path, traces: Sequence[dict], scene_label: str, half_window: float = 3.0,
             radius: float = 3.5) -> Path:
    """Fig. 16: per episode, ±``half_window`` s around the closest approach, zoomed to ``radius`` m;
    the robot (plasma) and the pedestrians near it, with bodies drawn at the closest instant."""
    plt = _plt()
    fig, axes = _grid(len(traces), 4, 3.9, 3.9)
    for ax, tr in zip(axes, traces):
        d = np.where(tr["ped_dist"] >= 99, np.inf, tr["ped_dist"])[:, 0]
        k = int(np.argmin(d))
        tk = float(tr["t"][k])
        _draw_episode(ax, tr, (tk - half_window, tk + half_window), lw_robot=2.5, colourbar=False)
        c = tr["pose"][k, :2]
        ax.add_patch(plt.Circle(c, tr["robot_radius"], fc="0.2", alpha=0.35, ec="k"))
        P, M = tr["ped_pos"][k], tr["ped_mask"][k]
        cols = _ped_colours(P.shape[0])
        for j in np.flatnonzero(M):
            ax.add_patch(plt.Circle(P[j], tr["ped_radius"], fc=cols[j], alpha=0.5, ec=cols[j]))
        ax.set_xlim(c[0] - radius, c[0] + radius)
        ax.set_ylim(c[1] - radius, c[1] + radius)
        ax.set_title(f"ep {tr['episode']} ({tr['outcome']}): d_min {d[k]:.2f} m at {tk:.1f} s", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{traces[0]['policy']}: closest human–robot interactions, {scene_label} "
                 f"(±{half_window:g} s; bodies at the closest instant)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------ GIF
def animation(path, tr: dict, scene_label: str, frame_dt: float = 0.2, fps: int = 10, dpi: int = 80,
              trail_s: float = 1.5) -> Path:
    """An animated GIF of one episode: robot and pedestrian bodies, the robot's whole trail and the
    pedestrians' last ``trail_s`` seconds, the clock; the last frame is held for one second."""
    plt = _plt()
    from matplotlib.animation import FuncAnimation, PillowWriter

    t = tr["t"]
    # the latest sample at or before each frame time: real-time pacing even when the log is coarser than a
    # frame (the point mass logs every 0.4 s)
    grid = np.arange(t[0], t[-1] + 1e-9, frame_dt)
    frames = (np.searchsorted(t, grid + 1e-9, side="right") - 1).clip(0, t.size - 1)
    if frames[-1] != t.size - 1:
        frames = np.r_[frames, t.size - 1]
    xmin, ymin = tr["walls"].reshape(-1, 2).min(0)
    xmax, ymax = tr["walls"].reshape(-1, 2).max(0)
    w = 6.0
    fig, ax = plt.subplots(figsize=(w, w * (ymax - ymin) / (xmax - xmin) * 0.96 / 0.91 + 0.1))
    _draw_scene(ax, tr["walls"])
    ax.plot(*tr["start"], "o", color="k", ms=6)
    ax.plot(*tr["goal"], "*", color="red", ms=12)
    ax.set_xlim(xmin - 0.3, xmax + 0.3)
    ax.set_ylim(ymin - 0.3, ymax + 0.3)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.93)
    cols = _ped_colours(tr["ped_pos"].shape[1])
    peds = [plt.Circle((np.nan, np.nan), tr["ped_radius"], fc=c, alpha=0.8, ec="k", lw=0.4) for c in cols]
    trails = [ax.plot([], [], color=c, lw=1.0, alpha=0.6)[0] for c in cols]
    n_trail = max(1, round(trail_s / max(float(np.median(np.diff(t))) if t.size > 1 else 1.0, 1e-9)))
    for p in peds:
        ax.add_patch(p)
    robot = plt.Circle(tuple(tr["pose"][0, :2]), tr["robot_radius"], fc="tab:purple", ec="k", lw=1.0)
    ax.add_patch(robot)
    (trail,) = ax.plot([], [], color="tab:purple", lw=1.5, alpha=0.7)
    title = ax.set_title("", fontsize=9)

    def draw(k):
        robot.center = tuple(tr["pose"][k, :2])
        k0 = max(0, k - n_trail)
        for j, (p, ln) in enumerate(zip(peds, trails)):
            p.center = tuple(tr["ped_pos"][k, j]) if tr["ped_mask"][k, j] else (np.nan, np.nan)
            xy = tr["ped_pos"][k0: k + 1, j]
            jump = np.flatnonzero(np.hypot(*np.diff(xy, axis=0).T) > 0.5)
            xy = xy[jump[-1] + 1:] if jump.size else xy  # no trail across a respawn
            ln.set_data(xy[:, 0], xy[:, 1])
        trail.set_data(tr["pose"][: k + 1, 0], tr["pose"][: k + 1, 1])
        end = f" — {tr['outcome']}" if k == t.size - 1 else ""
        title.set_text(f"{tr['policy']}, {scene_label}, episode {tr['episode']}: t = {t[k]:5.1f} s{end}")
        return [robot, trail, title, *peds, *trails]

    anim = FuncAnimation(fig, draw, frames=list(frames) + [frames[-1]] * int(fps), blit=False)
    path = Path(path)
    with atomic_path(path) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------ density stress test
def density(path, summary, scene: str, policies: Sequence[str]) -> Path:
    """Completion against the number of pedestrians (blind crowd in ``scene``, cells ``scene@n``), one line
    per policy with its Wilson 95% band."""
    plt = _plt()
    g = summary[(summary["condition"] == "blind") & summary["scene"].str.startswith(f"{scene}@")].copy()
    g["n_ped"] = g["scene"].str.split("@").str[1].astype(int)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for pol in policies:
        h = g[g["policy"] == pol].sort_values("n_ped")
        if h.empty:
            continue
        x = h["n_ped"].to_numpy()
        (line,) = ax.plot(x, 100 * h["completion_rate"], "o-", lw=1.6, label=pol)
        ax.fill_between(x, 100 * h["completion_rate_lo"], 100 * h["completion_rate_hi"], color=line.get_color(),
                        alpha=0.15)
    ax.set_xlabel("pedestrians")
    ax.set_ylabel("completion [%]")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Density stress test: blind crowd in {scene} (Wilson 95% bands)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
