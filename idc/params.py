"""Config → parameter objects: the one place where the simulator's settings are read from a :class:`Config`.

Physics (robot models, crowds, scene) and the env layer (:mod:`idc.envs`) take parameter objects and plain
values only; they import nothing from :mod:`idc.config`. The stages (and the stage-level algorithms in
:mod:`idc.algos`, which receive the typed config) build the simulator through the functions here, once, at
construction. Torch-free, so process-pool workers (evaluation) start fast.

Nothing here composes config: a config section for another scene or crowd (``env.train_scenes``, the
evaluation scenes, the IRL's GOED-replay envs) is composed by the stage (:mod:`idc.stages.sections`) and
handed in as part of a :class:`Config`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from idc.envs import rewards
from idc.envs.nav_core import NavSettings, NavSim
from idc.sim import crowd as crowd_models
from idc.sim import fmwr, point_mass
from idc.sim import scene as scene_mod

__all__ = ["fmwr_params", "make_crowd", "make_replay", "make_scene", "make_sim", "point_mass_params",
           "replay_targets", "reward_weights", "settings"]


def fmwr_params(cfg) -> fmwr.FMWRParams:
    r = cfg.robot
    return fmwr.FMWRParams(m_b=r.m_b, m_w=r.m_w, r=r.r, a=r.a, b=r.b, I_w=r.I_w, I_b=r.I_b, b_v=r.b_v,
                           tau_c=r.tau_c, eps=r.eps, dtau_max=r.dtau_max, tau_max=r.tau_max, radius=r.radius)


def point_mass_params(cfg) -> point_mass.PointMassParams:
    return point_mass.PointMassParams(v_max=cfg.robot.v_max, radius=cfg.robot.radius)


def make_scene(cfg):
    sc = cfg.scene
    return scene_mod.Scene(name=sc.name, polygon=sc.polygon, waypoints=sc.waypoints)


def make_crowd(cfg, scene, batch_size: int):
    # keys that the simulator (not the crowd model) uses: replay options and the respawn rule
    params = {k: v for k, v in dataclasses.asdict(cfg.crowd).items()
              if not k.startswith("replay_") and k != "respawn_avoid_robot"}
    params["kind"] = cfg.crowd.kind.value
    return crowd_models.make_crowd(cfg.crowd.kind.value, scene, cfg.scene.n_pedestrians, batch_size,
                                  radius=cfg.env.r_ped, dt=cfg.env.ped_dt, **params)


def reward_weights(rw) -> rewards.RewardWeights:
    """The weight of every registered reward term (:func:`idc.envs.rewards.reward_terms`) from the reward
    section ``rw``: each term's entry ``reward.<weight field>``; ``reward.social=false`` zeroes R_s and
    ``reward.force=false`` R_f (the paper's "IDC" ablation)."""
    from idc.errors import ConfigError

    off = {"c_s": not rw.social, "c_f": not rw.force}
    values = {}
    for t in rewards.reward_terms():
        if not hasattr(rw, t.weight):
            raise ConfigError(f"reward term '{t.name}' has no config entry reward.{t.weight} (add it to "
                              f"RewardConfig in idc/config.py)")
        values[t.weight] = 0.0 if off.get(t.weight) else float(getattr(rw, t.weight))
    return rewards.RewardWeights.from_fields(values)


def settings(cfg, batch_size: int | None = None, mode: str | None = None) -> NavSettings:
    e, rw = cfg.env, cfg.reward
    return NavSettings(
        mode=mode or ("adm" if cfg.robot.kind.value == "point_mass" else "idc"),
        batch_size=batch_size or e.batch_size, control_dt=e.control_dt, decision_steps=e.decision_steps,
        increment_scale=e.increment_scale,
        adm_decision_dt=e.adm_decision_dt, ped_dt=e.ped_dt, rk4_substeps=e.rk4_substeps,
        yaw_mode=e.yaw_mode.value, guidance=e.guidance.value, goal_eps=e.goal_eps, r_ped=e.r_ped, task=e.task.value,
        start=tuple(cfg.scene.start), goal=tuple(cfg.scene.goal), min_task_distance=e.min_task_distance,
        t_max=e.t_max if e.t_max is not None else cfg.scene.t_max, force_variant=rw.force_variant.value,
        F_eps=rw.F_eps, v_pref=rw.v_pref, d_act=rw.d_act, a_comfort=rw.a_comfort, weights=reward_weights(rw),
        respawn_avoid_robot=cfg.crowd.respawn_avoid_robot)


def make_sim(cfg, batch_size: int | None = None, mode: str | None = None, social_fn=None,
             seed: int | None = None) -> NavSim:
    """The :class:`NavSim` of ``cfg`` (``batch_size`` envs, default ``env.batch_size``; ``mode`` idc | adm,
    default from ``robot.kind``) with the optional learned reward ``social_fn``, seeded by ``seed`` (default
    ``cfg.seed``)."""
    st = settings(cfg, batch_size, mode)
    if cfg.crowd.kind.value == "zara_replay":  # recorded ZARA tracks in a box fitted to the data (MODEL.md §8.7)
        scene, crowd = make_replay(cfg, st.batch_size)
    else:
        scene = make_scene(cfg)
        crowd = make_crowd(cfg, scene, st.batch_size)
    return NavSim(st, scene, crowd, fmwr_params(cfg), point_mass_params(cfg), social_fn=social_fn,
                  seed=cfg.seed if seed is None else seed)


def make_env(cfg, batch_size: int | None = None, mode: str | None = None, social_fn=None,
             seed: int | None = None):
    """:func:`make_sim` wrapped in the torchrl :class:`idc.envs.nav_env.NavEnv`."""
    from idc.envs.nav_env import NavEnv

    return NavEnv(make_sim(cfg, batch_size, mode, social_fn, seed))


# ====================================================================== the ZARA replay crowd
def _tracks(cfg, scene: str) -> pd.DataFrame:
    from idc.data.tracks import load_tracks, raw_dir

    return load_tracks(raw_dir(cfg.paths.data), scene, cfg.data.dt)


def replay_targets(cfg, scene: str, tracks: pd.DataFrame) -> np.ndarray:
    """Target ids of ``scene`` for ``cfg.crowd.replay_split``: the GOED eligibility rule, and for "train" /
    "val" the GOED's pedestrian split (:func:`idc.data.goed.split_by_pedestrian` with ``goed.seed`` over
    the (scene, ped) pairs of every scene in ``goed.scenes``, as ``idc goed build`` draws it)."""
    from idc.data.goed import split_by_pedestrian
    from idc.envs.replay import SPLITS, eligible_targets
    from idc.errors import ConfigError

    g, split = cfg.goed, cfg.crowd.replay_split
    if split not in SPLITS:
        raise ConfigError(f"crowd.replay_split must be one of {', '.join(SPLITS)}, got '{split}'")
    mine = eligible_targets(tracks, g.min_frames, g.min_displacement)
    if split == "all":
        return mine
    if scene not in g.scenes:
        raise ConfigError(f"crowd.replay_split={split} needs scene '{scene}' in goed.scenes "
                          f"({', '.join(g.scenes)}): the split is drawn over those scenes")
    pairs = [pd.DataFrame({"scene": s, "ped": mine if s == scene else
                           eligible_targets(_tracks(cfg, s), g.min_frames, g.min_displacement)})
             for s in g.scenes]
    df = split_by_pedestrian(pd.concat(pairs, ignore_index=True), g.val_fraction, g.seed)
    sel = df[(df["scene"] == scene) & (df["split"] == split)]
    return np.sort(sel["ped"].to_numpy(np.int64))


def make_replay(cfg, batch_size: int):
    """The GOED-replay scene and crowd (:class:`idc.envs.replay.ReplayCrowd`) of ``cfg.scene.data_scene``
    (MODEL.md §8.7) for ``batch_size`` envs.

    Reads the fetched, checksummed tracks (:func:`idc.data.tracks.load_tracks`; an IdcError if
    ``idc data fetch`` was not run), fits the walkable box (``goed.box_pad``), and builds one episode per
    eligible target of ``crowd.replay_split``.
    """
    from idc.data.goed import SCENE_CODES, fit_walkable_box
    from idc.envs.replay import ORDERS, ReplayCrowd, ReplayParams, build_replay
    from idc.errors import ConfigError, IdcError
    from idc.sim.scene import make_box_scene

    name = cfg.scene.data_scene
    if not name:
        raise ConfigError(f"crowd=zara_replay needs a recorded scene (scene=zara01 or scene=zara02); scene "
                          f"'{cfg.scene.name}' has no scene.data_scene")
    if name not in cfg.data.dt:
        raise ConfigError(f"scene.data_scene '{name}' has no sampling interval in data.dt "
                          f"(known: {', '.join(sorted(cfg.data.dt))})")
    if cfg.crowd.replay_order not in ORDERS:
        raise ConfigError(f"crowd.replay_order must be one of {', '.join(ORDERS)}, got "
                          f"'{cfg.crowd.replay_order}'")
    if not cfg.crowd.replay_time_slack >= 0:
        raise ConfigError(f"crowd.replay_time_slack must be >= 0, got {cfg.crowd.replay_time_slack}")
    tracks = _tracks(cfg, name)
    box = fit_walkable_box(tracks, cfg.goed.box_pad)
    scene = make_box_scene(*box, name=cfg.scene.name)
    targets = replay_targets(cfg, name, tracks)
    if targets.size == 0:
        raise IdcError(f"replay of '{name}': no target pedestrian for split '{cfg.crowd.replay_split}' "
                       f"(goed.min_frames={cfg.goed.min_frames}, goed.min_displacement="
                       f"{cfg.goed.min_displacement})")
    data = build_replay(tracks, cfg.data.dt[name], targets, scene=name,
                        time_slack=cfg.crowd.replay_time_slack, episode_code=SCENE_CODES.get(name, 0))
    params = ReplayParams(radius=cfg.env.r_ped, dt=cfg.env.ped_dt, order=cfg.crowd.replay_order,
                          seed=cfg.seed)
    return scene, ReplayCrowd(scene, data.n, batch_size, params, data=data)
