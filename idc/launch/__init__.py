"""Where parallel work runs (``launcher`` config group, conf/launcher/*.yaml).

* ``launcher=local`` (default): evaluation chunks over a process pool on this machine
  (:mod:`idc.eval.parallel`, ``eval.workers``), training seeds one after the other (:mod:`idc.stages.sweep`).
* ``launcher=ray``: the same work units as Ray tasks on a Ray cluster (:mod:`idc.launch.ray_backend`); a
  local cluster started in this process when ``launcher.ray.address`` is null. Optional extra:
  ``pip install 'idc[ray]'``. docs/RAY.md maps it to a real cluster.

A work unit's result depends only on its inputs (the config and its seeds), never on where it ran, so every
launcher gives the same results.
"""

from __future__ import annotations

import multiprocessing as mp

from idc.errors import ConfigError

LAUNCHERS = ("local", "ray")

#: what the project's forkserver imports once, before forking any child (evaluation workers, the IRL env
#: worker): the simulator, torch, torchrl and matplotlib, so that a child starts in a fraction of a second
#: instead of importing them again (~10 s here). One list for every caller, since a forkserver is started
#: once per process and takes the preload list of its first start.
FORKSERVER_PRELOAD = ["idc.eval.runner", "idc.params", "idc.report.figures", "idc.algos.irl.ciirl"]


def process_context():
    """The ``forkserver`` multiprocessing context of every child process of the project: safe with torch
    whatever threads the parent has started (unlike ``fork``), cheap to start after the first child (unlike
    ``spawn``). Like ``spawn``, it runs a script's top level again in the child, so a script that starts
    children must do so under ``if __name__ == "__main__":``."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(FORKSERVER_PRELOAD)  # only takes effect before the server's first start
    return ctx


def progress_bar(label: str, unit: str = "episodes"):
    """The rich progress bar of every launcher's work units (bar, done/total ``unit``, elapsed, ETA)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn(f"[bold]{label}[/bold] {{task.description}}"), BarColumn(),
                    MofNCompleteColumn(), TextColumn(unit), TimeElapsedColumn(), TextColumn("ETA"),
                    TimeRemainingColumn(), transient=True)


def launcher_name(cfg) -> str:
    """``cfg.launcher.name`` checked against :data:`LAUNCHERS` (a one-line :class:`ConfigError` otherwise)."""
    name = cfg.launcher.name
    if name not in LAUNCHERS:
        raise ConfigError(f"launcher.name='{name}' is not a launcher (valid: {', '.join(LAUNCHERS)})")
    return name


def uses_ray(cfg) -> bool:
    return launcher_name(cfg) == "ray"
