"""Benchmark: idc's SocialForceCrowd against pysocialforce on scene 1 (15 walkers, the 6 walls of the L).

Run:  .venv/bin/python bench/bench_sfm.py [--updates 200] [--repeats 7] [--batch 32]

What is compared, per simulated 0.05 s pedestrian update (MODEL.md §11.2), in the same process, from the
same initial state (our reset of seed 0: positions, goals, velocities v0·e with v0 = 1.3 m/s):

* ours: ``SocialForceCrowd.step`` for one env (B = 1): 5 semi-implicit Euler substeps of 0.01 s, each a full
  Helbing–Farkas–Vicsek force evaluation (driving, walker–walker, walker–wall over the 6 segments), plus
  the corner routing and goal bookkeeping of MODEL.md §10.2.
* pysocialforce 1.1.2 (``pysocialforce.Simulator`` with its own forces and integrator: desired force,
  Moussaïd social force, obstacle force; groups off; agent radius 0.25 m, relaxation 0.5 s, speed cap
  1.3 × initial speed). Obstacles are the same 6 wall segments, which pysocialforce samples at its default
  10 points per metre. Headline: ``step_width = 0.01`` stepped 5 times, i.e. the same 5 force evaluations
  over the same 0.05 s. Also printed: ``step_width = 0.05`` stepped once (1 force evaluation per 0.05 s, a
  coarser integration than the HFV contact stiffness allows; √(k/m) ≈ 39 rad/s).
* ours batched: the same update for B = 32 independent envs in one call (per call and per env).

The force models differ (HFV 2000 vs pysocialforce's extended SFM), so this compares simulator cost for
the same simulated time and number of force evaluations, not identical trajectories. Each figure is the
best of ``--repeats`` runs of ``--updates`` consecutive updates (10 s simulated by default), each run
restarting from the initial state; ours and theirs are interleaved so both see the same machine load.
pysocialforce keeps a history of every state (it appends a copy per step); that is part of its step.
pysocialforce configures the root logger at import (DEBUG level, a stream handler and a ``file.log`` file
handler in the working directory): the import is done with logging disabled, from a temporary directory,
and its handlers are removed afterwards.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import tempfile
import time

import numpy as np

from idc.sim.crowd import make_crowd
from idc.sim.scene import make_scene

PSF_CONFIG = """
[scene]
enable_group = false
agent_radius = 0.25
step_width = {step_width}
max_speed_multiplier = 1.3
tau = 0.5
resolution = 10
"""


def import_pysocialforce(tmp: str):
    """Import pysocialforce without its logging side effects (see the module docstring)."""
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    cwd = os.getcwd()
    logging.disable(logging.CRITICAL)
    try:
        os.chdir(tmp)  # its FileHandler("file.log") lands in the temporary directory
        import pysocialforce
    finally:
        os.chdir(cwd)
        for h in list(root.handlers):
            if h not in handlers:
                root.removeHandler(h)
                h.close()
        root.setLevel(level)
        logging.disable(logging.NOTSET)
    return pysocialforce


def best_of(fn, repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=200, help="0.05 s updates per timed run")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--batch", type=int, default=32)
    args = ap.parse_args()

    tmp = tempfile.mkdtemp(prefix="bench_sfm_")
    try:
        psf = import_pysocialforce(tmp)
        scene = make_scene("eth")
        n = 15

        # ours, B = 1, and the shared initial state
        crowd = make_crowd("social_force", scene, n, 1)
        rngs = [np.random.default_rng(0)]
        crowd.reset(None, rngs, avoid=np.array([[scene.robot_start, scene.robot_goal]]))
        init = {k: getattr(crowd, k).copy() for k in ("pos", "vel", "goal", "via", "via_point", "respawns")}
        state = np.concatenate([init["pos"][0], init["vel"][0], init["goal"][0]], axis=1)  # (n, 6)
        walls = [(a[0], b[0], a[1], b[1]) for a, b in scene.walls]  # pysocialforce: (x0, x1, y0, y1)

        def run_ours() -> float:
            for k, v in init.items():
                getattr(crowd, k)[...] = v
            r = [np.random.default_rng(1)]
            t0 = time.perf_counter()
            for _ in range(args.updates):
                crowd.step(None, r)
            return (time.perf_counter() - t0) / args.updates

        configs = {}
        for step_width in (0.01, 0.05):
            path = os.path.join(tmp, f"psf_{step_width}.toml")
            with open(path, "w") as f:
                f.write(PSF_CONFIG.format(step_width=step_width))
            configs[step_width] = path
        psf.Simulator(state.copy(), obstacles=walls, config_file=configs[0.01]).step(3)  # numba JIT warm-up

        def run_psf(step_width: float, steps_per_update: int):
            def run() -> float:
                sim = psf.Simulator(state.copy(), obstacles=walls, config_file=configs[step_width])
                t0 = time.perf_counter()
                for _ in range(args.updates):
                    sim.step(steps_per_update)
                return (time.perf_counter() - t0) / args.updates
            return run

        # batched ours
        big = make_crowd("social_force", scene, n, args.batch)
        big_rngs = [np.random.default_rng(s) for s in range(args.batch)]
        big.reset(None, big_rngs)
        for _ in range(20):
            big.step(None, big_rngs)

        def run_big() -> float:
            t0 = time.perf_counter()
            for _ in range(max(1, args.updates // 4)):
                big.step(None, big_rngs)
            return (time.perf_counter() - t0) / max(1, args.updates // 4)

        run_ours()  # warm-up
        res = {"ours": [], "psf5": [], "psf1": [], "big": []}
        for _ in range(args.repeats):  # interleaved
            res["ours"].append(run_ours())
            res["psf5"].append(run_psf(0.01, 5)())
            res["psf1"].append(run_psf(0.05, 1)())
            res["big"].append(run_big())
        t = {k: min(v) * 1e6 for k, v in res.items()}  # µs per 0.05 s update

        print(f"scene 1 (eth): {n} walkers, {len(scene.walls)} walls; µs per simulated 0.05 s update, "
              f"best of {args.repeats} x {args.updates} updates")
        rows = [
            ("idc SocialForceCrowd, B=1, 5 x 0.01 s substeps", t["ours"], ""),
            ("pysocialforce, step_width 0.01 s x 5 (same 5 force evals)", t["psf5"],
             f"ratio {t['psf5'] / t['ours']:5.1f}x"),
            ("pysocialforce, step_width 0.05 s x 1 (1 force eval)", t["psf1"],
             f"ratio {t['psf1'] / t['ours']:5.1f}x"),
            (f"idc SocialForceCrowd, B={args.batch}, one call", t["big"],
             (f"= {t['big'] / args.batch:.1f} µs per env, {t['psf5'] / (t['big'] / args.batch):.0f}x "
             "pysocialforce 5 x 0.01 s")),
        ]
        for label, us, note in rows:
            print(f"  {label:<58s} {us:9.1f} µs   {note}".rstrip())
        med = {k: float(np.median(v)) * 1e6 for k, v in res.items()}
        print(f"  (medians: ours {med['ours']:.1f}, psf 5x0.01 {med['psf5']:.1f}, "
              f"psf 1x0.05 {med['psf1']:.1f}, "
              f"B={args.batch} {med['big']:.1f} µs)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
