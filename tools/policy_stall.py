"""Does a torque policy drive, or stand still pushing against friction? (docs/RECIPES.md#a2c_scratch)

    .venv/bin/python tools/policy_stall.py outputs/rl/<run> [--set experiment=a2c_scratch ...] [--envs 40]

Runs the mean action of the run's actor (``policy.pt``, or ``checkpoint.pt`` of a run in progress) in
``--envs`` episodes of eth and corridor (half each) of the config composed from ``--set`` overrides, and
prints the episodes' outcomes and, between ``--from`` and ``--to`` seconds, the share of the running steps
slower than 0.1 m/s, the median driving force |F| in them, and their mean R_f per step in units of c_f.

R_f (Eq. 18) is 0 only when |F| is below the dead zone ``reward.F_eps``. Below the wheels' Coulomb friction
(4 tau_c / r = 10.7 N for the default FMWR) the robot barely moves, so a policy can collect R_f at rest.
Bad input is a one-line error, exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _actor_state(run: Path) -> dict:
    if (run / "policy.pt").is_file():
        from idc.models import policy as pol

        return pol.read_checkpoint(run / "policy.pt")["actor"]
    if (run / "checkpoint.pt").is_file():
        from idc.algos.rl.trainer import read_checkpoint

        return read_checkpoint(run / "checkpoint.pt")["actor"]
    raise FileNotFoundError(f"{run}: neither policy.pt nor checkpoint.pt")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--set", nargs="*", default=["experiment=a2c_scratch"], help="config overrides of the run")
    ap.add_argument("--envs", type=int, default=40)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--from", dest="t0", type=float, default=20.0)
    ap.add_argument("--to", dest="t1", type=float, default=30.0)
    a = ap.parse_args(argv)
    try:
        import torch

        from idc.config import load_config
        from idc.envs.task import Outcome
        from idc.models import policy as pol
        from idc.stages import rl_setup, sections

        cfg = load_config([*a.set, "env.train_scenes=[eth,corridor]", "tracking.enabled=false"])
        sim = rl_setup.make_batch_sim(cfg, a.envs, social_fn=rl_setup.make_social_fn(cfg), seed=a.seed,
                                      scenes=sections.train_scenes(cfg))
        nets = pol.make_policy(cfg, sim.obs_dim, sim.act_dim, seed=0)
        nets.actor.load_state_dict(_actor_state(a.run))
    except Exception as exc:  # noqa: BLE001 (one line, whatever failed)
        print(f"error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)
        return 2
    mean = pol.mean_net(nets.actor)
    sim.reset()
    obs = sim.observe()
    dt = sim.s.decision_dt
    F, V, R = [], [], []
    with torch.inference_mode():
        for k in range(round(a.t1 / dt)):
            running = ~sim.done
            out = sim.step(mean(torch.as_tensor(obs, dtype=torch.float32)).numpy())
            obs = out["obs"]
            if k * dt >= a.t0:
                F.append(np.hypot(*out["log"]["driving_force"][running, :2].T))
                V.append(np.hypot(*out["log"]["velocity"][running, :2].T))
                R.append(out["terms"]["force"][running])
        while not sim.done.all():
            out = sim.step(mean(torch.as_tensor(obs, dtype=torch.float32)).numpy())
            obs = out["obs"]
    oc = sim.outcome
    print(f"{a.run}: {a.envs} episodes (eth, corridor), mean action: "
          + ", ".join(f"{o.name.lower()} {int(np.sum(oc == o))}" for o in Outcome if o != Outcome.RUNNING))
    F, V, R = map(np.concatenate, (F, V, R))
    slow = V < 0.1
    if not F.size:
        print(f"no episode was running between {a.t0:g} and {a.t1:g} s")
        return 0
    line = f"{a.t0:g}-{a.t1:g} s: {F.size} running steps, {slow.mean():.0%} slower than 0.1 m/s"
    if slow.any():
        line += (f"; in those, median |F| {np.median(F[slow]):.1f} N (F_eps {cfg.reward.F_eps:g} N) and R_f "
                 f"{R[slow].mean() / cfg.reward.c_f:.2f} x c_f per step")
    print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
