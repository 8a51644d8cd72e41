"""The CIIRL loop of MODEL.md §8.7: MaxEnt deep IRL with interactive exploration, all batched.

One IRL round k ≥ 1 (A23: 480 outer rounds, each with a warm-started forward-RL phase):

1. **Forward RL** (:func:`forward_rl`): a warm-started learner on the current reward, torchrl
   ``ClipPPOLoss`` (``irl.rl_algo = ppo``, ``irl.rl_epochs`` passes per batch; [P]) or the §8.7 ``A2CLoss``
   (``a2c``), with ``GAE(vectorized=True)`` and one torchrl ``Collector`` per environment over its batched
   :class:`TaskNavEnv`.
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
   :func:`idc.algos.irl_bc.warm_start`, called by :mod:`idc.stages.irl`); for ``irl.bc_hold_rounds`` rounds
   after it only the critic learns (``forward_rl(critic_only=True)``).
2. **Sampling** (:func:`sample_episodes`): stochastic rollouts of π_k from ``irl.sample_goed`` GOED start
   states per E_G batch and ``irl.sample_te`` TE episodes (one batched ``env.rollout`` each; only the first
   episode of every env is kept). Their states σ_0 … σ_{T−1} (the decision states, like the GOED rows,
   which drop the terminal frame) form B_π, normalised exactly as RewardNet expects
   (:data:`idc.envs.observation.SOCIAL_LAYOUT`).
3. **Reward update**: ``irl.reward_steps`` Adam steps of :func:`idc.algos.maxent.reward_update`
   (``irl.estimator = maxent`` or ``logistic``; batches of ``irl.batch`` expert and policy states, the
   policy states optionally pooled over rounds, ``irl.replay``), or, with ``irl.estimator = conditional``
   (the default), of :func:`idc.algos.conditional.conditional_update`: the one-step MaxEnt likelihood of the
   expert transitions with a learned sampling policy (no learner states needed; the env phase, steps 1, 2
   and 4, then runs only every ``irl.env_every`` rounds, :func:`env_round`). docs/DEVIATIONS.md.
4. **Monitor**: the §8.5 reward loss (``irl.monitor_estimator``: the cross-cluster estimate without the
   sampling floor, :func:`idc.algos.reward_loss.squared_error_unbiased`, or the plug-in Eq. (10)) of the E_G
   and TE visitation against the expert histogram (each GOED episode's first ``irl.sample_max_steps`` rows),
   normalised to 1 at the first report (:class:`idc.algos.reward_loss.RewardLossMonitor`), and the learner's
   success rates. The visitation pools the sampled episodes and the round's forward-RL decision states of
   the same environment (:func:`sample_stats` says why); round 0 collects the same amount with the
   untrained policy (no update) and is the baseline.

The 24-D normalised σ of a learner state is read off the env output without recomputation: the ADM state's
columns 2–23 are σ's columns 0–21 (goal vector, boundary distances, 4 neighbours, same normalisation) and σ's
own velocity is the ``velocity`` column of the step log ÷ 1.5 m/s. The descriptor ψ of §8.5 needs the raw
goal distance and the episode's initial distance; :class:`TaskNavEnv` adds the episode's (start, goal) as a
``task`` key for that. Nothing here loops over single envs; the only Python loops are over iterations,
minibatches and environments.

With ``irl.workers = 1`` (the default) the envs of :data:`REMOTE_ENVS` step in a worker process
(:mod:`idc.algos.irl_workers`) while this process steps the others, so steps 1 and 2 use two cores; the
updates, the monitor and the reward stay here.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from idc.algos import reward_loss
from idc.algos.maxent import NonFiniteError
from idc.envs.nav_env import NavEnv, unpack
from idc.envs.observation import VEL_SCALE
from idc.envs.task import Outcome
from idc.params import make_sim

__all__ = [
    "ForwardRL",
    "Sample",
    "TaskNavEnv",
    "forward_rl",
    "learner_algo_config",
    "learner_config",
    "make_forward_rl",
    "reward_fn",
    "sample_episodes",
    "sample_stats",
]


# --------------------------------------------------------------------------------------------- envs
class TaskNavEnv(NavEnv):
    """:class:`NavEnv` plus a ``task`` key (B, 4) = (start_x, start_y, goal_x, goal_y) [m] of each env's
    current episode, in every reset and step output (needed for ψ's progress ratio ρ = ‖d‖/‖d_0‖)."""

    def __init__(self, sim, device: str = "cpu"):
        super().__init__(sim, device)
        self.observation_spec["task"] = Unbounded((sim.B, 4), dtype=torch.float32)

    def _task(self) -> torch.Tensor:
        return self._t(np.concatenate([self.sim.start, self.sim.goal], axis=1))

    def _reset(self, tensordict=None, seeds=None, **kwargs) -> TensorDict:
        if seeds is not None:  # ``env.reset(seeds=[...])``: env i starts from default_rng(seeds[i])
            self.sim.rngs = [np.random.default_rng(int(sd)) for sd in seeds]
        out = super()._reset(tensordict, **kwargs)
        out.set("task", self._task())
        return out

    def _step(self, tensordict) -> TensorDict:
        out = super()._step(tensordict)
        out.set("task", self._task())
        return out


def learner_config(cfg, t_max: float | None = None):
    """Copy of ``cfg`` with the IRL learner's reward: R_θ (c_s = 1), −``irl.collision_penalty`` on collision,
    no completion bonus (the goal is absorbing with zero reward), no other terms; a point-mass robot of
    radius ``irl.learner_radius`` (§8.7).

    "No other terms" is one rule over the registered terms (:func:`idc.envs.rewards.reward_terms`): every
    term not marked ``learner`` gets weight 0 (it is still computed and logged), so a new term needs no
    edit here."""
    from idc.envs.rewards import reward_terms

    others = {t.weight: 0.0 for t in reward_terms() if not t.learner and hasattr(cfg.reward, t.weight)}
    rw = dataclasses.replace(cfg.reward, **others, social=True, c_s=1.0, force=False,
                             c_coll=float(cfg.irl.collision_penalty))
    robot = dataclasses.replace(cfg.robot, kind=type(cfg.robot.kind)("point_mass"),
                                radius=float(cfg.irl.learner_radius))
    env = cfg.env if t_max is None else dataclasses.replace(cfg.env, t_max=float(t_max))
    return dataclasses.replace(cfg, reward=rw, robot=robot, env=env)


def make_task_env(cfg, batch_size: int, social_fn, seed: int) -> TaskNavEnv:
    """A batched :class:`TaskNavEnv` in mode ``adm`` for ``cfg`` (already passed through
    :func:`learner_config`)."""
    return TaskNavEnv(make_sim(cfg, batch_size=batch_size, mode="adm", social_fn=social_fn, seed=seed))


def reward_fn(net: nn.Module) -> Callable[[np.ndarray], np.ndarray]:
    """NavSim ``social_fn`` for a reward net: normalised σ (B, 24) → R_θ (B,), no grad. It calls the net
    object itself, so reward updates in place are seen by every env at once."""

    def fn(feats: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(feats), dtype=torch.float32)
            return net(x).double().numpy()

    fn.memory = int(getattr(net, "in_dim", 24)) == 26  # the env's social term appends the memory columns
    return fn


# ------------------------------------------------------------------------------------------- learner
def learner_algo_config(cfg):
    """Copy of ``cfg`` whose ``algo`` section is the IRL learner's A2C (``irl.rl_*`` keys), so the actor,
    critic, loss and GAE come from the same factories as ``idc rl train`` (:mod:`idc.models.policy`,
    :mod:`idc.algos.rl`)."""
    from idc.errors import ConfigError

    irl = cfg.irl
    if irl.rl_algo not in ("a2c", "ppo"):
        raise ConfigError(f"irl.rl_algo must be a2c or ppo, got {irl.rl_algo!r}")
    if irl.rl_epochs < 1:
        raise ConfigError(f"irl.rl_epochs must be >= 1, got {irl.rl_epochs}")
    algo = dataclasses.replace(
        cfg.algo, name=type(cfg.algo.name)(irl.rl_algo), lr=irl.rl_lr, weight_decay=irl.rl_weight_decay,
        gamma=irl.rl_gamma, lmbda=irl.rl_lmbda, entropy_coef=irl.entropy_coef, grad_clip=irl.rl_grad_clip,
        minibatches=irl.rl_minibatches, epochs=int(irl.rl_epochs) if irl.rl_algo == "ppo" else 1,
        clip_epsilon=float(irl.rl_clip_epsilon), normalize_advantage=False, hidden=list(irl.policy_hidden),
        init_log_std=irl.init_log_std)
    return dataclasses.replace(cfg, algo=algo)


@dataclass
class ForwardRL:
    """The warm-started learner of step 1 (its modules and optimizer persist across rounds)."""

    actor: nn.Module  # torchrl ProbabilisticActor
    critic: nn.Module  # torchrl ValueOperator
    loss: nn.Module  # torchrl A2CLoss or ClipPPOLoss (irl.rl_algo)
    gae: nn.Module  # torchrl GAE(vectorized=True)
    optim: torch.optim.Optimizer
    minibatches: int
    grad_clip: float
    epochs: int = 1  # passes over each collected batch (GAE recomputed before each)

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "optim": self.optim.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.optim.load_state_dict(state["optim"])


def make_forward_rl(cfg, obs_dim: int = 24, act_dim: int = 2, seed: int = 0) -> ForwardRL:
    """The learner of step 1 from ``cfg.irl`` (ADM-RL-type nets 24 → 3×128 → 2 and → 1, §8.7), seeded."""
    from idc.algos.rl import make_gae, make_loss
    from idc.models.policy import make_policy

    c = learner_algo_config(cfg)
    nets = make_policy(c, obs_dim, act_dim, seed=seed)
    loss = make_loss(c, nets.actor, nets.critic)
    gae = make_gae(c, nets.critic)
    optim = torch.optim.Adam(list(nets.actor.parameters()) + list(nets.critic.parameters()), lr=c.algo.lr,
                             weight_decay=c.algo.weight_decay)
    return ForwardRL(nets.actor, nets.critic, loss, gae, optim, int(c.algo.minibatches),
                     float(c.algo.grad_clip), int(c.algo.epochs))


def _is_remote(env) -> bool:
    return not isinstance(env, TaskNavEnv)  # an idc.algos.irl_workers.RemoteEnv


def _draw_seed(generator: torch.Generator) -> int:
    """A seed for a worker's torch RNG, from the loop's generator (checkpointed, so resumes repeat it)."""
    return int(torch.randint(0, 2**62, (1,), generator=generator))


def forward_rl(frl: ForwardRL, envs: Sequence, steps: int, iterations: int,
               generator: torch.Generator, visits: list[list[np.ndarray]] | None = None,
               learn: bool = True, critic_only: bool = False) -> dict[str, float]:
    """Step 1: ``iterations`` learner updates, each on ``steps`` decisions of every env of ``envs`` at once.

    One torchrl ``Collector`` per batched env (B_i × ``steps`` frames per batch; collectors are made here,
    so every round starts fresh episodes and a resumed run repeats an uninterrupted one). Each of the
    ``frl.epochs`` passes runs GAE on each (B_i, steps) batch along time with the current critic; the batches
    are flattened, concatenated, shuffled with ``generator`` and split into ``frl.minibatches`` gradient
    steps (clip-norm ``frl.grad_clip``). Returns mean losses and the mean per-decision reward. Raises
    :class:`NonFiniteError` on a NaN/inf loss or gradient.

    ``visits``: if given (one list per env), the §8.5 descriptors ψ (B_i, steps, 4) of every collected
    decision state of batched env i are appended to ``visits[i]`` (the visitation of the policy being
    trained, for the monitor; row j is one env, a cluster of the unbiased estimator).
    ``learn=False`` only collects (round 0: the untrained policy's visitation, same sample size);
    ``critic_only=True`` optimises the critic alone, the actor held (right after a warm start).

    Entries of ``envs`` may be :class:`idc.algos.irl_workers.RemoteEnv` (``irl.workers = 1``): their batches
    are collected in the worker process, with the current actor's weights, while this process collects the
    others; the update is the same.
    """
    remote = [i for i, env in enumerate(envs) if _is_remote(env)]
    collectors = {i: Collector(env, frl.actor, frames_per_batch=env.batch_size[0] * steps,
                               total_frames=env.batch_size[0] * steps * iterations, split_trajs=False,
                               exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)
                  for i, env in enumerate(envs) if i not in remote}
    for i in remote:  # the worker's collectors draw actions from seeds of the loop's generator
        envs[i].begin_collect(steps, iterations, torch_seed=_draw_seed(generator))
    for i in remote:
        envs[i].end_collect_start()
    iters = {i: iter(c) for i, c in collectors.items()}
    params = [p for g in frl.optim.param_groups for p in g["params"]]
    sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "reward": 0.0}
    n, finished = 0, False
    try:
        for _ in range(iterations):
            for i in remote:  # the worker collects with the current actor while this process collects
                envs[i].begin_next(frl.actor)
            local = {i: next(it) for i, it in iters.items()}
            batches = [envs[i].end_next() if i in remote else local[i] for i in range(len(envs))]
            if visits is not None:
                for i, b in enumerate(batches):
                    # (B_i, steps, 4): the rows of one env stay together (a cluster of the monitor)
                    visits[i].append(psi_from_td(b.reshape(-1)).reshape(*b.shape, 4))
            sums["reward"] += float(torch.cat([b["next", "reward"].reshape(-1) for b in batches]).mean())
            if not learn:
                continue
            for _ in range(frl.epochs):
                for b in batches:  # GAE along time on each (B_i, steps) batch, with the current critic
                    with torch.no_grad():
                        frl.gae(b)
                data = torch.cat([b.reshape(-1) for b in batches], 0)
                perm = torch.randperm(data.shape[0], generator=generator)
                n += _minibatch_steps(frl, data, perm, params, sums, critic_only)
        finished = True
    finally:
        for c in collectors.values():
            c.shutdown(close_env=False)
        if finished:  # after an error the worker is closed (IrlEnvs.close drains its pending answers)
            for i in remote:
                envs[i].begin_stop()
            for i in remote:
                envs[i].end_stop()
    k = n if n else math.nan
    return {"policy_loss": sums["policy_loss"] / k, "value_loss": sums["value_loss"] / k,
            "entropy": sums["entropy"] / k, "reward": sums["reward"] / max(iterations, 1)}


