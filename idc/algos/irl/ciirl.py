"""The CIIRL loop of MODEL.md §8.7: MaxEnt deep IRL with interactive exploration, all batched.

One IRL round k ≥ 1 (A23: 480 outer rounds, each with a warm-started forward-RL phase):

1. **Forward RL** (:func:`idc.algos.irl.forward_rl.forward_rl`): a warm-started learner on the current reward,
   updated by :func:`idc.algos.rl.actor_critic.update` (the update of ``idc rl train``): clipped PPO
   (``irl.rl_algo = ppo``, ``irl.rl_epochs`` passes per batch; [P]) or the §8.7 A2C (``a2c``), with
   ``GAE(vectorized=True)`` and one torchrl ``Collector`` per environment over its batched
   :class:`idc.algos.irl.envs.TaskNavEnv`.
   The learner is the ADM point mass (mode ``adm``: 24-D state of §5.2, velocity actions every 0.4 s).
   Per-step reward R_θ(σ(s_{t+1})) (NavSim's ``social`` term with c_s = 1; the scale Δt/0.4 is 1 at 0.4 s),
   −10 on collision (terminal), the goal absorbing with zero reward (terminal, c_com = 0, no bootstrap),
   time-outs bootstrapped. Decisions split 70/30 between GOED-replay E_G (one env per ZARA scene) and the
   random-walk TE: the split is in the batch sizes (``irl.goed_envs`` per scene vs ``irl.te_envs``, same
   ``irl.rl_steps``). Entropy bonus β = ``irl.entropy_coef`` (10⁻³, [P]) keeps π near the soft-optimal
   MaxEnt policy. Two measured deviations from §8.7/§9 [P] (see conf/irl/default.yaml): γ = 0.9 per 0.4 s
   decision, so that the discounted cost of living, ≤ 1/(1 − γ) = 10 with R_θ ∈ [−1, 0], never exceeds the
   −10 of a collision (with 0.99 the learner learned to crash within rounds; with 0.95 once R_θ drifted below
   −0.5), and lr 3·10⁻⁴ with 6 minibatch steps per update (at 10⁻⁴ the policy had not moved after 25
   rounds; at 10⁻³ its tanh mean saturated within 5 rounds). R_θ's output bias starts at
   ``irl.reward_init_bias`` = 1 (R ≈ −0.12 everywhere) for the same reason. The learner is warm-started once,
   after round 0 and before round 1, by DAgger imitation of the GOED experts (``irl.bc_rounds``,
   :func:`idc.algos.irl.bc.warm_start`, called by :mod:`idc.stages.irl`); for ``irl.bc_hold_rounds`` rounds
   after it only the critic learns (``forward_rl(critic_only=True)``).
2. **Sampling** (:func:`idc.algos.irl.sampling.sample_episodes`): stochastic rollouts of π_k from ``irl.sample_goed`` GOED start
   states per E_G batch and ``irl.sample_te`` TE episodes (one batched ``env.rollout`` each; only the first
   episode of every env is kept). Their states σ_0 … σ_{T−1} (the decision states, like the GOED rows,
   which drop the terminal frame) form B_π, normalised exactly as RewardNet expects
   (:data:`idc.envs.observation.SOCIAL_LAYOUT`).
3. **Reward update**: ``irl.reward_steps`` Adam steps of :func:`idc.algos.irl.maxent.reward_update`
   (``irl.estimator = maxent`` or ``logistic``; batches of ``irl.batch`` expert and policy states, the
   policy states optionally pooled over rounds, ``irl.replay``), or, with ``irl.estimator = conditional``
   (the default), of :func:`idc.algos.irl.conditional.conditional_update`: the one-step MaxEnt likelihood of the
   expert transitions with a learned sampling policy (no learner states needed; the env phase, steps 1, 2
   and 4, then runs only every ``irl.env_every`` rounds, :func:`env_round`). docs/DEVIATIONS.md.
4. **Monitor**: the §8.5 reward loss (``irl.monitor_estimator``: the cross-cluster estimate without the
   sampling floor, :func:`idc.algos.irl.reward_loss.squared_error_unbiased`, or the plug-in Eq. (10)) of the E_G
   and TE visitation against the expert histogram (each GOED episode's first ``irl.sample_max_steps`` rows),
   normalised to 1 at the first report (:class:`idc.algos.irl.reward_loss.RewardLossMonitor`), and the learner's
   success rates. The visitation pools the sampled episodes and the round's forward-RL decision states of
   the same environment (:func:`sample_stats` says why); round 0 collects the same amount with the
   untrained policy (no update) and is the baseline.

The 24-D normalised σ of a learner state is read off the env output without recomputation: the ADM state's
columns 2–23 are σ's columns 0–21 (goal vector, boundary distances, 4 neighbours, same normalisation) and σ's
own velocity is the ``velocity`` column of the step log ÷ 1.5 m/s. The descriptor ψ of §8.5 needs the raw
goal distance and the episode's initial distance; :class:`TaskNavEnv` adds the episode's (start, goal) as a
``task`` key for that. Nothing here loops over single envs; the only Python loops are over iterations,
minibatches and environments.

Modules: this one holds the round (:func:`irl_round`) and its state (:class:`IrlState`); the steps live in
:mod:`idc.algos.irl.forward_rl` (1), :mod:`idc.algos.irl.sampling` (2, 4), :mod:`idc.algos.irl.expert` (the
expert side) and :mod:`idc.algos.irl.envs` (the envs); their public names are importable from here too.

With ``irl.workers = 1`` (the default) the envs of :data:`REMOTE_ENVS` step in a worker process
(:mod:`idc.algos.irl.workers`) while this process steps the others, so steps 1 and 2 use two cores; the
updates, the monitor and the reward stay here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from idc.algos.irl import reward_loss
from idc.algos.irl.envs import (
    REMOTE_ENVS,
    IrlEnvs,
    TaskNavEnv,
    build_irl_env,
    goed_config,
    goed_contact,
    learner_config,
    make_irl_envs,
    make_task_env,
    reward_fn,
    worker_setup,
)
from idc.algos.irl.expert import expert_arrays, expert_reference_l_sq
from idc.algos.irl.forward_rl import ForwardRL, draw_seed, forward_rl, is_remote, make_forward_rl
from idc.algos.irl.sampling import (
    Sample,
    merge,
    prev_velocity_from_td,
    psi_from_td,
    sample_episodes,
    sample_stats,
    social_from_td,
)
from idc.algos.rl.actor_critic import LearnerParams

#: the loop's public names; the ones defined in the modules of its steps are re-exported from here
__all__ = [
    "MONITOR_KEYS", "REMOTE_ENVS", "ForwardRL", "IrlEnvs", "IrlState", "LearnerParams", "Sample", "TaskNavEnv",
    "build_irl_env", "check_estimator_config", "env_round", "expert_arrays", "expert_reference_l_sq",
    "forward_rl", "goed_config", "goed_contact", "irl_round", "learner_config", "make_forward_rl",
    "make_irl_envs", "make_task_env", "merge", "prev_velocity_from_td", "psi_from_td", "replay_policy_states", "reward_fn", "reward_lr",
    "sample_episodes", "sample_stats", "social_from_td", "worker_setup",
]


@dataclass
class IrlState:
    """Everything a round changes (and a checkpoint stores)."""

    net: nn.Module  # RewardNet
    opt: torch.optim.Optimizer
    frl: ForwardRL
    monitor: reward_loss.RewardLossMonitor
    generator: torch.Generator
    round: int = 0  # rounds completed (0: nothing done yet)
    replay: list = dataclasses.field(default_factory=list)  # learner states (M_k, 24) of past rounds (irl.replay)
    sampler: nn.Module | None = None  # irl.estimator=conditional: the sampling policy q_φ and its optimizer
    sampler_opt: torch.optim.Optimizer | None = None

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(), "frl": self.frl.state_dict(),
                "monitor": self.monitor.state_dict(), "generator": self.generator.get_state(),
                "torch_rng": torch.get_rng_state(), "round": int(self.round), "replay": list(self.replay),
                **({"sampler": self.sampler.state_dict(), "sampler_opt": self.sampler_opt.state_dict()}
                   if self.sampler is not None else {})}

    def load_state_dict(self, st: dict) -> None:
        self.net.load_state_dict(st["net"])
        self.opt.load_state_dict(st["opt"])
        self.frl.load_state_dict(st["frl"])
        self.monitor.load_state_dict(st["monitor"])
        self.generator.set_state(st["generator"])
        torch.set_rng_state(st["torch_rng"])
        self.round = int(st["round"])
        self.replay = list(st.get("replay", []))
        if self.sampler is not None and "sampler" in st:
            self.sampler.load_state_dict(st["sampler"])
            self.sampler_opt.load_state_dict(st["sampler_opt"])


def _env_clusters(visits: Sequence[Sequence[np.ndarray]]) -> list[np.ndarray]:
    """Forward-RL ψ of batched envs (per batched env i: one (B_i, T, 4) array per iteration) as one
    (B_i, iterations·T, 4) array per batched env: row j is env j over all iterations (one cluster)."""
    return [np.concatenate(list(v), axis=1) for v in visits if len(v)]


def reward_lr(irl, k: int) -> float:
    """The reward net's learning rate in round k: ``irl.lr`` (``irl.lr_schedule = constant``) or a cosine
    from ``irl.lr`` at round 0 to 0 at round ``irl.rounds`` (``cosine``). A function of k and ``irl.rounds``
    only, so a resumed run with the same ``irl.rounds`` follows the same schedule."""
    from idc.errors import ConfigError

    if irl.lr_schedule == "constant":
        return float(irl.lr)
    if irl.lr_schedule == "cosine":
        frac = min(max(k / max(int(irl.rounds), 1), 0.0), 1.0)
        return float(irl.lr) * 0.5 * (1.0 + math.cos(math.pi * frac))
    raise ConfigError(f"irl.lr_schedule must be constant or cosine, got {irl.lr_schedule!r}")


def check_estimator_config(irl) -> None:
    """ConfigError (exit 2) for bad estimator settings (``irl.estimator``, ``irl.replay*``, ``irl.env_every``,
    ``irl.cond_samples``, ``irl.sampler_*``)."""
    from idc.algos.irl.maxent import LOSSES
    from idc.errors import ConfigError

    if irl.estimator not in (*LOSSES, "conditional"):
        raise ConfigError(f"irl.estimator must be one of {', '.join(LOSSES)}, conditional; got {irl.estimator!r}")
    if int(irl.env_every) < 1:
        raise ConfigError(f"irl.env_every must be >= 1, got {irl.env_every}")
    if int(irl.cond_samples) < 1:
        raise ConfigError(f"irl.cond_samples must be >= 1, got {irl.cond_samples}")
    if not 0.0 <= float(irl.sampler_broad) <= 1.0:
        raise ConfigError(f"irl.sampler_broad must be in [0, 1], got {irl.sampler_broad}")
    if not 0 < float(irl.sampler_min_std) <= float(irl.sampler_max_std):
        raise ConfigError(f"need 0 < irl.sampler_min_std <= irl.sampler_max_std, got "
                          f"{irl.sampler_min_std} and {irl.sampler_max_std}")
    if int(irl.replay) < 0:
        raise ConfigError(f"irl.replay must be >= 0 (0 = every round), got {irl.replay}")
    if int(irl.replay_states) < 0:
        raise ConfigError(f"irl.replay_states must be >= 0 (0 = all), got {irl.replay_states}")
    if bool(irl.memory) and irl.estimator != "conditional":
        raise ConfigError(f"irl.memory=true needs irl.estimator=conditional (the {irl.estimator} estimator "
                          "scores single states, which carry no previous velocity); set irl.memory=false")
    if float(irl.anchor) < 0:
        raise ConfigError(f"irl.anchor must be >= 0, got {irl.anchor}")


def replay_policy_states(state: IrlState, fresh: torch.Tensor, irl) -> torch.Tensor:
    """B_π of this round's reward update: this round's learner states ``fresh`` appended to the replay of
    ``state`` (at most ``irl.replay_states`` of them, drawn with ``state.generator``), then the states of
    the last ``irl.replay`` rounds (0: all rounds so far) pooled. With ``irl.replay = 1`` (§8.7) only this
    round's states, and nothing is kept. A pool over rounds is Guided Cost Learning's background sample
    (the samples of every past sampling policy; Finn et al. 2016), here with uniform weights."""
    if int(irl.replay) == 1:
        state.replay = []
        return fresh
    keep = fresh
    cap = int(irl.replay_states)
    if cap and fresh.shape[0] > cap:
        keep = fresh[torch.randperm(fresh.shape[0], generator=state.generator)[:cap]]
    state.replay.append(keep.clone())
    if int(irl.replay) > 0:
        del state.replay[: -int(irl.replay)]
    return torch.cat([*state.replay[:-1], fresh]) if len(state.replay) > 1 else fresh


def env_round(irl, k: int) -> bool:
    """Whether round k runs the env phase (forward RL, sampling, monitor): every ``irl.env_every`` rounds,
    round 0 (the baseline) and the last round always."""
    every = max(1, int(irl.env_every))
    return k % every == 0 or k >= int(irl.rounds)


#: curve columns of the env phase, NaN in rounds without one (``irl.env_every`` > 1)
MONITOR_KEYS = ("loss_goed", "loss_te", "l_sq_goed", "l_sq_te", "l_sq_plugin_goed", "l_sq_plugin_te",
                "l_sq_u_goed", "l_sq_u_te", "success_goed", "success_te", "collision_goed", "collision_te",
                "steps_goed", "steps_te", "monitor_states_goed", "monitor_states_te", "reward_policy")


def irl_round(state: IrlState, envs: IrlEnvs, expert_feats: torch.Tensor, expert_hist: np.ndarray, irl,
              seed: int, transitions=None) -> dict[str, float]:
    """One CIIRL round (module docstring); round 0 collects without learning (the untrained policy sets the
    monitor's baseline). Seeds of every env are functions of (``seed``, round), so a resumed run repeats an
    uninterrupted one. Returns the curve row; raises :class:`NonFiniteError` (state of the reward net
    restored by :func:`idc.algos.irl.maxent.reward_update`).

    ``irl.estimator = conditional`` updates the reward by :func:`idc.algos.irl.conditional.conditional_update` on
    the expert ``transitions`` (:func:`idc.algos.irl.conditional.expert_transitions`) with the sampling policy
    ``state.sampler``; its env phase (the learner in the envs, trained on the current R_θ, and the monitor)
    runs only in the rounds of :func:`env_round`, the others' monitor columns are NaN."""
    import time

    from idc.algos.irl.maxent import reward_update

    k = state.round
    row: dict[str, float] = {"round": k}
    conditional = irl.estimator == "conditional"
    t0 = t1 = t2 = time.perf_counter()
    if not conditional or env_round(irl, k):
        policy = _env_phase(state, envs, expert_hist, irl, seed, k, row)
        t1, t2 = row.pop("_t1"), row.pop("_t2")
    else:
        policy = None
        row.update(dict.fromkeys(MONITOR_KEYS, math.nan))
    row["reward_lr"] = reward_lr(irl, k)
    for group in state.opt.param_groups:
        group["lr"] = row["reward_lr"]
    if conditional:
        from idc.algos.irl.conditional import conditional_update

        if transitions is None or state.sampler is None:
            raise ValueError("irl.estimator=conditional needs the expert transitions and state.sampler")
        out = conditional_update(state.net, state.opt, state.sampler, state.sampler_opt, transitions,
                                 generator=state.generator, steps=irl.reward_steps, batch=irl.batch,
                                 samples=int(irl.cond_samples), broad=float(irl.sampler_broad),
                                 broad_std=float(irl.sampler_init_std), anchor=float(irl.anchor),
                                 level=float(irl.reward_init_bias))
        row["maxent_loss"] = out["loss"]
        row["g_expert"] = out["g_expert"]
        row["sampler_ess"], row["sampler_std"] = out["ess"], out["q_std"]
    else:
        contrast = replay_policy_states(state, policy, irl)
        row["replay_states"] = int(contrast.shape[0])
        row["maxent_loss"] = reward_update(state.net, state.opt, expert_feats, contrast,
                                           generator=state.generator, steps=irl.reward_steps, batch=irl.batch,
                                           loss=irl.estimator)
    with torch.no_grad():
        row["reward_expert"] = float(state.net(expert_feats).mean())
        if policy is not None:
            row["reward_policy"] = float(state.net(policy).mean())
    t3 = time.perf_counter()
    row.update({"time_rl": t1 - t0, "time_sample": t2 - t1, "time_reward": t3 - t2})
    state.round = k + 1
    return row


def _env_phase(state: IrlState, envs: IrlEnvs, expert_hist: np.ndarray, irl, seed: int, k: int,
               row: dict) -> torch.Tensor:
    """Steps 1, 2 and 4 of round k (forward RL, sampling, monitor) into ``row`` (with the clock readings
    ``_t1``, ``_t2`` after steps 1 and 2); returns the sampled learner states B_π (normalised σ)."""
    import time

    visits: list[list[np.ndarray]] = [[] for _ in envs.train]
    for j, env in enumerate(envs.train):
        env.set_seed(int(seed) * 7919 + k * 101 + j)
    if envs.worker is not None:  # the worker's envs compute R_θ(σ) with its copy of the net
        envs.worker.load_reward(state.net)
    # after a DAgger warm start (irl.bc_rounds > 0) the actor is held for irl.bc_hold_rounds rounds while the
    # reward adapts to the cloned learner (the critic keeps learning); idc.algos.irl.bc
    rl = forward_rl(state.frl, envs.train, irl.rl_steps, irl.rl_iterations, state.generator, visits,
                    learn=k > 0, critic_only=irl.bc_rounds > 0 and 1 <= k <= irl.bc_hold_rounds)
    row.update({f"rl_{n}": v for n, v in rl.items()})
    row["_t1"] = time.perf_counter()
    base = (int(seed) * 1_000_003 + k) * 100
    cap = int(irl.sample_max_steps)
    seeds = [(e, base + j) for j, e in enumerate(envs.sample_goed)] + [(envs.sample_te, base + 99)]
    for e, sd in seeds:  # the worker samples while this process does
        if is_remote(e):
            e.begin_sample(state.frl.actor, sd, cap, torch_seed=draw_seed(state.generator))
    got = {id(e): sample_episodes(e, state.frl.actor, sd, max_steps=cap) for e, sd in seeds if not is_remote(e)}
    got.update({id(e): e.end_sample() for e, _ in seeds if is_remote(e)})
    goed = merge([got[id(e)] for e in envs.sample_goed])
    te = got[id(envs.sample_te)]
    row["_t2"] = time.perf_counter()
    n_g = len(envs.train_goed)
    est = irl.monitor_estimator
    # one extra_psi list per environment: E_G pools the GOED scenes' envs (offset so that env j of scene 0
    # and env j of scene 1 are different clusters), the TE its own
    sg = sample_stats(goed, expert_hist, state.net, _env_clusters(visits[:n_g]), est)
    st = sample_stats(te, expert_hist, state.net, _env_clusters(visits[n_g:]), est)
    row["loss_goed"] = state.monitor.record(reward_loss.RewardLossMonitor.GOED, sg["l_sq"])
    row["loss_te"] = state.monitor.record(reward_loss.RewardLossMonitor.TE, st["l_sq"])
    row.update({"l_sq_goed": sg["l_sq"], "l_sq_te": st["l_sq"],
                "l_sq_plugin_goed": sg["l_sq_plugin"], "l_sq_plugin_te": st["l_sq_plugin"],
                "l_sq_u_goed": sg["l_sq_u"], "l_sq_u_te": st["l_sq_u"],
                "success_goed": sg["success_rate"], "success_te": st["success_rate"],
                "collision_goed": sg["collision_rate"], "collision_te": st["collision_rate"],
                "steps_goed": sg["episode_steps"], "steps_te": st["episode_steps"],
                "monitor_states_goed": sg["monitor_states"], "monitor_states_te": st["monitor_states"]})
    width = int(getattr(state.net, "in_dim", 24))
    return torch.as_tensor(np.concatenate([goed.inputs(width), te.inputs(width)]), dtype=torch.float32)
