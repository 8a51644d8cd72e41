"""Build the simulator from a :class:`idc.config.Config` — torch-free, so process-pool workers (evaluation)
start fast. This is the one place where env code reads the config, once, at construction."""

from __future__ import annotations

import dataclasses

from idc.envs import fmwr, pedestrians, point_mass, rewards
from idc.envs import scene as scene_mod
from idc.envs.nav_core import NavSettings, NavSim


def fmwr_params(cfg) -> fmwr.FMWRParams:
    r = cfg.robot
    return fmwr.FMWRParams(m_b=r.m_b, m_w=r.m_w, r=r.r, a=r.a, b=r.b, I_w=r.I_w, I_b=r.I_b, b_v=r.b_v,
                           tau_c=r.tau_c, eps=r.eps, dtau_max=r.dtau_max, tau_max=r.tau_max, radius=r.radius)


def make_scene(cfg):
    sc = cfg.scene
    return scene_mod.Scene(name=sc.name, polygon=sc.polygon, waypoints=sc.waypoints)


def make_crowd(cfg, scene, batch_size: int):
    # keys that the simulator (not the crowd model) uses: replay options and the respawn rule
    params = {k: v for k, v in dataclasses.asdict(cfg.crowd).items()
              if not k.startswith("replay_") and k != "respawn_avoid_robot"}
    params["kind"] = cfg.crowd.kind.value
    return pedestrians.make_crowd(cfg.crowd.kind.value, scene, cfg.scene.n_pedestrians, batch_size,
                                  radius=cfg.env.r_ped, dt=cfg.env.ped_dt, **params)


def settings(cfg, batch_size: int | None = None, mode: str | None = None) -> NavSettings:
    e, rw = cfg.env, cfg.reward
    weights = rewards.RewardWeights(
        c_s=rw.c_s if rw.social else 0.0, c_f=rw.c_f if rw.force else 0.0, c_o=rw.c_o, c_psi=rw.c_psi,
        c_sq=rw.c_sq, c_coll=rw.c_coll, c_com=rw.c_com, c_disc=rw.c_disc, c_acc=rw.c_acc)
    return NavSettings(
        mode=mode or ("adm" if cfg.robot.kind.value == "point_mass" else "idc"),
        batch_size=batch_size or e.batch_size, control_dt=e.control_dt, decision_steps=e.decision_steps,
        increment_scale=e.increment_scale,
        adm_decision_dt=e.adm_decision_dt, ped_dt=e.ped_dt, rk4_substeps=e.rk4_substeps,
        yaw_mode=e.yaw_mode.value, guidance=e.guidance.value, goal_eps=e.goal_eps, r_ped=e.r_ped, task=e.task.value,
        start=tuple(cfg.scene.start), goal=tuple(cfg.scene.goal), min_task_distance=e.min_task_distance,
        t_max=e.t_max if e.t_max is not None else cfg.scene.t_max, force_variant=rw.force_variant.value,
        F_eps=rw.F_eps, v_pref=rw.v_pref, d_act=rw.d_act, a_comfort=rw.a_comfort, weights=weights,
        respawn_avoid_robot=cfg.crowd.respawn_avoid_robot)


def make_sim(cfg, batch_size: int | None = None, mode: str | None = None, social_fn=None,
             seed: int | None = None) -> NavSim:
    st = settings(cfg, batch_size, mode)
    robot = fmwr_params(cfg)
    pm = point_mass.PointMassParams(v_max=cfg.robot.v_max, radius=cfg.robot.radius)
    if cfg.crowd.kind.value == "zara_replay":
        from idc.envs import replay  # recorded ZARA tracks in a box fitted to the data (MODEL.md §8.7)

        scene, crowd = replay.make_replay(cfg, st.batch_size)
    else:
        scene = make_scene(cfg)
        crowd = make_crowd(cfg, scene, st.batch_size)
    return NavSim(st, scene, crowd, robot, pm, social_fn=social_fn, seed=cfg.seed if seed is None else seed)
