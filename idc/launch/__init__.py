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

from idc.errors import ConfigError

LAUNCHERS = ("local", "ray")


def launcher_name(cfg) -> str:
    """``cfg.launcher.name`` checked against :data:`LAUNCHERS` (a one-line :class:`ConfigError` otherwise)."""
    name = cfg.launcher.name
    if name not in LAUNCHERS:
        raise ConfigError(f"launcher.name='{name}' is not a launcher (valid: {', '.join(LAUNCHERS)})")
    return name


def uses_ray(cfg) -> bool:
    return launcher_name(cfg) == "ray"