def _minibatch_steps(frl: ForwardRL, data, perm: torch.Tensor, params, sums: dict, critic_only: bool = False) -> int:
    """``frl.minibatches`` gradient steps on the split ``perm`` of the flat batch ``data``; adds the losses
    to ``sums`` and returns the number of steps. Raises :class:`NonFiniteError` on a NaN/inf loss/gradient."""
    n = 0
    for idx in perm.chunk(frl.minibatches):
        out = frl.loss(data[idx])
        total = out["loss_critic"] if critic_only else \
            out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
        if not bool(torch.isfinite(total)):
            raise NonFiniteError(f"forward RL: non-finite learner loss ({float(total.detach())})")
        frl.optim.zero_grad(set_to_none=True)
        total.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(params, frl.grad_clip)
        if not bool(torch.isfinite(gnorm)):
            raise NonFiniteError("forward RL: non-finite learner gradient")
        frl.optim.step()
        sums["policy_loss"] += float(out["loss_objective"].detach())
        sums["value_loss"] += float(out["loss_critic"].detach())
        sums["entropy"] += float(out["entropy"].detach()) if "entropy" in out.keys() else 0.0  # noqa: SIM118 (TensorDict)
        n += 1
    return n


# ------------------------------------------------------------------------------------------ sampling
@dataclass
class Sample:
    """States of sampled first episodes, flattened over (env, time) for valid steps only.

    features (M, 24) normalised σ (RewardNet input); psi (M, 4) §8.5 descriptor; episode (M,) env index;
    outcomes (B,) int :class:`idc.envs.task.Outcome` codes (``RUNNING`` if still running at the horizon);
    lengths (B,).
    """

    features: np.ndarray
    psi: np.ndarray
    episode: np.ndarray
    outcomes: np.ndarray
    lengths: np.ndarray
    prev: np.ndarray | None = None  # (M, 2) normalised own velocity Δt_E earlier (memory columns)

    def inputs(self, width: int = 24) -> np.ndarray:
        """RewardNet inputs: ``features`` (width 24) or with the memory columns appended (width 26)."""
        if width == self.features.shape[1] or self.prev is None:
            return self.features
        return np.concatenate([self.features, self.prev], axis=1)

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.outcomes == Outcome.GOAL)) if self.outcomes.size else math.nan

    @property
    def collision_rate(self) -> float:
        return float(np.mean(self.outcomes == Outcome.COLLISION)) if self.outcomes.size else math.nan


