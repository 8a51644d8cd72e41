"""IRL loop speed: seconds per CIIRL round at profile=paper, one process against an env worker process.

Run (needs the fetched data and the GOED under ``--root``, e.g. after ``idc data fetch`` and
``idc goed build profile=paper``)::

    .venv/bin/python bench/bench_irl.py --root . [--rounds 4]

It prints, in one process:

* ``adm step`` — the point mass's simulator step (``NavSim.step``, random actions, auto-reset) in a GOED-replay
  env and in the TE (one motion path, the compiled ``idc.sim.motion.control_steps``);
* ``irl round`` — ``idc irl train profile=paper`` for ``--rounds`` rounds after the baseline round 0, without
  the warm start: the mean seconds per round of forward RL, sampling and the reward update with the previous
  default estimator (``irl.estimator=maxent``, its env phase every round: the baseline, a fifth of the
  rounds) and the default (``conditional``, the env phase every ``irl.env_every`` rounds), the projection
  to 480 rounds and their ratio. Round 0 is left out (it does not learn).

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
    from idc.algos.irl import ciirl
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
    """Seconds per round of ``idc irl train profile=paper`` (no warm start), the default estimator
    (``irl.estimator=conditional``: the env phase every ``irl.env_every`` rounds) against the previous
    default (``irl.estimator=maxent``: forward RL, sampling and the monitor every round), same process."""
    from idc.stages import irl

    res = {}
    for est in ("maxent", "conditional"):
        extra = [f"irl.estimator={est}", *(["irl.reward_steps=40", "irl.batch=512", "irl.lr=5e-5",
                                            "irl.weight_decay=1e-4", "irl.memory=false"] if est == "maxent" else [])]
        n = rounds if est == "conditional" else max(2, rounds // 5)  # the old round is ~5x the cost
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "data").symlink_to(root.resolve() / "data", target_is_directory=True)
            cfg = load_config(["profile=paper", f"paths.root={tmp}", "tracking.enabled=false",
                               f"irl.rounds={n}", "irl.bc_rounds=0", f"irl.checkpoint_every={n + 1}", *extra])
            t0 = time.perf_counter()
            out = irl.run(cfg)
            wall = time.perf_counter() - t0
            curves = pd.read_csv(Path(out.outputs["curves"]).with_name("timings.csv")).iloc[1:]  # the time_* sidecar
        t = curves[["time_rl", "time_sample", "time_reward"]].mean()
        res[est] = t
        print(f"irl round estimator={est:11s} ({n} rounds): {t.sum():6.2f} s per round (forward RL "
              f"{t['time_rl']:.2f}, sampling {t['time_sample']:.2f}, reward update {t['time_reward']:.2f}); "
              f"480 rounds = {t.sum() * 480 / 60:.1f} min (stage wall {wall:.0f} s incl. setup and val AUC)",
              flush=True)
    a, b = res["maxent"], res["conditional"]
    print(f"irl round ratio maxent / conditional: {a.sum() / b.sum():.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path("."), help="project root with data/ fetched and the GOED built")
    ap.add_argument("--rounds", type=int, default=40, help="rounds timed after round 0 (conditional)")
    ap.add_argument("--steps", type=int, default=200, help="simulator steps per adm-step figure")
    args = ap.parse_args()
    if not (args.root / "data" / "goed" / "goed.parquet").is_file():
        raise SystemExit(f"{args.root}/data/goed/goed.parquet not found: run idc data fetch and idc goed build first")
    bench_adm_step(args.root, args.steps)
    bench_rounds(args.root, args.rounds)


if __name__ == "__main__":
    main()
