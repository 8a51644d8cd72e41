"""The oracle on the episodes of one evaluation cell: which blind and replay episodes can be solved at all.

The planner itself is :mod:`idc.controllers.oracle`; this module builds the cell's simulator
(:func:`idc.eval.conditions.make_sim`), steps the crowd's whole future (:func:`idc.eval.fairness.crowd_future`)
and asks the planner per episode, for ``idc eval`` (:mod:`idc.stages.evaluate`).
"""

from __future__ import annotations

import numpy as np

from idc.controllers.oracle import params_from_dict, plan


def solve_chunk(cfg, episodes, seeds, replay, box, params: dict) -> list[dict]:
    """Oracle rows {episode, seed, oracle_solved, oracle_time} for episodes of one cell (its config
    ``cfg``; ``replay`` the ReplayData of exactly these episodes for a replay cell)."""
    from idc.eval import fairness
    from idc.eval.conditions import make_sim
    from idc.params import fmwr_params

    p = params_from_dict(params, fmwr_params(cfg))
    n = len(episodes)
    sim = make_sim(cfg, n, "adm", replay, box)
    ids = np.arange(n)
    if replay is not None:
        sim.crowd.queue(ids, ids)
    sim.reset(ids, seeds=list(seeds))
    horizon = sim.t_max[ids].copy()
    start, goal = sim.start[ids].copy(), sim.goal[ids].copy()
    pos, act = fairness.crowd_future(sim, ids, seeds, horizon, queue=ids if replay is not None else None)
    rows = []
    for i in range(n):
        t = plan(sim.scene, start[i], goal[i], pos[i], act[i], sim.s.ped_dt, float(horizon[i]),
                 cfg.robot.radius, cfg.env.r_ped, cfg.env.goal_eps, p)
        rows.append({"episode": int(episodes[i]), "seed": int(seeds[i]), "oracle_solved": bool(np.isfinite(t)),
                     "oracle_time": t})
    return rows
