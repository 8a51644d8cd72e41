"""Warm start of the CIIRL learner by imitation of the GOED experts (DAgger), before IRL round 1.

LABELLED DEVIATION [P] (docs/DEVIATIONS.md, "MEDIRL / CIIRL loop"): MODEL.md §8.7 says the forward-RL
learner is "warm-started"; from a random initialisation the learner was a poor walker for hundreds of rounds
(it collided in 50–85 % of its GOED-replay episodes), so the visitation the reward is fitted against was far
from the experts'. As in GAIL/GCL-style IRL, the learner is first cloned from the demonstrations:

* **Teacher** (:func:`tracking_action`): in the GOED-replay env E_G the learner takes the place of a removed
  target agent whose recorded track p_E(t) is known (:meth:`idc.envs.replay.ReplayData.target_position`).
  The teacher's velocity command is

      a = clip((p_E(t + Δt_A) − p(t)) / Δt_A / v_max, −1, 1)          (per axis, v_max = 1.5 m/s)

  i.e. exactly the expert's velocity while the learner is on the track (p = p_E(t)), and a correction back
  to it when it has drifted. Past the end of the track p_E is held at the last sample, the goal.
* **DAgger** (Ross, Gordon & Bagnell 2011; :func:`warm_start`): round 0 rolls out the teacher for
  ``irl.bc_frames`` decisions in the GOED-replay envs of the *train* split (validation pedestrians stay held
  out), later rounds (``irl.bc_rounds`` in all) the student's mean action, every visited state labelled with
  the teacher's action. After each round the actor mean tanh(MLP(s)) is fitted to all labels so far (MSE)
  and the critic to the discounted returns (γ = ``irl.rl_gamma``) of the rollouts under the current R_θ and
  the −``irl.collision_penalty`` of a collision (unfinished tails bootstrapped with 0), ``irl.bc_epochs``
  passes of Adam (lr ``irl.bc_lr``) over minibatches of 512.

Round 0 of the IRL loop (the monitor's baseline) is still the untrained learner; the warm start runs after
its measurement and before round 1's forward RL (:func:`idc.stages.irl._train`). Hand-written: torchrl has no
DAgger; the loop is :func:`idc.algos.rl.dagger.dagger`, shared with the robot's warm start
:func:`idc.algos.rl.trainer.pretrain_bc` (a scripted teacher there, the experts' tracks here).
"""

from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["check_bc_config", "tracking_action", "warm_start"]


def tracking_action(sim) -> np.ndarray:
    """Teacher action (B, 2) in [−1, 1] for every env of a GOED-replay :class:`~idc.envs.nav_core.NavSim`
    (mode ``adm``, crowd :class:`~idc.envs.replay.ReplayCrowd`): head for the replaced expert's recorded
    position one decision ahead, p_E(t + Δt_A), linearly interpolated between its samples (module
    docstring)."""
    data = sim.crowd.data
    dt = float(sim.s.decision_dt)
    ep = np.maximum(sim.crowd.episode, 0)
    x = (sim.t + dt) / data.sample_dt
    j = np.floor(x + 1e-9).astype(np.int64)
    f = np.clip(x - j, 0.0, 1.0)[:, None]
    f[f < 1e-9] = 0.0
    target = (1.0 - f) * data.target_position(ep, j) + f * data.target_position(ep, j + 1)
    return np.clip((target - sim.q[:, :2]) / dt / float(sim.pm.v_max), -1.0, 1.0)


def check_bc_config(irl) -> None:
    """ConfigError for bad ``irl.bc_*`` keys."""
    from idc.errors import ConfigError

    if int(irl.bc_rounds) < 0:
        raise ConfigError(f"irl.bc_rounds must be >= 0 (0 = no warm start), got {irl.bc_rounds}")
    if int(irl.bc_rounds) > 0:
        if int(irl.bc_frames) < 1:
            raise ConfigError(f"irl.bc_frames must be >= 1, got {irl.bc_frames}")
        if int(irl.bc_epochs) < 1:
            raise ConfigError(f"irl.bc_epochs must be >= 1, got {irl.bc_epochs}")
        if not float(irl.bc_lr) > 0:
            raise ConfigError(f"irl.bc_lr must be > 0, got {irl.bc_lr}")
    if int(irl.bc_hold_rounds) < 0:
        raise ConfigError(f"irl.bc_hold_rounds must be >= 0, got {irl.bc_hold_rounds}")
    if irl.bc_log_std is not None and not math.isfinite(float(irl.bc_log_std)):
        raise ConfigError(f"irl.bc_log_std must be a finite number or null, got {irl.bc_log_std}")


def warm_start(frl, cfg, social_fn, progress=None, goed=None) -> dict[str, float]:
    """DAgger warm start (module docstring) of the learner ``frl`` (:class:`idc.algos.irl.forward_rl.ForwardRL`) in
    fresh GOED-replay sims (train split, one per ``goed.scenes`` entry, ``irl.goed_envs`` envs each, seeds
    ``cfg.seed + 7919 + j``) with reward ``social_fn``. Sets the actor's log σ to ``irl.bc_log_std`` if given.
    Returns ``bc_*`` figures for the curve row."""
    from idc.algos.irl.envs import goed_config, goed_contact, learner_config
    from idc.algos.rl.dagger import dagger
    from idc.models.policy import log_std, mean_net
    from idc.params import make_sim

    irl = cfg.irl  # validated by check_bc_config in idc.stages.irl.run
    sims = [goed_contact(make_sim(learner_config(goed_config(goed, j)), batch_size=int(irl.goed_envs),
                                  mode="adm", social_fn=social_fn, seed=int(cfg.seed) + 7919 + j), cfg)
            for j, sc in enumerate(cfg.goed.scenes)]
    for s in sims:
        s.reset()
    gen = torch.Generator().manual_seed(int(cfg.seed) + 7919)
    steps = math.ceil(int(irl.bc_frames) / sum(s.B for s in sims))  # decisions per sim and DAgger round
    res = dagger(sims, mean_net(frl.actor), frl.critic.module, tracking_action, rounds=int(irl.bc_rounds),
                 steps=steps, epochs=int(irl.bc_epochs), lr=float(irl.bc_lr), gamma=float(irl.rl_gamma),
                 generator=gen, progress=progress)
    if irl.bc_log_std is not None:
        with torch.no_grad():
            log_std(frl.actor).fill_(float(irl.bc_log_std))
    return {f"bc_{k}": v for k, v in res.items()}
