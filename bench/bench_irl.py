"""IRL loop speed: seconds per CIIRL round at profile=paper, one process against an env worker process.

Run (needs the fetched data and the GOED under ``--root``, e.g. after ``idc data fetch`` and
``idc goed build profile=paper``)::

    .venv/bin/python bench/bench_irl.py --root . [--rounds 4]

It prints, in one process:

* ``adm step`` — the point mass's simulator step (``NavSim.step``, random actions, auto-reset) in a GOED-replay
  env and in the TE (one motion path, the compiled ``idc.envs.motion.control_steps``);
* ``irl round`` — ``idc irl train profile=paper`` for ``--rounds`` rounds after the baseline round 0, without
  the warm start: the mean seconds per round of forward RL, sampling and the reward update, with
  ``irl.workers=0`` (every env in this process: the baseline) and ``irl.workers=1`` (the TE's envs and one
  GOED sampling env in a worker process), and their ratio. Round 0 is left out (it does not learn).

The figures are wall-clock time on this machine; nothing else should run meanwhile.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from idc.config import load_config


def bench_adm_step(root: Path, steps: int) -> None:
    from idc.algos import ciirl
    from idc.stages.sections import goed_replay_config

    cfg = load_config(["profile=paper", f"paths.root={root}", "tracking.enabled=false"])
    envs = {"GOED replay": ciirl.learner_config(goed_replay_config(cfg, cfg.goed.scenes[-1])),
            "TE": ciirl.learner_config(cfg, t_max=cfg.irl.te_t_max)}
    for name, c in envs.items():
        B = cfg.irl.goed_envs if name == "GOED replay" else cfg.irl.te_envs
        sim = ciirl.make_task_env(c, B, lambda f: np.zeros(len(f)), seed=5).sim
        sim.reset(seeds=list(range(B)))
        acts = np.random.default_rng(0).uniform(-1, 1, (steps, B, 2)) * 0.6
        sim.step(acts[0])  # compile / warm up
        t0 = time.perf_counter()
        for k in range(steps):
            sim.step(acts[k])
            if sim.done.any():
                sim.reset(np.flatnonzero(sim.done))
        per = (time.perf_counter() - t0) / steps
        print(f"adm step  {name:12s} B={B:3d}: {per * 1e3:6.2f} ms", flush=True)


def bench_rounds(root: Path, rounds: int) -> None:
    from idc.stages import irl

    res = {}
    for workers in (0, 1):
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "data").symlink_to(root.resolve() / "data", target_is_directory=True)
            cfg = load_config(["profile=paper", f"paths.root={tmp}", "tracking.enabled=false",
                               f"irl.rounds={rounds}", "irl.bc_rounds=0", f"irl.workers={workers}",
                               f"irl.checkpoint_every={rounds + 1}"])
            out = irl.run(cfg)
            curves = pd.read_csv(out.outputs["curves"]).iloc[1:]
        res[workers] = curves[["time_rl", "time_sample", "time_reward"]].mean()
        t = res[workers]
        print(f"irl round workers={workers}: {t.sum():6.2f} s (forward RL {t['time_rl']:.2f}, sampling "
              f"{t['time_sample']:.2f}, reward update {t['time_reward']:.2f}); 480 rounds = "
              f"{t.sum() * 480 / 60:.0f} min", flush=True)
    a, b = res[0], res[1]
    print(f"irl round ratio workers=0 / workers=1: {a.sum() / b.sum():.2f}x (forward RL "
          f"{a['time_rl'] / b['time_rl']:.2f}x, sampling {a['time_sample'] / b['time_sample']:.2f}x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path("."), help="project root with data/ fetched and the GOED built")
    ap.add_argument("--rounds", type=int, default=4, help="rounds timed after round 0")
    ap.add_argument("--steps", type=int, default=200, help="simulator steps per adm-step figure")
    args = ap.parse_args()
    if not (args.root / "data" / "goed" / "goed.parquet").is_file():
        raise SystemExit(f"{args.root}/data/goed/goed.parquet not found: run idc data fetch and idc goed build first")
    bench_adm_step(args.root, args.steps)
    bench_rounds(args.root, args.rounds)


if __name__ == "__main__":
    main()
