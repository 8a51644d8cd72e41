"""``idc rl train``'s set-up: everything the RL stage builds from the config before the algorithm runs.

The config is read here and nowhere below: the env (:func:`make_train_env`, :func:`make_batch_sim`, the
collector workers' :func:`worker_env`), the learned social reward R_s (:func:`make_social_fn`), the
imitation warm start (:func:`pretrain_bc`, a labelled deviation: DAgger of a scripted controller,
:func:`idc.algos.rl.dagger.dagger`) and the :class:`idc.algos.rl.trainer.Trainer` with its typed
:class:`idc.algos.rl.trainer.TrainerParams` (:func:`make_trainer`).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import torch

from idc.algos.rl import actor_critic as ac
from idc.algos.rl.trainer import ResumableNavEnv, Trainer, WorkerEnv, setup_runtime
from idc.config import TaskMode
from idc.errors import ConfigError, IdcError
from idc.models import policy as pol
from idc.params import make_sim
from idc.stages.algo_params import trainer_params

__all__ = ["SocialRewardMissing", "bc_teacher", "imitates", "make_batch_sim", "make_social_fn",
           "make_train_env", "make_trainer", "pretrain_bc", "scene_cfg", "social_path", "worker_env"]


class SocialRewardMissing(IdcError):
    """``reward.social=true`` but no learned reward checkpoint exists."""


def social_path(cfg) -> Path:
    """``reward.social_path`` or ``<paths.outputs>/irl/<scene>/reward.pt`` (or its shipped copy under
    ``paths.models`` when that does not exist, :mod:`idc.shipped`)."""
    if cfg.reward.social_path:
        return Path(cfg.reward.social_path)
    from idc import shipped

    return shipped.fallback(cfg, Path(cfg.paths.outputs) / "irl" / cfg.scene.name / "reward.pt", "reward")


def make_social_fn(cfg):
    """The R_theta callable NavSim adds as the social term (§7.6): normalised social features (B, 24) ->
    (B,) in [-1, 0]; ``None`` when ``reward.social=false``. A missing file is a :class:`SocialRewardMissing`;
    a file of the wrong kind or layout is the reward module's ``CheckpointError``."""
    if not cfg.reward.social:
        return None
    if cfg.rl.constant_social is not None:
        # LABELLED STAND-IN, not the paper: R_theta == constant in [-1, 0], i.e. the time cost that R_s is in
        # §7.6, for training before the IRL stage has produced outputs/irl/<scene>/reward.pt
        value = float(cfg.rl.constant_social)
        if not -1.0 <= value <= 0.0:
            raise IdcError(f"rl.constant_social must lie in [-1, 0] like R_theta, got {value}")
        return lambda feats: np.full(len(feats), value)
    from idc.envs.observation import SOCIAL_MEMORY_LAYOUT
    from idc.stages.social_reward import load_social_reward

    path = social_path(cfg)
    if not path.is_file():
        raise SocialRewardMissing(
            f"{path}: no learned social reward; run `idc irl train` first, set reward.social_path, "
            "or train without R_s (reward.social=false)")
    from idc import io

    io.verify_unit(path.parent, need=[path.name])  # not a reward beside another run's files
    # σ (24 columns) or σ with memory (26; the env's social term then appends the previous velocity)
    net, layout = load_social_reward(path)
    net.eval()

    def social_fn(feats: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return net(torch.as_tensor(feats, dtype=torch.float32)).double().numpy()

    social_fn.memory = layout is SOCIAL_MEMORY_LAYOUT
    return social_fn


def scene_cfg(cfg, name: str, scenes=None):
    """``cfg`` with the scene section of the ``env.train_scenes`` entry ``name``: its own when it is that scene,
    else ``scenes[name]`` (the sections the stage composed, :func:`idc.stages.sections.train_scenes`). An entry
    with a crowd condition (``eth:blind``) also sets ``crowd.robot_visible``; it needs the social-force crowd."""
    from idc.stages.sections import TRAIN_CONDITIONS, train_condition

    cond = train_condition(name)
    if cond is not None:
        if cfg.crowd.kind.value != "social_force":
            raise ConfigError(f"env.train_scenes: '{name}': a crowd condition needs crowd=social_force, "
                              f"the composed crowd is {cfg.crowd.kind.value}")
        cfg = dataclasses.replace(cfg, crowd=dataclasses.replace(cfg.crowd, robot_visible=TRAIN_CONDITIONS[cond]))
    if cfg.scene.name == name:
        return cfg
    if not scenes or name not in scenes:
        raise IdcError(f"env.train_scenes: no scene section '{name}' was passed in (the stage composes them: "
                       f"idc.stages.sections.train_scenes(cfg))")
    return dataclasses.replace(cfg, scene=scenes[name])


def make_batch_sim(cfg, batch_size: int, social_fn=None, seed: int = 0, scenes=None):
    """A NavSim of ``batch_size`` envs, or with ``env.train_scenes`` a :class:`idc.envs.multi.MultiSim` whose
    envs are split evenly over those scenes (labelled deviation: training in scene 1 and scene 2 at once);
    ``scenes`` {name: SceneConfig} holds their sections (:func:`idc.stages.sections.train_scenes`)."""
    names = cfg.env.train_scenes
    if not names:
        return make_sim(cfg, batch_size=batch_size, social_fn=social_fn, seed=seed)
    from idc.envs.multi import MultiSim, split_batch

    try:
        sizes = split_batch(batch_size, len(names))
    except ValueError as exc:
        raise IdcError(f"env.train_scenes={list(names)}: {exc}") from None
    return MultiSim([make_sim(scene_cfg(cfg, name, scenes), batch_size=b, social_fn=social_fn,
                              seed=seed + 100_003 * k)
                     for k, (name, b) in enumerate(zip(names, sizes))])


def make_train_env(cfg, social_fn=None, seed: int | None = None, batch_size: int | None = None,
                   scenes=None) -> ResumableNavEnv:
    """``algo.num_envs`` training episodes (or ``batch_size``) seeded from ``cfg.seed`` (or ``seed``)."""
    sim = make_batch_sim(cfg, batch_size or cfg.algo.num_envs, social_fn=social_fn,
                         seed=cfg.seed if seed is None else seed, scenes=scenes)
    return ResumableNavEnv(sim)


def worker_env(cfg, worker: int, scenes=None) -> ResumableNavEnv:
    """Env factory of collector worker ``worker`` (``rl.collector=multisync``; top level so that it pickles):
    ``algo.num_envs // 2`` envs seeded ``seed·1000 + 17 + worker``, its own R_s."""
    B = max(1, cfg.algo.num_envs // 2)
    return ResumableNavEnv(make_batch_sim(cfg, B, social_fn=make_social_fn(cfg), seed=worker_seed(cfg, worker),
                                          scenes=scenes))


def worker_seed(cfg, worker: int) -> int:
    """The seed of collector worker ``worker``'s envs and of its torch RNG: ``seed·1000 + 17 + worker``."""
    return int(cfg.seed) * 1000 + 17 + int(worker)


def imitates(cfg) -> bool:
    """Whether training starts with the imitation warm start (:func:`pretrain_bc`): a teacher, a budget, and
    no ``rl.init_policy`` (a given policy is the warm start then)."""
    return bool(cfg.rl.bc_teacher) and cfg.rl.bc_frames > 0 and not cfg.rl.init_policy


def bc_teacher(cfg):
    """The scripted controller ``rl.bc_teacher`` as ``sim -> actions``: ``goal_pd`` (the goal-PD controller of
    :mod:`idc.controllers.goal_pd`, ``sim.kp``/``sim.kv``/``sim.v_pref``) or ``social_force`` (the social-force
    robot of :mod:`idc.controllers.sf_robot` with ``rl.bc_teacher_params`` and v0 = ``sim.v_pref``)."""
    from idc.controllers import goal_pd, sf_robot

    name = cfg.rl.bc_teacher
    if name == "goal_pd":
        rng = np.random.default_rng([cfg.seed, 7919])
        return lambda sim: goal_pd.scripted(sim, "goal_pd", cfg.sim.kp, cfg.sim.kv, cfg.sim.v_pref, rng)
    if name == "social_force":
        try:
            p = sf_robot.params_from_dict({"v0": cfg.sim.v_pref, **dict(cfg.rl.bc_teacher_params)})
        except KeyError as exc:
            raise IdcError(f"rl.bc_teacher_params: {exc.args[0]}") from None
        return lambda sim: (sf_robot.torque_increments(p, sim) if sim.s.mode == "idc"
                            else sf_robot.velocity_commands(p, sim))
    raise IdcError(f"rl.bc_teacher must be 'goal_pd' or 'social_force', got {name!r}")


def pretrain_bc(cfg, nets: pol.PolicyNets, social_fn=None, progress=None, scenes=None) -> dict:
    """LABELLED DEVIATION (a curriculum hook, not in the paper): imitation of a scripted controller
    (:func:`bc_teacher`, ``rl.bc_teacher``) as a warm start, by DAgger (Ross, Gordon & Bagnell 2011).

    Round 0 rolls out the teacher for ``rl.bc_frames`` decisions in ``algo.num_envs`` envs of the training
    scene and crowd (episodes restart when they end; env seed ``cfg.seed + 7919``); each later round
    (``rl.bc_rounds`` in all) rolls out the current student's mean action for as many decisions and labels
    every visited state with the teacher's action, so the student learns to recover from its own mistakes
    (plain behaviour cloning drifts off the teacher's states: measured, see docs/DEVIATIONS.md). After each
    round the actor mean tanh(MLP(s)) is fitted to all labels so far (MSE) and the critic to the discounted
    returns of the rollouts (gamma = ``algo.gamma``; unfinished tails bootstrapped with 0), ``rl.bc_epochs``
    passes of Adam (lr 1e-3) over minibatches of 512 (the loop is :func:`idc.algos.rl.dagger.dagger`, shared with
    the IRL learner's warm start). With ``rl.bc_launch_time`` > 0 the states of each episode's first
    ``rl.bc_launch_time`` seconds (the launch from rest) weigh ``rl.bc_launch_weight`` times as much in the
    actor's loss. Returns the final losses and per-round completion."""
    from idc.algos.rl.dagger import dagger

    lt, lw = float(cfg.rl.bc_launch_time), float(cfg.rl.bc_launch_weight)  # checked by idc.config._validate
    weight = None
    if lt > 0 and lw != 1.0:
        def weight(s):
            return np.where(np.asarray(s.t) < lt, lw, 1.0)
    teacher = bc_teacher(cfg)
    B = cfg.algo.num_envs
    sim = make_batch_sim(cfg, B, social_fn=social_fn, seed=cfg.seed + 7919, scenes=scenes)
    split = getattr(sim, "split_apply", None)  # a MultiSim labels each scene's envs with that scene's sim
    sim.reset()
    res = dagger([sim], pol.mean_net(nets.actor), nets.critic.module,
                 (lambda s: split(teacher)) if split is not None else teacher,
                 rounds=cfg.rl.bc_rounds, steps=cfg.rl.bc_frames // B, epochs=cfg.rl.bc_epochs, lr=1e-3,
                 gamma=cfg.algo.gamma, generator=torch.Generator().manual_seed(cfg.seed), progress=progress,
                 weight=weight)
    n = max(1, cfg.rl.bc_rounds)
    return {"bc_action_mse": res["action_mse"], "bc_value_mse": res["value_mse"], "bc_frames": int(res["frames"]),
            "bc_pd_completion": res["success_0"], "bc_rounds": n,
            "bc_student_completion": res[f"success_{n - 1}"] if n > 1 else float("nan")}


def make_trainer(cfg, social_fn=None, bc_progress=None, warm_start: bool = True, scenes=None) -> Trainer:
    """Build env, eval sim, networks (seeded by ``cfg.seed``), GAE and Adam from the config, and the trainer's
    :class:`idc.algos.rl.trainer.TrainerParams` (:func:`idc.stages.algo_params.trainer_params`); ``scenes``: the
    sections of ``env.train_scenes`` (:func:`idc.stages.sections.train_scenes`).

    The global torch RNG is seeded with ``cfg.seed`` (exploration noise and minibatch order draw from it)."""
    params = trainer_params(cfg)  # checks the keys before anything is built
    setup_runtime()
    torch.manual_seed(cfg.seed)
    env = make_train_env(cfg, social_fn, scenes=scenes)
    ecfg = cfg
    if cfg.rl.eval_task is not None:
        try:
            ecfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, task=TaskMode(cfg.rl.eval_task)))
        except ValueError:
            raise IdcError(f"rl.eval_task must be null, 'fixed' or 'random', got {cfg.rl.eval_task!r}") from None
    eval_sim = make_batch_sim(ecfg, max(1, cfg.algo.eval_episodes), social_fn=social_fn, seed=cfg.rl.eval_seed,
                              scenes=scenes)
    nets = pol.make_policy(cfg, env.sim.obs_dim, env.sim.act_dim, seed=cfg.seed)
    if cfg.rl.init_policy:  # curriculum / fine-tuning: start from a trained policy with the same layout
        from idc import io

        io.verify_unit(Path(cfg.rl.init_policy).parent, need=[Path(cfg.rl.init_policy).name])
        warm = pol.load_policy(cfg.rl.init_policy, expected_layout=env.sim.layout)
        if warm.mode != env.sim.s.mode:
            raise pol.CheckpointError(f"{cfg.rl.init_policy}: trained in mode {warm.mode!r}, this config is "
                                      f"{env.sim.s.mode!r}")
        try:
            nets.actor.load_state_dict(warm.actor.state_dict())
            nets.critic.load_state_dict(warm.critic.state_dict())
        except RuntimeError as exc:
            raise pol.CheckpointError(f"{cfg.rl.init_policy}: networks do not fit algo.hidden ({exc!s:.150})") from None
    bc = None
    if warm_start and imitates(cfg):
        bc = pretrain_bc(cfg, nets, social_fn, progress=bc_progress, scenes=scenes)
    gae = ac.make_gae(params.update, nets.critic)
    optim = torch.optim.Adam([*nets.actor.parameters(), *nets.critic.parameters()], lr=cfg.algo.lr,
                             weight_decay=cfg.algo.weight_decay)
    workers = ()
    if params.collector == "multisync":
        B = max(1, cfg.algo.num_envs // 2)
        if params.frames_per_batch % (2 * B):
            raise IdcError(f"algo.frames_per_batch={params.frames_per_batch} is not a multiple of 2 x {B} worker envs")
        # each worker's exploration noise from its own torch seed (idc.algos.rl.trainer.WorkerEnv), like its envs
        workers = tuple(WorkerEnv(functools.partial(worker_env, cfg, w, scenes), torch_seed=worker_seed(cfg, w))
                        for w in range(2))
    return Trainer(params, env, eval_sim, nets, gae, optim, worker_envs=workers, bc_stats=bc)
