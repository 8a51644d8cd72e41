"""Batched pedestrian crowds, one file per model: the TE random walk (:mod:`.random_walk`) and the social
force model (:mod:`.social_force`) (MODEL.md §10.1, §10.2, §11.2); the base class in :mod:`.base`.

Interface (every crowd kind; a new kind such as ``"zara_replay"`` subclasses :class:`Crowd`, sets
``kind`` and ``Params``, implements ``_reset_env`` and ``step``, and registers itself in ``CROWD_KINDS``):

===============  ===========  ==================================================================
attribute        shape        meaning
===============  ===========  ==================================================================
``n``            int          pedestrians per env
``radius``       float        body radius r_P [m] (0.25)
``dt``           float        pedestrian update period Δt_p [s] (0.05, MODEL.md §11.2)
``pos``          (B, n, 2)    positions [m], world frame
``vel``          (B, n, 2)    velocities [m/s]; constant between updates, so
                              ``positions_at(t) = pos + vel·t`` is exact for 0 ≤ t ≤ dt
``active``       (B, n) bool  pedestrian present (always True after ``reset`` for these two kinds)
``goal``         (B, n, 2)    current goal [m] (NaN for the random walk, which has none)
``respawns``     (B, n) int   respawn / goal-reached events since the env's last reset
===============  ===========  ==================================================================

``reset(env_ids, rngs, avoid=None)`` re-initialises the envs ``env_ids``; ``avoid`` (len(env_ids), K, 2) are
points (robot start and goal) that spawns keep ``robot_clearance`` (1.5 m) away from.
``step(env_ids, rngs, robot_pos=None, robot_vel=None)`` advances those envs by one Δt_p. ``rngs`` is the full
list of B ``np.random.Generator`` (env i draws only from ``rngs[i]``); ``robot_pos`` / ``robot_vel`` are full
(B, 2) arrays indexed by env id: respawns also keep clear of the robot's current position, and the social
force crowd with ``robot_visible=True`` treats the robot as an extra repulsive agent of radius r_R.

Determinism: the same generator states give bit-identical arrays, and an env's trajectory does not depend on
which other envs are stepped with it (all numerics are per-env elementwise or reductions over the env's own
pedestrians). There are no Python loops over pedestrians or pairs; the only loops run over envs where an
env's own generator must be drawn from, and over the 5 SFM substeps.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from idc.sim.crowd.base import DT_PED, Crowd
from idc.sim.crowd.random_walk import RandomWalkCrowd, RandomWalkParams
from idc.sim.crowd.social_force import SFMParams, SocialForceCrowd, sf_env, sf_update
from idc.sim.scene import Scene

__all__ = ["CROWD_KINDS", "DT_PED", "Crowd", "RandomWalkCrowd", "RandomWalkParams", "SFMParams", "SocialForceCrowd",
           "make_crowd", "sf_env", "sf_update"]

CROWD_KINDS: dict[str, type[Crowd]] = {c.kind: c for c in (RandomWalkCrowd, SocialForceCrowd)}
_ALIASES = {"sfm_v0": "v0", "sfm_v0_random": "v0_random", "sfm_lambda": "anisotropy"}


def make_crowd(kind: str, scene: Scene, n: int, batch_size: int, /, **params: Any) -> Crowd:
    """Crowd of ``kind`` ("random_walk", "social_force", or any kind registered in ``CROWD_KINDS``).

    ``params`` are fields of the kind's ``Params`` dataclass; the config-file names ``sfm_v0``,
    ``sfm_v0_random``, ``sfm_lambda`` are accepted as aliases, and a "kind" key or random-walk fields
    passed to the social force crowd (its config group inherits the random-walk group) are ignored.
    ``robot_visible`` is accepted by both kinds (the random walk never reacts to the robot).
    """
    kind = str(getattr(kind, "value", kind))  # accepts str enums such as idc.config.CrowdKind
    if "kind" in params and str(getattr(params["kind"], "value", params["kind"])) != kind:
        raise ValueError(f"crowd kind {kind!r} given with parameters of kind {params['kind']!r}")
    if kind not in CROWD_KINDS:
        raise ValueError(f"unknown crowd kind {kind!r}; choose one of {sorted(CROWD_KINDS)}")
    cls = CROWD_KINDS[kind]
    names = {f.name for f in fields(cls.Params)}
    if cls is RandomWalkCrowd:
        aliases, ignorable = {}, {"kind", "robot_visible", *_ALIASES}
    else:
        aliases, ignorable = _ALIASES, {"kind", "robot_visible", *(f.name for f in fields(RandomWalkParams))}
    kw, unknown = {}, []
    for key, val in params.items():
        key = aliases.get(key, key)
        if key in names:
            kw[key] = val
        elif key not in ignorable:
            unknown.append(key)
    if unknown:
        raise TypeError(f"unknown {kind} crowd parameters {unknown}; valid: {sorted(names)}")
    return cls(scene, n, batch_size, cls.Params(**kw))
