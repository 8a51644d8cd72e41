"""Env throughput: scene 1 with 15 social-force pedestrians, random policy, B in {1, 8, 32, 64}.

Run: ``.venv/bin/python bench/bench_env.py [--frames 20000] [--baseline-rev 27a2fd9]``

For each batch size B it prints:

* ``sim@REV``   — the bare simulator of commit ``--baseline-rev`` (default 27a2fd9, the numpy simulator before
  the compiled core; ``none`` skips it), run first, from that commit's files (bench/baseline.py) in a
  subprocess with the same arguments;
* ``core``      — the physics alone (``NavSim.move``: robot, crowd, contacts; no reward or observation),
  and ``core@REV`` the same code path of the old commit;
* ``sim``       — the bare simulator (``NavSim.step``, random actions, auto-reset): the reference of the
  other rows, with its ratio to ``sim@REV``;
* ``collector`` — the torchrl env through ``torchrl.collectors.Collector`` with a random policy (the
  action spec's ``rand``), as training uses it; and its ratio to the baseline;
* ``multisync`` — ``MultiSyncCollector`` with 2 worker processes, each holding an env of B/2 (B >= 8),
  to show whether a second process pays on this 2-core machine.

Frames are decisions of one env (here one control step each) (0.02 s of simulated time each at the default decision period), so
"sim s / wall s" = frames/s x 0.02. Each figure is the best of ``--repeats`` runs after a warm-up batch.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import baseline

from idc.config import load_config

try:  # the stage-side builder; the baseline commit 27a2fd9 had it in the env module
    from idc.params import make_env, make_sim
except ImportError:
    from idc.envs.nav_env import make_env, make_sim

OVERRIDES = ["crowd=social_force", "scene=eth", "tracking.enabled=false"]


def bench_sim(B: int, frames: int) -> float:
    sim = make_sim(load_config(OVERRIDES), batch_size=B)
    sim.reset()
    rng = np.random.default_rng(0)
    steps = max(1, frames // B)
    acts = rng.uniform(-1, 1, (steps, B, 4))
    for k in range(min(20, steps)):
        sim.step(acts[k])
    t0 = time.perf_counter()
    for k in range(steps):
        sim.step(acts[k])
        if sim.done.any():
            sim.reset(np.flatnonzero(sim.done))
    return steps * B / (time.perf_counter() - t0)


def _move(sim, act: np.ndarray) -> np.ndarray:
    """The physics of one decision (``NavSim.move``); at commits without it, the same code path by hand (the
    torque update and the control-step loop ``_move_control_steps`` of 27a2fd9). Returns ``collided``."""
    if hasattr(sim, "move"):
        return sim.move(act)
    from idc.envs import fmwr

    run, collided = ~sim.done, np.zeros(sim.B, dtype=bool)
    tau_from = sim.tau.copy()
    tau_to = fmwr.update_torque(sim.robot, sim.tau, act, increment_scale=sim.s.torque_step,
                                yaw_mode=sim.s.yaw_mode)
    tau_to[~run] = tau_from[~run]
    sim._move_control_steps(run, (tau_from, tau_to), collided)
    return collided


def bench_core(B: int, frames: int) -> float:
    """Control steps/s of the physics alone: robot, crowd and contacts (no reward, termination by contact, goal
    or time-out, observation); envs that end are reset."""
    sim = make_sim(load_config(OVERRIDES), batch_size=B)
    sim.reset()
    rng = np.random.default_rng(0)
    steps = max(1, frames // B)
    acts = rng.uniform(-1, 1, (steps, B, 4))

    def one(a):
        collided = _move(sim, a)
        ended = collided | (np.hypot(*(sim.q[:, :2] - sim.goal).T) <= sim.s.goal_eps) | (sim.t >= sim.t_max)
        if ended.any():
            sim.done[ended] = True
            sim.reset(np.flatnonzero(ended))

    for k in range(min(20, steps)):
        one(acts[k])
    t0 = time.perf_counter()
    for k in range(steps):
        one(acts[k])
    return steps * B / (time.perf_counter() - t0)


def _make(B):
    return make_env(load_config(OVERRIDES), batch_size=B)


def bench_collector(B: int, frames: int, multi: bool = False) -> float:
    from torchrl.collectors import Collector, MultiSyncCollector

    fpb = max(B, (min(frames // 4, 4000) // B) * B)
    total = fpb * (1 + max(1, frames // fpb))
    if multi:
        coll = MultiSyncCollector([lambda: _make(B // 2)] * 2, policy=None, frames_per_batch=fpb,
                                  total_frames=total)
    else:
        coll = Collector(_make(B), policy=None, frames_per_batch=fpb, total_frames=total)
    n, t0 = 0, None
    for i, batch in enumerate(coll):
        if i == 0:  # warm-up batch (worker start, first resets)
            t0 = time.perf_counter()
            continue
        n += batch.numel()
    dt = time.perf_counter() - t0
    coll.shutdown()
    return n / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--batch", type=int, nargs="*", default=[1, 8, 32, 64])
    ap.add_argument("--baseline-rev", default="27a2fd9", help="commit whose bare simulator is timed too ('none')")
    ap.add_argument("--json", action="store_true", help="time the bare simulator only, print JSON (baseline runs)")
    args = ap.parse_args()
    if args.json:
        print(json.dumps({f"{kind}{B}": max(fn(B, args.frames) for _ in range(args.repeats))
                          for B in args.batch for kind, fn in (("core", bench_core), ("sim", bench_sim))}))
        return
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    old = {}
    rev = args.baseline_rev
    if rev.lower() != "none":
        old = baseline.run(__file__, ["--json", "--frames", str(args.frames), "--repeats", str(args.repeats),
                                      "--batch", *map(str, args.batch)], rev)
    print("scene 1 (eth), 15 social-force pedestrians, random policy; frames = env decisions (0.02 s each)")
    print(f"{'B':>3} {'variant':<12} {'frames/s':>10} {'sim s/wall s':>13} {'vs bare sim':>12}")
    for B in args.batch:
        core = max(bench_core(B, args.frames) for _ in range(args.repeats))
        base = max(bench_sim(B, args.frames) for _ in range(args.repeats))
        for kind, v in (("core", core), ("sim", base)):
            o = old.get(f"{kind}{B}")
            if o is not None:
                print(f"{B:>3} {f'{kind}@{rev}':<12} {o:>10,.0f} {o * 0.02:>13.1f} {o / base:>11.2f}x")
            print(f"{B:>3} {kind:<12} {v:>10,.0f} {v * 0.02:>13.1f} {v / base:>11.2f}x"
                  + ("" if o is None else f"   {v / o:.2f}x {kind}@{rev}"))
        coll = max(bench_collector(B, args.frames) for _ in range(args.repeats))
        print(f"{B:>3} {'collector':<12} {coll:>10,.0f} {coll * 0.02:>13.1f} {coll / base:>11.2f}x")
        if B >= 8:
            multi = max(bench_collector(B, args.frames, multi=True) for _ in range(args.repeats))
            print(f"{B:>3} {'multisync':<12} {multi:>10,.0f} {multi * 0.02:>13.1f} {multi / base:>11.2f}x")


if __name__ == "__main__":
    main()
