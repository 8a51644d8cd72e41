"""Benchmark: end-to-end RL training throughput (frames/s) against a bare collector, in the same process.

Run:  .venv/bin/python bench/bench_rl.py [--iterations 8] [--repeats 3] [--algo ppo_fast] [--multisync]

What is measured, all in this process, interleaved so that each sees the same machine load:

* ``bare``: ``torchrl.collectors.Collector`` over the training env (``algo.num_envs`` envs,
  ``algo.frames_per_batch`` frames per batch) with a uniform random policy (``RandomPolicy`` of the action
  spec): simulator + collector cost only;
* ``policy``: the same collector with the real actor (tanh-MLP 3x128 + Gaussian), no update;
* ``train``: full training iterations (:meth:`idc.algos.rl.Trainer.iterate`: collect, GAE, the loss's
  epochs x minibatches Adam steps) with evaluation switched off (``algo.eval_every`` beyond the run);
* ``multisync`` (with ``--multisync``): ``MultiSyncCollector`` with 2 worker processes (``num_envs // 2``
  envs each) and the random policy, to decide whether multi-process collection pays on this box.

A frame is one policy decision (one env step). With ``env.decision_steps = k`` a frame spans k control
steps of 0.02 s; the control-step rate is printed too. Each figure is the best of ``--repeats`` runs of
``--iterations`` batches after one warm-up batch. The headline is train frames/s and its ratio to ``bare``.
"""

from __future__ import annotations

import argparse
import time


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
    ap.add_argument("overrides", nargs="*", help="extra config overrides")
    args = ap.parse_args()

    import torch
    from torchrl.collectors import Collector
    from torchrl.envs.utils import ExplorationType
    from torchrl.modules import RandomPolicy

    from idc.algos import rl
    from idc.config import load_config

    cfg = load_config([f"algo={args.algo}", "reward.social=false", "tracking.enabled=false",
                       "algo.eval_every=1000000", "algo.max_iterations=1000000", "rl.bc_frames=0",
                       *args.overrides])
    rl.setup_runtime()
    fpb, k = cfg.algo.frames_per_batch, cfg.env.decision_steps if cfg.robot.kind.value == "fmwr" else 20
    print(f"config: algo={args.algo} ({cfg.algo.name.value}), num_envs={cfg.algo.num_envs}, "
          f"frames_per_batch={fpb}, epochs x minibatches={cfg.algo.epochs}x{cfg.algo.minibatches}, "
          f"decision = {k} control steps; torch threads {torch.get_num_threads()}")

    env_bare = rl.make_train_env(cfg, seed=1)
    bare = Collector(env_bare, RandomPolicy(env_bare.action_spec), frames_per_batch=fpb, total_frames=-1,
                     auto_register_policy_transforms=False)
    trainer = rl.make_trainer(cfg)
    env_pol = rl.make_train_env(cfg, seed=2)
    polc = Collector(env_pol, trainer.nets.actor, frames_per_batch=fpb, total_frames=-1,
                     exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)
    multi = None
    if args.multisync:
        worker_spec = rl._worker_env(cfg, 0).action_spec  # (num_envs // 2, act_dim)
        multi = rl.make_collector(cfg, env_bare, RandomPolicy(worker_spec), kind="multisync")

    its = {"bare": iter(bare), "policy": iter(polc)}
    if multi is not None:
        its["multisync"] = iter(multi)
    best = {name: 0.0 for name in [*its, "train"]}
    trainer.iterate()  # warm-up
    for _ in range(args.repeats):
        for name, it in its.items():
            best[name] = max(best[name], _rate(it, args.iterations, fpb))
        t0 = time.perf_counter()
        for _ in range(args.iterations):
            trainer.iterate()
        best["train"] = max(best["train"], args.iterations * fpb / (time.perf_counter() - t0))
    for c in (bare, polc, multi):
        if c is not None:
            c.shutdown()
    trainer.close()
    print(f"{'run':<10} {'frames/s':>10} {'control steps/s':>16} {'ratio to bare':>14}")
    for name, v in best.items():
        print(f"{name:<10} {v:>10,.0f} {v * k:>16,.0f} {v / best['bare']:>14.2f}")


if __name__ == "__main__":
    main()
