"""The figures. matplotlib with the Agg backend, imported lazily; every figure is written atomically.

Style follows the paper's figures: trajectories with time as a colour gradient (Figs. 10-11, 14), velocity
and torque curves (Figs. 12-13, 16).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from idc.io import save_figure


def pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def curve_marker(n_points: int, most: int = 30) -> str | None:
    """The marker of a curve of ``n_points``: dots on a short curve (a lone point draws no line, so a
    one-iteration run would look empty), none on a long one."""
    return "o" if n_points <= most else None


def draw_scene(ax, walls: np.ndarray) -> None:
    for seg in walls:
        ax.plot(seg[:, 0], seg[:, 1], color="0.15", lw=2.0, solid_capstyle="round")


def gradient_line(ax, xy: np.ndarray, t: np.ndarray, cmap: str, lw: float, alpha: float = 1.0,
                   vmin: float | None = None, vmax: float | None = None):
    from matplotlib.collections import LineCollection

    if len(xy) < 2:
        return None
    segs = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(segs, cmap=cmap, linewidths=lw, alpha=alpha)
    lc.set_array(t[:-1])
    lc.set_clim(vmin if vmin is not None else t.min(), vmax if vmax is not None else t.max())
    ax.add_collection(lc)
    return lc


def trajectory_figure(path: str | Path, walls: np.ndarray, robot_xy: np.ndarray, t: np.ndarray,
                      ped_xy: np.ndarray | None = None, ped_mask: np.ndarray | None = None,
                      start=None, goal=None, title: str = "", robot_radius: float = 0.36,
                      ped_radius: float = 0.25) -> Path:
    """Robot path (thick, colour = time) and pedestrian tracks (thin, same time colour scale).

    Args:
        robot_xy: (T, 2); t: (T,) seconds; ped_xy: (T, N, 2); ped_mask: (T, N) bool.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    draw_scene(ax, walls)
    vmin, vmax = float(t.min()), float(max(t.max(), t.min() + 1e-6))
    if ped_xy is not None:
        mask = np.ones(ped_xy.shape[:2], bool) if ped_mask is None else ped_mask
        for j in range(ped_xy.shape[1]):
            # split a track where the pedestrian respawned (a jump) or was absent
            xy, m = ped_xy[:, j], mask[:, j]
            jump = np.r_[False, np.hypot(*np.diff(xy, axis=0).T) > 0.5]
            seg_id = np.cumsum(jump | ~m)
            for k in np.unique(seg_id[m]):
                sel = m & (seg_id == k)
                gradient_line(ax, xy[sel], t[sel], "viridis", 0.9, 0.45, vmin, vmax)
            last = np.flatnonzero(m)
            if last.size:
                ax.add_patch(plt.Circle(xy[last[-1]], ped_radius, fc="none", ec="0.4", lw=0.8))
    lc = gradient_line(ax, robot_xy, t, "viridis", 3.2, 1.0, vmin, vmax)
    ax.add_patch(plt.Circle(robot_xy[-1], robot_radius, fc="none", ec="crimson", lw=1.5))
    if start is not None:
        ax.plot(*start, marker="s", color="tab:blue", ms=9, label="start")
    if goal is not None:
        ax.plot(*goal, marker="*", color="crimson", ms=15, label="goal")
    if lc is not None:
        fig.colorbar(lc, ax=ax, label="time [s]", shrink=0.8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    out = save_figure(fig, path)
    plt.close(fig)
    return out


def curves_figure(path: str | Path, t: np.ndarray, series: dict[str, np.ndarray], ylabel: str,
                  title: str = "", hlines: dict[str, float] | None = None) -> Path:
    """Several time series on one axis (e.g. vx, vy; or the four wheel torques)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for name, y in series.items():
        ax.plot(t, y, lw=1.4, label=name)
    for name, y in (hlines or {}).items():
        ax.axhline(y, ls="--", lw=0.9, color="0.4")
        ax.text(t[0], y, f" {name}", va="bottom", fontsize=8, color="0.3")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=min(4, len(series)))
    out = save_figure(fig, path)
    plt.close(fig)
    return out


def band_figure(path: str | Path, series: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                xlabel: str, ylabel: str, title: str = "", ylim: tuple[float, float] | None = None) -> Path:
    """One line per label with a shaded band, e.g. the IQM over seeds of an evaluation curve and its 95 % CI.

    Args:
        series: label -> (x, y, lo, hi), four arrays of the same length (points).
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for name, (x, y, lo, hi) in series.items():
        (line,) = ax.plot(x, y, lw=1.6, label=name, marker=curve_marker(len(x)), ms=4)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = save_figure(fig, path)
    plt.close(fig)
    return out