def social_from_td(td) -> torch.Tensor:
    """Normalised σ (..., 24) of the states in ``td`` (ADM observation + logged own velocity)."""
    obs = td["observation"]
    vel = unpack(td["log"])["velocity"][..., :2] / VEL_SCALE
    return torch.cat([obs[..., 2:24], vel], dim=-1)


def prev_velocity_from_td(td) -> torch.Tensor:
    """Normalised own velocity one expert step earlier (..., 2), the memory columns of
    :data:`idc.envs.observation.SOCIAL_MEMORY_LAYOUT`: v − Δt_E · (logged acceleration), as the env's social
    term computes it (:func:`idc.envs.rewards._social`)."""
    from idc.envs.rewards import EXPERT_DT

    log = unpack(td["log"])
    return (log["velocity"][..., :2] - EXPERT_DT * log["acceleration"][..., :2]) / VEL_SCALE


def psi_from_td(td) -> np.ndarray:
    """§8.5 descriptor ψ (M, 4) of flat states ``td`` [M] from the log and the ``task`` key."""
    log = unpack(td["log"])
    pos = log["pose"][:, :2].double().numpy()
    vel = log["velocity"][:, :2].double().numpy()
    task = td["task"].double().numpy()
    d = task[:, 2:] - pos
    dist = np.hypot(d[:, 0], d[:, 1])
    d0 = np.maximum(np.hypot(*(task[:, 2:] - task[:, :2]).T), 1e-6)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    denom = speed * dist
    cos = np.divide((vel * d).sum(1), denom, out=np.zeros_like(denom), where=denom > 0)
    cmin = log["ped_dist"].double().numpy().min(axis=1)
    return reward_loss.descriptor(dist / d0, cmin, speed, cos)


