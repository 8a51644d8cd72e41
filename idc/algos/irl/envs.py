"""The IRL loop's environments (MODEL.md §8.7): the learner's reward and robot, the batched
:class:`TaskNavEnv`, and the set of envs of one loop (:class:`IrlEnvs`: forward RL and sampling, E_G per GOED
scene and the TE), some of them in a worker process (:mod:`idc.algos.irl.workers`, ``irl.workers = 1``).

The learner's reward is R_θ(σ(s_{t+1})) (NavSim's ``social`` term with c_s = 1), −``irl.collision_penalty``
on collision (terminal) and the goal absorbing with zero reward; :func:`learner_config` derives it from the
registered reward terms, so a new term needs no edit here.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Unbounded

from idc.envs.nav_env import NavEnv
from idc.params import make_sim

__all__ = ["REMOTE_ENVS", "IrlEnvs", "TaskNavEnv", "build_irl_env", "goed_config", "goed_contact",
           "learner_config", "make_irl_envs", "make_task_env", "reward_fn", "worker_setup"]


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

    from idc.envs.observation import SOCIAL_MEMORY_LAYOUT

    # the env's social term appends the memory columns for a net of the memory layout (as rl_setup decides it)
    fn.memory = getattr(net, "layout_version", None) == SOCIAL_MEMORY_LAYOUT.version
    return fn


@dataclass
class IrlEnvs:
    """Batched envs of the loop: training (forward RL) and sampling, E_G per GOED scene and the TE. With
    ``irl.workers = 1`` some of them are :class:`idc.algos.irl.workers.RemoteEnv` stand-ins for envs in
    ``worker`` (:data:`REMOTE_ENVS`)."""

    train_goed: list
    train_te: object
    sample_goed: list
    sample_te: object
    worker: object | None = None  # idc.algos.irl.workers.EnvWorker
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
    """What the env worker process builds (:class:`idc.algos.irl.workers.EnvWorker`): a reward net of
    ``cfg.irl`` (its weights are sent every round), the learner's actor (``irl.policy_hidden``; the weights
    of the main process's actor are sent with every request, these initial ones are the same as
    :func:`idc.algos.irl.forward_rl.make_forward_rl` draws with seed ``seed + 1``), the envs ``names`` and the
    episode sampler (:func:`idc.algos.irl.sampling.sample_episodes`)."""
    from idc.algos.irl.sampling import sample_episodes
    from idc.envs.observation import SOCIAL_LAYOUT, reward_input_layout
    from idc.models.policy import make_actor
    from idc.models.reward_net import RewardNet

    lay = reward_input_layout(bool(cfg.irl.memory))
    net = RewardNet(lay.names, lay.version, hidden_sizes=cfg.irl.hidden, seed=cfg.seed)
    with torch.random.fork_rng():
        torch.manual_seed(int(cfg.seed) + 1)
        actor = make_actor(len(SOCIAL_LAYOUT.names), 2, tuple(int(h) for h in cfg.irl.policy_hidden),
                           float(cfg.irl.init_log_std))
    envs = {n: build_irl_env(cfg, n, reward_fn(net), goed) for n in names}
    return net, actor, envs, sample_episodes


def make_irl_envs(cfg, social_fn, workers: int = 0, goed=None) -> IrlEnvs:
    """All envs of the loop for ``cfg`` (:func:`build_irl_env`; ``goed`` the GOED-replay configs,
    :func:`idc.stages.sections.goed_replay_configs`). ``workers = 1`` starts one
    :class:`idc.algos.irl.workers.EnvWorker` holding the envs of :data:`REMOTE_ENVS` (call
    :meth:`IrlEnvs.close` when done); 0 keeps every env in this process."""
    if workers not in (0, 1):
        raise ValueError(f"irl.workers must be 0 or 1, got {workers}")
    names = {"train_goed": [f"train_goed:{j}" for j in range(len(cfg.goed.scenes))], "train_te": "train_te",
             "sample_goed": [f"sample_goed:{j}" for j in range(len(cfg.goed.scenes))], "sample_te": "sample_te"}
    remote = {_env_name(cfg, n) for n in REMOTE_ENVS} if workers else set()
    worker = None
    if remote:
        from idc.algos.irl.workers import EnvWorker, RemoteEnv

        worker = EnvWorker(cfg, sorted(remote), functools.partial(worker_setup, goed=goed))

    def get(n):
        return RemoteEnv(worker, n) if n in remote else build_irl_env(cfg, n, social_fn, goed)

    return IrlEnvs(train_goed=[get(n) for n in names["train_goed"]], train_te=get(names["train_te"]),
                   sample_goed=[get(n) for n in names["sample_goed"]], sample_te=get(names["sample_te"]),
                   worker=worker, goed=tuple(goed or ()))
