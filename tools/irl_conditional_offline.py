"""The conditional estimator's reward updates alone (no env phase): val-split paired AUC per ZARA scene as the
updates go, for choosing its lr / step budget / sampler settings quickly (idc/algos/irl/conditional.py).

Run from the repository root after ``idc data fetch`` and ``idc goed build``::

    .venv/bin/python tools/irl_conditional_offline.py [--lr 3e-4] [--rounds 480] [--steps 3] [--samples 32]
        [--weight-decay 1e-3] [--min-std 0.3] [--max-std 1.0] [--broad 0.0] [--reports 8]

It draws from the same generators as ``idc irl train`` would not (no env phase, no warm start), so its
figures are close to but not those of a stage run. The lr follows the stage's cosine over ``--rounds``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goed", default=str(ROOT / "data" / "goed" / "goed.parquet"))
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--weight-decay", type=float, default=1e-3)
    ap.add_argument("--rounds", type=int, default=480)
    ap.add_argument("--steps", type=int, default=3, help="reward steps per round")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--samples", type=int, default=32)
    ap.add_argument("--min-std", type=float, default=0.3)
    ap.add_argument("--max-std", type=float, default=1.0)
    ap.add_argument("--broad", type=float, default=0.0)
    ap.add_argument("--reports", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--smoothness", action="store_true",
                    help="only print the val AUC of the no-learning score −‖v_{t+1} − v_t‖ (a memory of one step, "
                         "which σ does not have) and exit")
    args = ap.parse_args(argv)
    if not Path(args.goed).is_file():
        print(f"error: {args.goed}: no GOED; run idc data fetch and idc goed build first", file=sys.stderr)
        return 1

    import pandas as pd
    import torch

    from idc.algos.irl import conditional
    from idc.algos.irl import eval as irl_eval
    from idc.config import load_config
    from idc.envs.observation import SOCIAL_LAYOUT
    from idc.models.reward_net import RewardNet, make_reward_optimizer

    torch.set_num_threads(1)
    dt = load_config([]).data.dt
    df = pd.read_parquet(args.goed)
    train, val = df[df["split"] == "train"], df[df["split"] == "val"]
    if args.smoothness:
        import numpy as np

        for scene in sorted(val["scene"].unique()):
            v = val[val["scene"] == scene].sort_values(["episode", "step"], kind="stable")
            ep, st = v["episode"].to_numpy(), v["step"].to_numpy()
            a = v[["action_vx", "action_vy"]].to_numpy()
            rows = np.flatnonzero(np.r_[(ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1), False]
                                  & (np.hypot(a[:, 0], a[:, 1]) >= 0.2))  # the pairs of next_step_pairs
            prev = v[[f"f{i:02d}" for i in range(24)]].to_numpy()[rows, 22:24]  # σ_t's own velocity
            real, pert = irl_eval.next_step_pairs(v, dt)
            r = -np.linalg.norm(real[:, 22:24] - prev, axis=-1)
            p = -np.linalg.norm(pert[..., 22:24] - prev[:, None, :], axis=-1)
            kinds = irl_eval.kind_aucs(r, p)
            print(f"{scene}: smoothness score AUC {irl_eval.paired_auc(r, p):.3f} (rotations "
                  f"{kinds['auc/rotation']:.3f}, speed {kinds['auc/speed']:.3f})")
        return 0
    tr = conditional.expert_transitions(train, dt)
    net = RewardNet(SOCIAL_LAYOUT.names, SOCIAL_LAYOUT.version, seed=args.seed)
    with torch.no_grad():
        net.g[-1].bias.fill_(1.0)
    opt = make_reward_optimizer(net, args.lr, args.weight_decay)
    q = conditional.SamplingPolicy(min_std=args.min_std, max_std=args.max_std, seed=args.seed + 3)
    q_opt = torch.optim.Adam(q.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(args.seed)
    t0 = time.perf_counter()
    every = max(1, args.rounds // args.reports)
    for k in range(args.rounds):
        for g in opt.param_groups:
            g["lr"] = args.lr * 0.5 * (1 + math.cos(math.pi * k / args.rounds))
        m = conditional.conditional_update(net, opt, q, q_opt, tr, generator=gen, steps=args.steps,
                                           batch=args.batch, samples=args.samples, broad=args.broad)
        if (k + 1) % every == 0 or k + 1 == args.rounds:
            parts = []
            for scene in sorted(val["scene"].unique()):
                real, pert = irl_eval.next_step_pairs(val[val["scene"] == scene], dt)
                c = irl_eval.compare_aucs(net, real, pert)
                parts.append(f"{scene} {c['reward/auc']:.3f} (rot {c['reward/auc/rotation']:.3f}, speed "
                             f"{c['reward/auc/speed']:.3f}; margin {c['margin/auc']:+.3f})")
            print(f"round {k + 1:4d} ({(k + 1) * args.steps} steps, {time.perf_counter() - t0:.0f} s): loss "
                  f"{m['loss']:.3f}, q std {m['q_std']:.2f} m/s; val AUC " + "; ".join(parts), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
