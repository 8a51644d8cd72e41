"""Benchmark: end-to-end RL training throughput (frames/s) against a bare collector, in the same process.

Run:  .venv/bin/python bench/bench_rl.py [--iterations 8] [--repeats 3] [--algo ppo_fast] [--multisync]
                                          [--baseline-rev 27a2fd9]

What is measured, all in this process, interleaved so that each sees the same machine load:

* ``sim``: the bare simulator of the training env (``NavSim.step`` / ``MultiSim.step`` with uniform random
  actions, auto-reset), no torchrl: what the collector's rows cost on top of it is torchrl's share;
* ``bare``: ``torchrl.collectors.Collector`` over the training env (``algo.num_envs`` envs,
  ``algo.frames_per_batch`` frames per batch) with a uniform random policy (``RandomPolicy`` of the action
  spec): simulator + collector cost only;
* ``policy``: the same collector with the real actor (tanh-MLP 3x128 + Gaussian), no update;
* ``train``: full training iterations (:meth:`idc.algos.rl.trainer.Trainer.iterate`: collect, GAE, the loss's
  epochs x minibatches Adam steps) with evaluation switched off (``algo.eval_every`` beyond the run);
* ``multisync`` (with ``--multisync``): ``MultiSyncCollector`` with 2 worker processes (``num_envs // 2``
  envs each) and the random policy, to decide whether multi-process collection pays on this box.

With ``--baseline-rev REV`` (default 27a2fd9, the numpy simulator before the compiled core; ``none`` skips it)
the same measurement of commit REV runs first, from that commit's files (bench/baseline.py) in a subprocess,
and every row prints the old figure and the ratio new / old. The ``train`` row's time is also split into
collection (simulator, torchrl collector, policy) and update (GAE and the epochs x minibatches Adam steps),
from the trainer's own per-iteration timers.

A frame is one policy decision (one env step). With ``env.decision_steps = k`` a frame spans k control
steps of 0.02 s; the control-step rate is printed too. Each figure is the best of ``--repeats`` runs of
``--iterations`` batches after one warm-up batch. The headline is train frames/s and its ratio to ``bare``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline


def _sim_batches(sim, frames: int):
    """Batches of ``frames`` decisions of the bare simulator (random actions in [-1, 1], auto-reset), as an
    iterator like a collector's."""
    import numpy as np

    rng = np.random.default_rng(0)
    sim.reset()
    while True:
        for _ in range(frames // sim.B):
            sim.step(rng.uniform(-1.0, 1.0, (sim.B, sim.act_dim)))
            if sim.done.any():
                sim.reset(np.flatnonzero(sim.done))
        yield None


def _rate(it, n_batches: int, frames: int) -> float:
    next(it)  # warm-up
    t0 = time.perf_counter()
    for _ in range(n_batches):
        next(it)
    return n_batches * frames / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--algo", default="ppo_fast", help="algo config group (a2c, ppo, ppo_fast, adm)")
    ap.add_argument("--multisync", action="store_true", help="also time MultiSyncCollector (2 workers)")
    ap.add_argument("--baseline-rev", default="27a2fd9", help="commit timed first for the ratio ('none')")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON only (baseline runs)")
    ap.add_argument("overrides", nargs="*", help="extra config overrides")
    args = ap.parse_args()
    old = {}
    rev = args.baseline_rev
    if not args.json and rev.lower() != "none":
        old = baseline.run(__file__, ["--json", "--iterations", str(args.iterations), "--repeats",
                                      str(args.repeats), "--algo", args.algo,
                                      *(["--multisync"] if args.multisync else []), *args.overrides], rev)

    import torch
    from torchrl.collectors import Collector
    from torchrl.envs.utils import ExplorationType
    from torchrl.modules import RandomPolicy

    from idc.algos.rl import trainer as rl
    from idc.config import load_config

    try:  # the config-reading set-up moved out of idc.algos.rl.trainer into idc.stages.rl_setup (after ae33dbb)
        from idc.stages import rl_setup
    except ImportError:
        rl_setup = rl

    cfg = load_config([f"algo={args.algo}", "reward.social=false", "tracking.enabled=false",
                       "algo.eval_every=1000000", "algo.max_iterations=1000000", "rl.bc_frames=0",
                       *args.overrides])
    rl.setup_runtime()
    fpb, k = cfg.algo.frames_per_batch, cfg.env.decision_steps if cfg.robot.kind.value == "fmwr" else 20
    say = (lambda *a, **k: None) if args.json else print
    say(f"config: algo={args.algo} ({cfg.algo.name.value}), num_envs={cfg.algo.num_envs}, "
          f"frames_per_batch={fpb}, epochs x minibatches={cfg.algo.epochs}x{cfg.algo.minibatches}, "
          f"decision = {k} control steps; torch threads {torch.get_num_threads()}")

    try:  # the stage composes env.train_scenes' sections (idc.stages.sections); 27a2fd9 composed them in rl
        from idc.stages.sections import train_scenes

        kw = {"scenes": train_scenes(cfg)}
    except ImportError:
        kw = {}
    env_bare = rl_setup.make_train_env(cfg, seed=1, **kw)
    bare = Collector(env_bare, RandomPolicy(env_bare.action_spec), frames_per_batch=fpb, total_frames=-1,
                     auto_register_policy_transforms=False)
    trainer = rl_setup.make_trainer(cfg, **kw)
    env_pol = rl_setup.make_train_env(cfg, seed=2, **kw)
    polc = Collector(env_pol, trainer.nets.actor, frames_per_batch=fpb, total_frames=-1,
                     exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)
    multi = None
    if args.multisync:
        worker_env = getattr(rl_setup, "worker_env", None) or rl._worker_env
        worker_spec = worker_env(cfg, 0, **kw).action_spec  # (num_envs // 2, act_dim)
        if rl_setup is rl:  # ae33dbb and before: make_collector(cfg, ...)
            multi = rl.make_collector(cfg, env_bare, RandomPolicy(worker_spec), kind="multisync", **kw)
        else:
            import functools

            factories = [functools.partial(worker_env, cfg, w, kw.get("scenes")) for w in range(2)]
            multi = rl.make_collector(env_bare, RandomPolicy(worker_spec), fpb, "multisync", factories)

    env_sim = rl_setup.make_train_env(cfg, seed=3, **kw)
    its = {"sim": _sim_batches(env_sim.sim, fpb), "bare": iter(bare), "policy": iter(polc)}
    if multi is not None:
        its["multisync"] = iter(multi)
    best = {name: 0.0 for name in [*its, "train"]}
    trainer.iterate()  # warm-up
    split = (0.0, 0.0)
    for _ in range(args.repeats):
        for name, it in its.items():
            best[name] = max(best[name], _rate(it, args.iterations, fpb))
        t0 = time.perf_counter()
        rows = [trainer.iterate() for _ in range(args.iterations)]
        rate = args.iterations * fpb / (time.perf_counter() - t0)
        if rate > best["train"]:
            best["train"] = rate
            collect = sum(fpb / r["collect_fps"] for r in rows) / len(rows)
            split = (collect, sum(fpb / r["train_fps"] for r in rows) / len(rows) - collect)
    for c in (bare, polc, multi):
        if c is not None:
            c.shutdown()
    trainer.close()
    best["train_collect_s"], best["train_update_s"] = split
    if args.json:
        print(json.dumps(best))
        return
    print(f"{'run':<10} {'frames/s':>10} {'control steps/s':>16} {'ratio to bare':>14}"
          + (f" {'@' + rev:>10} {'new/old':>8}" if old else ""))
    for name in [*its, "train"]:
        v = best[name]
        print(f"{name:<10} {v:>10,.0f} {v * k:>16,.0f} {v / best['bare']:>14.2f}"
              + (f" {old[name]:>10,.0f} {v / old[name]:>7.2f}x" if name in old else ""))
    for tag, fig in (("", best), (f"@{rev}", old)):
        if "train_collect_s" in fig:
            c, u = fig["train_collect_s"], fig["train_update_s"]
            print(f"train{tag} per batch of {fpb} frames: collect {c * 1e3:,.0f} ms ({fpb / c:,.0f} frames/s), "
                  f"update {u * 1e3:,.0f} ms ({fpb / u:,.0f} frames/s)")


if __name__ == "__main__":
    main()