def sample_episodes(env: TaskNavEnv, actor, seed: int, chunk: int = 25, max_steps: int | None = None
                    ) -> Sample:
    """Step 2: one stochastic episode per env of the batched ``env`` (reset with seeds ``seed·1000 + i``).

    Batched ``env.rollout`` calls of ``chunk`` steps (no early break inside a call: envs that finish are
    reset by torchrl and their later steps are discarded), repeated until every env has finished its first
    episode or the longest time-out ``ceil(max t_max / Δt)`` (at most ``max_steps``) is reached; keeps each
    env's first episode (outcome 0 if it was still running when cut).
    """
    from torchrl.envs.utils import step_mdp

    B = env.batch_size[0]
    td = env.reset(seeds=[int(seed) * 1000 + i for i in range(B)])
    horizon = math.ceil(float(np.max(env.sim.t_max)) / env.sim.s.decision_dt - 1e-9) + 1
    if max_steps is not None:
        horizon = min(horizon, int(max_steps))
    parts, ended, t = [], torch.zeros(B, dtype=torch.bool), 0
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        while t < horizon and not bool(ended.all()):
            n = min(chunk, horizon - t)
            roll = env.rollout(n, actor, auto_reset=False, tensordict=td, break_when_any_done=False)
            parts.append(roll)
            ended |= roll["next", "done"].squeeze(-1).any(1)
            td = step_mdp(roll[:, -1], exclude_action=True)
            t += roll.shape[1]
    roll = torch.cat(parts, dim=1)
    done = roll["next", "done"].squeeze(-1)  # (B, T)
    valid = (done.long().cumsum(1) - done.long()) == 0  # up to and including the first done
    first = torch.argmax(done.long(), dim=1)
    outcome_col = unpack(roll["next", "log"])["outcome"][..., 0]
    outcomes = torch.where(ended, outcome_col[torch.arange(B), first], torch.zeros(B)).long().numpy()
    flat = roll[valid]
    ep = torch.arange(B)[:, None].expand_as(valid)[valid].numpy()
    return Sample(features=social_from_td(flat).double().numpy(), psi=psi_from_td(flat), episode=ep,
                  outcomes=outcomes, lengths=valid.sum(1).numpy(), prev=prev_velocity_from_td(flat).double().numpy())


