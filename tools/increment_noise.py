"""How fast pure exploration noise on the torque increments ends an episode (docs/RECIPES.md#a2c_scratch).

    .venv/bin/python tools/increment_noise.py [--std 0.15 0.05 0.02] [--envs 60] [--seconds 20] [--seed 5]

A zero-mean policy with Gaussian noise of each std drives the FMWR in the training envs of
``experiment=a2c_scratch`` (its scenes, crowd and 0.1 s decisions). Because the action is a torque
*increment*, the noise integrates into a random walk of the torques. It prints, per std, the share of the
envs whose first episode ended within ``--seconds`` and the median time it ended at, and the mean speed then.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--std", type=float, nargs="+", default=[0.15, 0.05, 0.02])
    ap.add_argument("--envs", type=int, default=60)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=5, help="seed of the envs")
    a = ap.parse_args(argv)
    from idc.config import load_config
    from idc.stages import rl_setup, sections

    cfg = load_config(["experiment=a2c_scratch", "tracking.enabled=false"])
    sim = rl_setup.make_batch_sim(cfg, a.envs, social_fn=rl_setup.make_social_fn(cfg), seed=a.seed,
                                  scenes=sections.train_scenes(cfg))
    steps = round(a.seconds / sim.s.decision_dt)
    print(f"{a.envs} envs of experiment=a2c_scratch, zero-mean policy, {a.seconds:g} s "
          f"({steps} decisions of {sim.s.decision_dt:g} s)")
    for std in a.std:
        rng = np.random.default_rng(0)
        sim.reset()
        first = np.full(sim.B, -1)
        for k in range(steps):
            out = sim.step(rng.normal(0.0, std, (sim.B, sim.act_dim)))
            ended = (out["terminated"] | out["truncated"]) & (first < 0)
            first[ended] = k + 1
        speed = float(np.hypot(*out["log"]["velocity"][:, :2].T).mean())
        n = first >= 0
        med = f"{np.median(first[n]) * sim.s.decision_dt:.1f} s" if n.any() else "-"
        print(f"std {std:g}: {n.mean():.0%} of the episodes ended (median at {med}), mean speed {speed:.2f} m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
