"""Where does an IRL run's GOED reward loss come from? Diagnostics of a CIIRL checkpoint (docs/DEVIATIONS.md).

    python tools/irl_diagnose.py [--checkpoint PATH] [--episodes N] [--seed S] [override ...]

Loads ``outputs/irl/<scene>/checkpoint.pt`` (or ``--checkpoint``) with the config the overrides give (use the
run's own, e.g. ``scene=eth profile=paper``) and rolls out, from the same seeded GOED-replay start states of
every ``goed.scenes`` entry (``--episodes`` per scene, train split):

* the **teacher** of the warm start (:func:`idc.algos.irl.bc.tracking_action`: the replaced expert's own
  recorded track, i.e. a learner that walks like the expert), and
* the **learner** (the checkpoint's actor, stochastic as in the loop's sampling step; with ``--mean-action``
  also acting with the mean of its action distribution, which the loop's monitor never does),

and prints for each: outcomes, the discounted return of the loop's forward-RL objective (R_θ per decision,
−``irl.collision_penalty`` on collision, discount ``irl.rl_gamma``), the mean R_θ per decision and the
normalised reward loss L̃ of §8.5 (the monitor's estimator, against the training experts' histogram, divided
by the run's round-0 L_sq). If the teacher's return is higher than the learner's, the learner is not optimal
for its own reward (forward RL is what limits the loss); if lower, the reward's optimum is not the expert.

It also splits the learner's collisions (walls; a pedestrian whose closing speed exceeds the learner's, i.e.
a replayed pedestrian that walked into it; the pedestrian nearest at the start) and re-scores the learner
with pedestrian contact switched off (as ``irl.goed_contact=false``), which tells whether the episodes cut short by
collisions are what moves its histogram. ``--student`` adds the DAgger student of the warm start (a state-only
policy imitating the teacher, as after round 0 of the loop), scored the same way; ``--student-set KEY=VALUE``
changes its warm-start budgets (``irl.bc_*``) without touching the checkpoint's settings.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np


def _rollout(env, act_fn, seed: int, gamma: float, penalty: float, max_steps: int) -> dict:
    """One episode per env of ``env`` from seeds ``seed·1000 + i``; ``act_fn(td) -> td`` with an action."""
    import torch

    from idc.algos.irl import ciirl

    sim = env.sim
    B = sim.B
    td = env.reset(seeds=[int(seed) * 1000 + i for i in range(B)])
    ped0, _, m0 = sim.pedestrians()
    d0 = np.where(m0, np.hypot(ped0[..., 0] - sim.q[:, None, 0], ped0[..., 1] - sim.q[:, None, 1]), np.inf)
    partner0 = sim.crowd.recorded_ids()[np.arange(B), d0.argmin(1)]
    ret, disc, rsum, n = np.zeros(B), np.ones(B), np.zeros(B), np.zeros(B)
    psi, feats, prevs, ep = [], [], [], []
    coll = {"wall": 0, "walked_into": 0, "partner": 0, "n": 0}
    with torch.no_grad():
        for _ in range(max_steps):
            run = ~sim.done.copy()
            if not run.any():
                break
            td = act_fn(td)
            psi.append(ciirl.psi_from_td(td)[run])
            feats.append(ciirl.social_from_td(td)[run].double().numpy())
            prevs.append(ciirl.prev_velocity_from_td(td)[run].double().numpy())
            ep.append(np.flatnonzero(run))
            td = env.step(td)
            nxt = td["next"]
            collided = run & (sim.outcome == 2)
            r = nxt["reward"].squeeze(-1).numpy().astype(np.float64)
            social = np.where(collided, r + penalty, r)
            ret += run * disc * r
            disc *= np.where(run, gamma, 1.0)
            rsum += run * social
            n += run
            if collided.any():
                pp, pv, pm = sim.pedestrians()
                rid = sim.crowd.recorded_ids()
                for b in np.flatnonzero(collided):
                    pos, v = sim.q[b, :2], sim.qd[b, :2]
                    dd = np.where(pm[b], np.hypot(*(pp[b] - pos).T), np.inf)
                    k = int(dd.argmin())
                    coll["n"] += 1
                    if dd[k] > sim.robot.radius + sim.s.r_ped + 1e-6:
                        coll["wall"] += 1
                        continue
                    u = (pp[b, k] - pos) / max(float(dd[k]), 1e-9)
                    coll["walked_into"] += int(float(-pv[b, k] @ u) > float(v @ u))
                    coll["partner"] += int(rid[b, k] == partner0[b])
            td = nxt
    sample = ciirl.Sample(features=np.concatenate(feats), psi=np.concatenate(psi), episode=np.concatenate(ep),
                          outcomes=sim.outcome.copy(), lengths=n.astype(np.int64), prev=np.concatenate(prevs))
    return {"ret": ret, "r_mean": rsum / np.maximum(n, 1), "sample": sample, "coll": coll}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=None, help="IRL checkpoint (default: the run's own)")
    ap.add_argument("--episodes", type=int, default=128, help="GOED-replay episodes per scene and actor")
    ap.add_argument("--seed", type=int, default=900, help="start-state seed (episodes seed*1000 + i)")
    ap.add_argument("--student", action="store_true",
                    help="also redo the warm start (irl.bc_*) on a fresh learner and score that student")
    ap.add_argument("--student-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for the student's warm start only, e.g. irl.bc_rounds=8 (repeatable)")
    ap.add_argument("--mean-action", action="store_true",
                    help="also score the learner (and the student) acting with the mean of its action distribution")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. scene=eth profile=paper")
    args = ap.parse_args(argv)

    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from idc.algos.irl import ciirl
    from idc.algos.irl.bc import tracking_action
    from idc.algos.irl.reward_loss import RewardLossMonitor
    from idc.config import load_config
    from idc.envs.observation import reward_input_layout
    from idc.errors import IdcError
    from idc.models.reward_net import RewardNet, make_reward_optimizer
    from idc.stages import irl as irl_stage
    from idc.stages.algo_params import learner_params
    from idc.stages.sections import goed_replay_configs

    try:
        if args.episodes < 1:
            raise IdcError(f"--episodes must be >= 1, got {args.episodes}")
        cfg = load_config(list(args.overrides))
        irl = cfg.irl
        ckpt = args.checkpoint or irl_stage.irl_dir(cfg) / "checkpoint.pt"
        if not Path(ckpt).is_file():
            raise IdcError(f"{ckpt}: no IRL checkpoint there")
        lay = reward_input_layout(bool(irl.memory))
        net = RewardNet(lay.names, lay.version, hidden_sizes=irl.hidden, seed=cfg.seed)
        state = ciirl.IrlState(net=net, opt=make_reward_optimizer(net, irl.lr, irl.weight_decay),
                               frl=ciirl.make_forward_rl(learner_params(cfg), seed=cfg.seed + 1), monitor=RewardLossMonitor(),
                               generator=torch.Generator().manual_seed(int(cfg.seed)))
        rows = irl_stage._load_checkpoint(Path(ckpt), state, cfg)
        goed = irl_stage.load_goed(cfg)
    except IdcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    l0 = float(rows[0]["l_sq_goed"]) if rows else float("nan")
    _, hist = ciirl.expert_arrays(goed[goed["split"] == "train"], max_steps=irl.sample_max_steps)
    c = dataclasses.replace(cfg, irl=dataclasses.replace(irl, sample_goed=int(args.episodes)))
    social = ciirl.reward_fn(net)

    def acting(module, exploration):  # the module's policy under torchrl's exploration type
        def act(td):
            with set_exploration_type(exploration):
                return module(td)
        return act

    def teacher(sim):
        def act(td):
            td["action"] = torch.as_tensor(tracking_action(sim), dtype=torch.float32)
            return td
        return act

    rand, mean = ExplorationType.RANDOM, ExplorationType.DETERMINISTIC
    learner = state.frl.actor
    actors = [("teacher (expert track)", None, True), ("learner", acting(learner, rand), True),
              ("learner, no ped contact", acting(learner, rand), False)]
    if args.mean_action:
        actors.append(("learner, mean action", acting(learner, mean), True))
    if args.student:  # the loop's DAgger warm start, redone on a fresh learner under this reward
        from idc.algos.irl.bc import warm_start

        student_rl = ciirl.make_forward_rl(learner_params(cfg), seed=cfg.seed + 1)
        try:
            student_cfg = load_config([*args.overrides, *args.student_set])
        except IdcError as exc:
            print(f"error: --student-set: {exc}", file=sys.stderr)
            return 2
        warm_start(student_rl, student_cfg, social, goed=goed_replay_configs(student_cfg))
        actors.append(("DAgger student", acting(student_rl.actor, rand), True))
        if args.mean_action:
            actors.append(("student, mean action", acting(student_rl.actor, mean), True))

    print(f"checkpoint {ckpt}: {state.round - 1} rounds after the baseline, round-0 L_sq {l0:.4f}; {args.episodes} GOED-replay episodes "
          f"per scene ({', '.join(cfg.goed.scenes)}), gamma {irl.rl_gamma}")
    print(f"{'actor':24s} {'return':>8s} {'R/step':>7s} {'L~':>6s} {'goal':>5s} {'coll':>5s} {'t-out':>5s}")
    for label, policy, contact in actors:
        res = []
        for j in range(len(cfg.goed.scenes)):
            env = ciirl.build_irl_env(c, f"sample_goed:{j}", social, goed_replay_configs(c))
            if not contact:  # what irl.goed_contact=false does: the learner walks through the pedestrians
                env.sim.s = dataclasses.replace(env.sim.s, ped_contact=False)
            act = teacher(env.sim) if policy is None else policy
            res.append(_rollout(env, act, args.seed + j, irl.rl_gamma, irl.collision_penalty,
                                irl.sample_max_steps))
        sample = ciirl.merge([r["sample"] for r in res])  # scored like the loop's sampled episodes
        l_sq = ciirl.sample_stats(sample, hist, net, estimator=irl.monitor_estimator)["l_sq"]
        out = sample.outcomes
        print(f"{label:24s} {np.concatenate([r['ret'] for r in res]).mean():8.3f} "
              f"{np.concatenate([r['r_mean'] for r in res]).mean():7.3f} {l_sq / l0:6.3f} {np.mean(out == 1):5.2f} "
              f"{np.mean(out == 2):5.2f} {np.mean(out == 3):5.2f}")
        if label == "learner":
            cl = {k: sum(r["coll"][k] for r in res) for k in res[0]["coll"]}
            n = max(cl["n"], 1)
            peds = max(cl["n"] - cl["wall"], 1)
            coll_line = (f"learner collisions: {cl['n']}, {cl['wall'] / n:.0%} with walls; of those with pedestrians, "
                         f"{cl['walked_into'] / peds:.0%} by a pedestrian closing faster than the learner (a replayed "
                         f"pedestrian walked into it), {cl['partner'] / peds:.0%} with the one nearest at the start")
    print(coll_line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