def merge(samples: Sequence[Sample]) -> Sample:
    """Concatenate samples (episode ids offset so they stay distinct)."""
    off, eps = 0, []
    for s in samples:
        eps.append(s.episode + off)
        off += s.outcomes.size
    prev = None if any(s.prev is None for s in samples) else np.concatenate([s.prev for s in samples])
    return Sample(np.concatenate([s.features for s in samples]), np.concatenate([s.psi for s in samples]),
                  np.concatenate(eps), np.concatenate([s.outcomes for s in samples]),
                  np.concatenate([s.lengths for s in samples]), prev)


def sample_stats(sample: Sample, expert_hist: np.ndarray, net: nn.Module,
                 extra_psi: Sequence[np.ndarray] = (), estimator: str = "plugin") -> dict[str, float]:
    """L_sq against the expert histogram, mean R_θ of the sampled states, success and collision rates.

    The policy histogram pools the sampled states and ``extra_psi`` (the same round's forward-RL decision
    states of the same environment, arrays (B_i, T, 4): row j is env j of batched env i, one cluster
    each): 32 episodes alone are too few, since even 32 *real* GOED
    episodes drawn at random score L̃ ≈ 0.47 against the full expert histogram (128 episodes: 0.08).

    ``estimator``: ``"plugin"`` is Eq. (10) on the pooled histogram; ``"unbiased"`` is
    :func:`idc.algos.reward_loss.squared_error_unbiased` with one cluster per sampled episode and per
    forward-RL env, clipped at 0 (``l_sq``; the unclipped value is ``l_sq_u``, the plug-in ``l_sq_plugin``).
    """
    if estimator not in ("plugin", "unbiased"):
        raise ValueError(f"estimator must be plugin or unbiased, got {estimator!r}")
    parts, groups = [sample.psi], [sample.episode.astype(np.int64)]
    off = int(sample.episode.max()) + 1 if sample.episode.size else 0
    for e in extra_psi:
        e = np.asarray(e, dtype=np.float64)
        if e.ndim == 2:  # flat (M, 4): one cluster per row (no grouping known)
            e = e[:, None, :]
        parts.append(e.reshape(-1, 4))
        groups.append(np.repeat(off + np.arange(e.shape[0]), e.shape[1]))
        off += e.shape[0]
    psi, grp = np.concatenate(parts), np.concatenate(groups)
    cells = reward_loss.cell_index(psi)
    plug = reward_loss.squared_error(expert_hist, reward_loss.visitation_histogram(cells))
    unb = reward_loss.squared_error_unbiased(expert_hist, cells, grp) if np.unique(grp).size > 1 else plug
    with torch.no_grad():
        r = float(net(torch.as_tensor(sample.inputs(int(getattr(net, "in_dim", 24))), dtype=torch.float32)).mean())
    return {"l_sq": max(unb, 0.0) if estimator == "unbiased" else plug, "l_sq_plugin": plug, "l_sq_u": unb,
            "reward": r, "success_rate": sample.success_rate, "collision_rate": sample.collision_rate,
            "episode_steps": float(np.mean(sample.lengths)), "monitor_states": int(psi.shape[0])}


