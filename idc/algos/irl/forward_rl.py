"""Forward RL of the CIIRL loop (MODEL.md §8.7, step 1): the warm-started learner on the current reward.

The learner (ADM point mass, 24-D state of §5.2, velocity actions every 0.4 s) has the actor and critic of
:mod:`idc.models.policy` and is updated by :func:`idc.algos.rl.actor_critic.update`, the same function as
``idc rl train`` (A2C or clipped PPO, ``irl.rl_algo``; GAE; ``irl.rl_epochs`` x ``irl.rl_minibatches`` Adam
steps). Its options arrive as a :class:`LearnerParams` built by the stage
(:func:`idc.stages.algo_params.learner_params`). Batches come from one torchrl ``Collector`` per batched env
(:func:`idc.algos.rl.rollout.batch_collector`); envs held by the worker process
(:class:`idc.algos.irl.workers.RemoteEnv`) collect there with the current actor's weights.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from idc.algos.irl.maxent import NonFiniteError
from idc.algos.rl import actor_critic as ac
from idc.algos.rl.actor_critic import LearnerParams
from idc.algos.rl.rollout import batch_collector
from idc.models import policy as pol

__all__ = ["ForwardRL", "LearnerParams", "forward_rl", "make_forward_rl"]


@dataclass
class ForwardRL:
    """The warm-started learner of step 1 (its modules and optimizer persist across rounds)."""

    actor: nn.Module  # torchrl ProbabilisticActor
    critic: nn.Module  # torchrl ValueOperator
    gae: nn.Module  # torchrl GAE(vectorized=True)
    optim: torch.optim.Optimizer
    params: ac.UpdateParams

    @property
    def epochs(self) -> int:
        return self.params.epochs

    @property
    def minibatches(self) -> int:
        return self.params.minibatches

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "optim": self.optim.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.optim.load_state_dict(state["optim"])


def make_forward_rl(params: LearnerParams, seed: int = 0) -> ForwardRL:
    """The learner of step 1 (ADM-RL-type nets 24 -> 3x128 -> 2 and -> 1, §8.7), initial weights drawn from
    ``seed`` (in ``torch.random.fork_rng``, like :func:`idc.models.policy.make_policy`)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        actor = pol.make_actor(params.obs_dim, params.act_dim, params.hidden, params.init_log_std)
        critic = pol.make_critic(params.obs_dim, params.hidden)
    optim = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=params.lr,
                             weight_decay=params.weight_decay)
    return ForwardRL(actor, critic, ac.make_gae(params.update, critic), optim, params.update)


def is_remote(env) -> bool:
    """Whether ``env`` is a stand-in for an env of the worker process (it has no batch to step here)."""
    return hasattr(env, "begin_collect")  # an idc.algos.irl.workers.RemoteEnv


def draw_seed(generator: torch.Generator) -> int:
    """A seed for a worker's torch RNG, from the loop's generator (checkpointed, so resumes repeat it)."""
    return int(torch.randint(0, 2**62, (1,), generator=generator))


def forward_rl(frl: ForwardRL, envs: Sequence, steps: int, iterations: int,
               generator: torch.Generator, visits: list[list[np.ndarray]] | None = None,
               learn: bool = True, critic_only: bool = False) -> dict[str, float]:
    """Step 1: ``iterations`` learner updates, each on ``steps`` decisions of every env of ``envs`` at once.

    One torchrl ``Collector`` per batched env (B_i x ``steps`` frames per batch; collectors are made here,
    so every round starts fresh episodes and a resumed run repeats an uninterrupted one). Each update is
    :func:`idc.algos.rl.actor_critic.update` on the list of (B_i, steps) batches: per epoch GAE along time on
    each with the current critic, the batches flattened, concatenated, shuffled with ``generator`` and split
    into minibatch steps. Returns the mean losses and entropy over the updates and the mean per-decision
    reward. Raises :class:`idc.algos.irl.maxent.NonFiniteError` on a NaN/inf loss or gradient.

    ``visits``: if given (one list per env), the §8.5 descriptors psi (B_i, steps, 4) of every collected
    decision state of batched env i are appended to ``visits[i]`` (the visitation of the policy being
    trained, for the monitor; row j is one env, a cluster of the unbiased estimator).
    ``learn=False`` only collects (round 0: the untrained policy's visitation, same sample size);
    ``critic_only=True`` optimises the critic alone, the actor held (right after a warm start).

    Entries of ``envs`` may be :class:`idc.algos.irl.workers.RemoteEnv` (``irl.workers = 1``): their batches
    are collected in the worker process, with the current actor's weights, while this process collects the
    others; the update is the same.
    """
    from idc.algos.irl.sampling import psi_from_td

    remote = [i for i, env in enumerate(envs) if is_remote(env)]
    collectors = {i: batch_collector(env, frl.actor, env.batch_size[0] * steps,
                                     total_frames=env.batch_size[0] * steps * iterations)
                  for i, env in enumerate(envs) if i not in remote}
    for i in remote:  # the worker's collectors draw actions from seeds of the loop's generator
        envs[i].begin_collect(steps, iterations, torch_seed=draw_seed(generator))
    for i in remote:
        envs[i].end_collect_start()
    iters = {i: iter(c) for i, c in collectors.items()}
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
            try:
                out = ac.update(frl.params, frl.actor, frl.critic, frl.optim, frl.gae, batches,
                                generator=generator, critic_only=critic_only)
            except ac.NonFiniteLossError as exc:
                raise NonFiniteError(f"forward RL: {exc}") from None
            sums["policy_loss"] += out["loss_policy"]
            sums["value_loss"] += out["loss_value"]
            sums["entropy"] += out["entropy"]
            n += 1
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
