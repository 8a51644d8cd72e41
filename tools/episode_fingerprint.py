#!/usr/bin/env python
"""Fingerprints of seeded episodes, to show that a refactor leaves the simulation bit-identical.

    PYTHONPATH=<tree> python tools/episode_fingerprint.py --root <project with `idc data fetch` done>

For each setup (FMWR and point mass; social-force, random-walk and ZARA-replay crowds; decision periods, yaw
modes, guidance, optional reward terms, a social reward) and two seeds it steps a NavSim with seeded random
actions and prints a SHA-256 prefix of every observation, reward, raw and weighted term, log, outcome and
done flag; then the same for the RL training env and the IRL loop's forward-RL envs (through the algos'
own builders). Run it on two trees (e.g. the old commit from ``git archive <commit> idc conf | tar -x``) and
diff the outputs. It works on trees from 27a2fd9 on (it falls back to the older module layout).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib

import numpy as np


def _make_sim(cfg, **kw):
    try:
        from idc.params import make_sim
    except ImportError:  # trees before the config conversion moved out of idc/envs
        from idc.envs.factory import make_sim
    return make_sim(cfg, **kw)


def _social(feats: np.ndarray) -> np.ndarray:
    """A stand-in learned reward in [-1, 0] (any fixed function of the features will do)."""
    return -np.abs(np.tanh(feats.sum(axis=1)))


def sim_fingerprint(overrides, B=4, steps=60, seed=0, social=False) -> str:
    from idc.config import load_config

    sim = _make_sim(load_config(overrides), batch_size=B, social_fn=_social if social else None, seed=seed)
    h = hashlib.sha256()
    rng = np.random.default_rng(seed + 99)
    sim.reset(seeds=[seed * 100 + i for i in range(B)])
    h.update(sim.observe().tobytes())
    for v in sim.log().values():
        h.update(np.ascontiguousarray(v).tobytes())
    for _ in range(steps):
        out = sim.step(rng.uniform(-1, 1, (B, sim.act_dim)))
        h.update(out["obs"].tobytes())
        h.update(out["reward"].tobytes())
        for key in ("terms", "raw_terms"):
            for k in sorted(out[key]):
                h.update(k.encode())
                h.update(np.asarray(out[key][k]).tobytes())
        for v in out["log"].values():
            h.update(np.ascontiguousarray(v).tobytes())
        h.update(np.asarray(out["outcome"]).astype(np.int64).tobytes())
        h.update(out["terminated"].tobytes())
        h.update(out["truncated"].tobytes())
        if sim.done.any():
            sim.reset(np.flatnonzero(sim.done))
    return h.hexdigest()[:16]


def env_fingerprint(env, steps=40, seed=0) -> str:
    import torch

    h = hashlib.sha256()
    td = env.reset()
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        td = env.step(td.set("action", torch.rand(env.action_spec.shape, generator=g) * 2 - 1))
        for k in ("observation", "reward", "terms", "log", "done"):
            h.update(td["next", k].numpy().tobytes())
        td = td["next"].clone()
        if td["done"].any():
            td = env.reset(td.set("_reset", td["done"].clone()))
    return h.hexdigest()[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", required=True, help="paths.root of a project where `idc data fetch` was run")
    root = ap.parse_args().root
    replay = [f"paths.root={root}", "crowd=zara_replay"]
    cases = {
        "idc_sf_scene1": ([], {}),
        "idc_sf_social": ([], {"social": True}),
        "idc_decision5": (["env.decision_steps=5"], {}),
        "idc_corridor": (["scene=corridor"], {}),
        "idc_observe_route": (["env.yaw_mode=observe", "env.guidance=route"], {}),
        "idc_disc_acc": (["reward.c_disc=0.5", "reward.c_acc=0.2", "reward.force_variant=velocity_error"], {}),
        "idc_fixed_task": (["env.task=fixed"], {}),
        "adm_pm": (["robot=point_mass", "algo=adm"], {}),
        "adm_pm_social": (["robot=point_mass", "algo=adm"], {"social": True}),
        "zara_replay": ([*replay, "scene=zara01"], {}),
        "zara_replay_idc_train": ([*replay, "scene=zara02", "crowd.replay_split=train"], {}),
        "zara_adm": ([*replay, "scene=zara01", "robot=point_mass", "algo=adm"], {"social": True}),
        "social_force": (["crowd=social_force"], {}),
    }
    for name, (ov, kw) in cases.items():
        for seed in (0, 7):
            print(name, seed, sim_fingerprint(ov, seed=seed, **kw), flush=True)

    # the RL training env and the IRL loop's forward-RL envs, through the algos' own builders
    try:
        from idc.algos.irl import ciirl
    except ImportError:  # trees before the algos/irl room
        from idc.algos import ciirl
    from idc.config import load_config
    from idc.stages import rl_setup

    cfg = load_config([f"paths.root={root}"])
    try:
        from idc.stages.sections import goed_replay_configs

        goed = [goed_replay_configs(cfg)]
    except ImportError:  # trees where ciirl composed the GOED-replay configs itself
        goed = []
    for seed in (0, 3):
        c = dataclasses.replace(cfg, seed=seed)
        print("rl_train_env", seed, env_fingerprint(rl_setup.make_train_env(cfg, seed=seed, batch_size=4), seed=seed))
        print("irl_train_te", seed, env_fingerprint(ciirl.build_irl_env(c, "train_te", _social), seed=seed))
        print("irl_train_goed", seed,
              env_fingerprint(ciirl.build_irl_env(c, "train_goed:0", _social, *goed), seed=seed))


if __name__ == "__main__":
    main()
