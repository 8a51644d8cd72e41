"""Benchmark: the actor-critic update alone, on one real training batch: ``idc.algos.rl.actor_critic.update`` (plain
tensors) against the torchrl-loss path it replaced (``A2CLoss`` / ``ClipPPOLoss`` on TensorDict minibatches,
the update loop of idc/algos/rl/trainer.py up to ae33dbb, reproduced here as :func:`torchrl_update`).

Run:  .venv/bin/python bench/bench_update.py [--algo ppo_fast] [--repeats 7] [overrides ...]

One batch of ``algo.frames_per_batch`` frames is collected from the training env with the initial actor;
each repeat runs both updates, interleaved (so that both see the same machine load), each from the same
copy of the networks and a fresh Adam, and with the same minibatch order (global torch RNG reseeded). Prints
the median and best ms per update of each and their ratio, and the largest difference between the two
resulting parameter sets (the same algorithm: float32 rounding only).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time


def torchrl_update(params, actor, critic, optim, gae, data) -> None:
    """The update of idc/algos/rl/trainer.py at ae33dbb: torchrl's losses on TensorDict minibatches."""
    import torch
    from torchrl.objectives import A2CLoss, ClipPPOLoss

    common = {"entropy_bonus": True, "entropy_coeff": params.entropy_coef, "critic_coeff": params.value_coef,
              "loss_critic_type": "l2"}
    loss = (ClipPPOLoss(actor, critic, clip_epsilon=params.clip_epsilon, normalize_advantage=False, **common)
            if params.algo == "ppo" else A2CLoss(actor, critic, **common))
    for _ in range(params.epochs):
        with torch.no_grad():
            gae(data)
        flat = data.reshape(-1)
        perm = torch.randperm(flat.numel())
        for chunk in perm.chunk(params.minibatches):
            mb = flat[chunk]
            if params.normalize_advantage:
                adv = mb.get("advantage")
                mb.set("advantage", (adv - adv.mean()) / (adv.std() + 1e-8))
            out = loss(mb)
            total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
            if not torch.isfinite(total):
                raise RuntimeError("non-finite loss")
            optim.zero_grad(set_to_none=True)
            total.backward()
            gn = torch.nn.utils.clip_grad_norm_(loss.parameters(), params.grad_clip)
            if not torch.isfinite(gn):
                raise RuntimeError("non-finite gradient")
            optim.step()
            float(out["loss_objective"].detach()), float(out["loss_critic"].detach()), float(gn)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="ppo_fast")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args()

    import torch

    from idc.algos.rl import actor_critic as ac
    from idc.config import load_config
    from idc.stages import rl_setup
    from idc.stages.sections import train_scenes

    cfg = load_config([f"algo={args.algo}", "reward.social=false", "tracking.enabled=false", "rl.bc_frames=0",
                       *args.overrides])
    tr = rl_setup.make_trainer(cfg, scenes=train_scenes(cfg))
    tr.start_collector()
    data = next(tr._iter)
    tr.close()
    p = tr.params.update
    print(f"config: algo={args.algo} ({p.algo}), batch {data.numel()} frames {tuple(data.shape)}, "
          f"epochs x minibatches = {p.epochs} x {p.minibatches}; torch threads {torch.get_num_threads()}")

    def run(which):
        actor, critic = copy.deepcopy(tr.nets.actor), copy.deepcopy(tr.nets.critic)
        optim = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=cfg.algo.lr,
                                 weight_decay=cfg.algo.weight_decay)
        gae = ac.make_gae(p, critic)
        batch = data.clone()
        torch.manual_seed(123)
        t0 = time.perf_counter()
        if which == "new":
            ac.update(p, actor, critic, optim, gae, batch)
        else:
            torchrl_update(p, actor, critic, optim, gae, batch)
        dt = time.perf_counter() - t0
        return dt, [x.detach() for x in (*actor.parameters(), *critic.parameters())]

    times = {"torchrl": [], "new": []}
    params = {}
    run("new"), run("torchrl")  # warm-up
    for _ in range(args.repeats):
        for which in ("torchrl", "new"):
            dt, params[which] = run(which)
            times[which].append(dt)
    diff = max(float((a - b).abs().max()) for a, b in zip(params["new"], params["torchrl"]))
    scale = max(float(a.abs().max()) for a in params["torchrl"])
    for which, ts in times.items():
        print(f"{which:<8} update: median {statistics.median(ts) * 1e3:7.1f} ms, best {min(ts) * 1e3:7.1f} ms "
              f"({args.repeats} repeats)")
    print(f"new / torchrl: median {statistics.median(times['new']) / statistics.median(times['torchrl']):.2f}, "
          f"best {min(times['new']) / min(times['torchrl']):.2f}")
    print(f"largest parameter difference after one update: {diff:.3g} (largest |parameter| {scale:.3g})")


if __name__ == "__main__":
    main()