# ------------------------------------------------------------------------------------------ expert
def expert_arrays(goed, max_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """From GOED rows (a DataFrame with raw σ columns ``f00``–``f23``, ``episode``, ``step``): the
    normalised σ (N, 24) (B_E, every row) and the expert's 750-cell visitation histogram (ρ uses each
    episode's first-row goal distance as ‖d_0‖).

    ``max_steps``: the histogram counts only each episode's first ``max_steps`` rows, like with like with the
    sampled learner episodes, which are cut after ``irl.sample_max_steps`` decisions (7 of the 279 ZARA
    training episodes are longer than 150 steps, up to 583, mostly standing, and hold 12 % of the rows)."""
    from idc.envs.observation import normalise_social

    cols = [f"f{i:02d}" for i in range(24)]
    df = goed.sort_values(["episode", "step"], kind="stable")
    raw = df[cols].to_numpy(np.float64)
    d = np.hypot(raw[:, 0], raw[:, 1])
    d0 = df.assign(_d=d).groupby("episode")["_d"].transform("first").to_numpy(np.float64)
    keep = np.ones(len(df), bool) if max_steps is None else \
        df.groupby("episode").cumcount().to_numpy() < int(max_steps)
    hist = reward_loss.features_histogram(raw[keep], np.maximum(d0[keep], 1e-6))
    return normalise_social(raw), hist


def expert_reference_l_sq(goed, expert_hist: np.ndarray, estimator: str = "plugin",
                          max_steps: int | None = None) -> float:
    """L_sq of real expert episodes ``goed`` (normally the validation split) against ``expert_hist``, with
    the monitor's estimator (one cluster per episode, the first ``max_steps`` rows of each): what a
    learner that walked exactly like the held-out pedestrians would score, i.e. the monitor's floor."""
    cols = [f"f{i:02d}" for i in range(24)]
    df = goed.sort_values(["episode", "step"], kind="stable")
    if max_steps is not None:
        df = df[df.groupby("episode").cumcount().to_numpy() < int(max_steps)]
    raw = df[cols].to_numpy(np.float64)
    d = np.hypot(raw[:, 0], raw[:, 1])
    d0 = df.assign(_d=d).groupby("episode")["_d"].transform("first").to_numpy(np.float64)
    cells = reward_loss.cell_index(reward_loss.descriptor_from_features(raw, np.maximum(d0, 1e-6)))
    if estimator == "unbiased" and df["episode"].nunique() > 1:
        return max(reward_loss.squared_error_unbiased(expert_hist, cells, df["episode"].to_numpy()), 0.0)
    return reward_loss.squared_error(expert_hist, reward_loss.visitation_histogram(cells))


# ------------------------------------------------------------------------------------------ round
@dataclass
class IrlEnvs:
    """Batched envs of the loop: training (forward RL) and sampling, E_G per GOED scene and the TE. With
    ``irl.workers = 1`` some of them are :class:`idc.algos.irl_workers.RemoteEnv` stand-ins for envs in
    ``worker`` (:data:`REMOTE_ENVS`)."""

    train_goed: list
    train_te: object
    sample_goed: list
    sample_te: object
    worker: object | None = None  # idc.algos.irl_workers.EnvWorker
    goed: tuple = ()  # the GOED-replay configs the envs were built from (idc.stages.sections.goed_replay_configs)

    @property
    def train(self) -> list:
        return [*self.train_goed, self.train_te]

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
            self.worker = None


# envs of the loop stepped in the worker process with irl.workers = 1: the TE (forward RL and sampling: per
# decision its random walk costs about twice a GOED-replay env) and the last GOED scene's sampling env (the
# sampling step took 2.8 s with it here against 2.9 s with it in the main process, 4 rounds each: within noise)
REMOTE_ENVS = ("train_te", "sample_te", "sample_goed:-1")


def goed_contact(sim, cfg):
    """With ``irl.goed_contact = false``, the learner in the GOED-replay sim ``sim`` passes through the
    replayed pedestrians (they do not react to it, so it never collides with them); walls still end the
    episode. Returns ``sim``."""
    if not cfg.irl.goed_contact:
        sim.s = dataclasses.replace(sim.s, ped_contact=False)
    return sim


def _env_name(cfg, name: str) -> str:
    """``name`` with a negative GOED-scene index made positive (``sample_goed:-1`` → ``sample_goed:1``)."""
    role, _, j = name.partition(":")
    if j:
        n = len(cfg.goed.scenes)
        return f"{role}:{int(j) % n}"
    return name


def goed_config(goed, k: int):
    """The GOED-replay config of ``goed.scenes[k]`` from the stage's ``goed`` tuple."""
    if goed is None or k >= len(goed):
        from idc.errors import IdcError

        raise IdcError("the IRL loop's GOED-replay envs need their configs from the stage "
                       "(idc.stages.sections.goed_replay_configs(cfg))")
    return goed[k]


def build_irl_env(cfg, name: str, social_fn, goed=None) -> TaskNavEnv:
    """The env ``name`` of the loop for ``cfg``: ``train_te``, ``sample_te`` (the TE: ``cfg``'s own scene and
    crowd), ``train_goed:j`` or ``sample_goed:j`` (E_G of ``goed.scenes[j]``, whose config is ``goed[j]``,
    :func:`idc.stages.sections.goed_replay_configs`), with seeds derived from ``cfg.seed`` (the same in the
    main and in a worker process)."""
    irl, s = cfg.irl, int(cfg.seed)
    role, _, j = _env_name(cfg, name).partition(":")
    if role in ("train_te", "sample_te"):
        te_cfg = learner_config(cfg, t_max=irl.te_t_max)
        return make_task_env(te_cfg, irl.te_envs if role == "train_te" else irl.sample_te, social_fn,
                             s + 7 if role == "train_te" else s + 29)
    if role in ("train_goed", "sample_goed") and j:
        k = int(j)
        g_cfg = learner_config(goed_config(goed, k))
        env = make_task_env(g_cfg, irl.goed_envs if role == "train_goed" else irl.sample_goed, social_fn,
                            s + 11 + k if role == "train_goed" else s + 31 + k)
        goed_contact(env.sim, cfg)
        return env
    raise ValueError(f"unknown IRL env {name!r}")


def worker_setup(cfg, names, goed=None):
    """What the env worker process builds (:class:`idc.algos.irl_workers.EnvWorker`): a reward net of
    ``cfg.irl`` (its weights are sent every round), the learner's actor, the envs ``names`` and the episode
    sampler (:func:`sample_episodes`)."""
    from idc.envs.observation import reward_input_layout
    from idc.models.reward_net import RewardNet

    lay = reward_input_layout(bool(cfg.irl.memory))
    net = RewardNet(lay.names, lay.version, hidden_sizes=cfg.irl.hidden, seed=cfg.seed)
    actor = make_forward_rl(cfg, seed=cfg.seed + 1).actor
    envs = {n: build_irl_env(cfg, n, reward_fn(net), goed) for n in names}
    return net, actor, envs, sample_episodes


def make_irl_envs(cfg, social_fn, workers: int = 0, goed=None) -> IrlEnvs:
    """All envs of the loop for ``cfg`` (:func:`build_irl_env`; ``goed`` the GOED-replay configs,
    :func:`idc.stages.sections.goed_replay_configs`). ``workers = 1`` starts one
    :class:`idc.algos.irl_workers.EnvWorker` holding the envs of :data:`REMOTE_ENVS` (call
    :meth:`IrlEnvs.close` when done); 0 keeps every env in this process."""
    if workers not in (0, 1):
        raise ValueError(f"irl.workers must be 0 or 1, got {workers}")
    names = {"train_goed": [f"train_goed:{j}" for j in range(len(cfg.goed.scenes))], "train_te": "train_te",
             "sample_goed": [f"sample_goed:{j}" for j in range(len(cfg.goed.scenes))], "sample_te": "sample_te"}
    remote = {_env_name(cfg, n) for n in REMOTE_ENVS} if workers else set()
    worker = None
    if remote:
        from idc.algos.irl_workers import EnvWorker, RemoteEnv

        worker = EnvWorker(cfg, sorted(remote), functools.partial(worker_setup, goed=goed))

    def get(n):
        return RemoteEnv(worker, n) if n in remote else build_irl_env(cfg, n, social_fn, goed)

    return IrlEnvs(train_goed=[get(n) for n in names["train_goed"]], train_te=get(names["train_te"]),
                   sample_goed=[get(n) for n in names["sample_goed"]], sample_te=get(names["sample_te"]),
                   worker=worker, goed=tuple(goed or ()))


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
    from idc.algos.maxent import LOSSES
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
    restored by :func:`idc.algos.maxent.reward_update`).

    ``irl.estimator = conditional`` updates the reward by :func:`idc.algos.conditional.conditional_update` on
    the expert ``transitions`` (:func:`idc.algos.conditional.expert_transitions`) with the sampling policy
    ``state.sampler``; its env phase (the learner in the envs, trained on the current R_θ, and the monitor)
    runs only in the rounds of :func:`env_round`, the others' monitor columns are NaN."""
    import time

    from idc.algos.maxent import reward_update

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
        from idc.algos.conditional import conditional_update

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
    # reward adapts to the cloned learner (the critic keeps learning); idc.algos.irl_bc
    rl = forward_rl(state.frl, envs.train, irl.rl_steps, irl.rl_iterations, state.generator, visits,
                    learn=k > 0, critic_only=irl.bc_rounds > 0 and 1 <= k <= irl.bc_hold_rounds)
    row.update({f"rl_{n}": v for n, v in rl.items()})
    row["_t1"] = time.perf_counter()
    base = (int(seed) * 1_000_003 + k) * 100
    cap = int(irl.sample_max_steps)
    seeds = [(e, base + j) for j, e in enumerate(envs.sample_goed)] + [(envs.sample_te, base + 99)]
    for e, sd in seeds:  # the worker samples while this process does
        if _is_remote(e):
            e.begin_sample(state.frl.actor, sd, cap, torch_seed=_draw_seed(state.generator))
    got = {id(e): sample_episodes(e, state.frl.actor, sd, max_steps=cap) for e, sd in seeds if not _is_remote(e)}
    got.update({id(e): e.end_sample() for e, _ in seeds if _is_remote(e)})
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
