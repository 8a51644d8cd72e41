"""Record seeded reference episodes of the simulator, for the golden-trajectory test.

Run it against any checkout of idc (the code on ``PYTHONPATH`` is the code recorded); it uses only the public
``load_config`` / ``make_sim`` / ``NavSim.reset`` / ``NavSim.step`` interface, which 27a2fd9 and later share:

    git worktree add --detach /tmp/idc-27a2fd9 27a2fd9
    PYTHONPATH=/tmp/idc-27a2fd9 IDC_DATA_SOURCE=/work/shared/data/eth_ucy \\
        .venv/bin/python tools/golden_sim.py tests/data/golden_sim_27a2fd9.npz

``tests/envs/test_golden.py`` replays the same cases (:data:`CASES`, :func:`run_case`) with the current code and
compares (the ZARA replay case in ``tests/envs/test_replay.py``, which has the fetched data). Each case: a config, a batch, a seed, a number of decisions and an action scale; the actions are
uniform in [-scale, scale] from ``np.random.default_rng(seed)``; finished envs are re-seeded and reset, so
collisions, goals, time-outs and resets are all exercised.
"""

from __future__ import annotations

import argparse

import numpy as np

#: name -> (overrides, mode, batch, decisions, action scale)
CASES: dict[str, tuple[tuple[str, ...], str, int, int, float]] = {
    # the ppo_fast training env in scene 1: 0.1 s decisions of 5 control steps, walkers that see the robot
    "fmwr_sf_visible": (("scene=eth", "crowd=social_force", "crowd.robot_visible=true", "env.decision_steps=5",
                         "env.guidance=route", "env.t_max=4"), "idc", 6, 60, 1.0),
    # 0.02 s decisions, a blind crowd in the corridor
    "fmwr_sf_corridor": (("scene=corridor", "crowd=social_force", "env.t_max=2"), "idc", 4, 120, 1.0),
    # the point mass among random walkers, respawns that avoid the robot, a zero radius
    "pm_random_walk": (("scene=eth", "crowd=random_walk", "robot=point_mass", "env.t_max=6"), "adm", 6, 40,
                       1.0),
    # the point mass among social-force walkers that see it
    "pm_sf": (("scene=corridor", "crowd=social_force", "crowd.robot_visible=true", "robot=point_mass",
               "env.t_max=8"), "adm", 6, 40, 0.6),
    # the point mass in GOED replay (ZARA tracks; needs a project root with the data fetched, the GOED built)
    "pm_zara_replay": (("scene=zara01", "crowd=zara_replay", "robot=point_mass", "robot.radius=0.0"), "adm", 8,
                       60, 1.0),
}
NEEDS_ROOT = ("pm_zara_replay",)
#: per-step arrays recorded (NavSim attributes, crowd attributes, step outputs)
SIM_KEYS = ("q", "qd", "tau", "t", "ped_t")
CROWD_KEYS = ("pos",)
OUT_KEYS = ("reward", "outcome")


def run_case(name: str, root=None) -> dict[str, np.ndarray]:
    """The recorded arrays of case ``name`` (``root``: the project root of the :data:`NEEDS_ROOT` cases)."""
    from idc.config import load_config
    try:  # the stage-side builder (after the task layer); 27a2fd9 had it in the env module
        from idc.params import make_sim
    except ImportError:
        from idc.envs.nav_env import make_sim

    overrides, mode, B, steps, scale = CASES[name]
    extra = [f"paths.root={root}"] if root is not None else []
    cfg = load_config(["tracking.enabled=false", "reward.social=false", *extra, *overrides])
    sim = make_sim(cfg, batch_size=B, mode=mode, seed=11)
    sim.reset(seeds=list(range(500, 500 + B)))
    rng = np.random.default_rng(7)
    rec: dict[str, list] = {k: [] for k in (*SIM_KEYS, *(f"crowd_{k}" for k in CROWD_KEYS), *OUT_KEYS)}
    next_seed = 1000
    for _ in range(steps):
        out = sim.step(rng.uniform(-scale, scale, (B, sim.act_dim)))
        for k in SIM_KEYS:
            rec[k].append(np.array(getattr(sim, k), dtype=np.float64))
        for k in CROWD_KEYS:
            rec[f"crowd_{k}"].append(np.array(getattr(sim.crowd, k), dtype=np.float64))
        for k in OUT_KEYS:
            rec[k].append(np.array(out[k], dtype=np.float64))
        if sim.done.any():
            ids = np.flatnonzero(sim.done)
            sim.reset(ids, seeds=list(range(next_seed, next_seed + ids.size)))
            next_seed += ids.size
    return {k: np.stack(v) for k, v in rec.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="output .npz")
    args = ap.parse_args()
    import os
    import shutil
    import tempfile

    from idc.config import load_config
    from idc.stages import fetch
    from idc.stages import goed as goed_stage

    root = tempfile.mkdtemp(prefix="idc-golden-")  # the ZARA replay case needs the data fetched, the GOED built
    cfg = load_config([f"paths.root={root}", "tracking.enabled=false",
                       f"data.source={os.environ['IDC_DATA_SOURCE']}"])
    fetch.run(cfg)
    goed_stage.run(cfg)
    data = {}
    for name in CASES:
        for k, v in run_case(name, root if name in NEEDS_ROOT else None).items():
            data[f"{name}/{k}"] = v
        oc = data[f"{name}/outcome"]
        print(f"{name}: {oc.shape[0]} decisions x {oc.shape[1]} envs, ends (goal, collision, time-out) = "
              f"{[int((oc == c).sum()) for c in (1, 2, 3)]}")
    np.savez_compressed(args.out, **data)
    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
